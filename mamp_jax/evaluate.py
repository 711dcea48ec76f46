"""Evaluation of trained models: reproduction metrics on demonstrations, the spurious grid and the goals'
stability.

Everything is measured in data units. Parameters may carry leading run axes (seeds, datasets): the
evaluation is vmapped over them.

The stability report (:func:`goal_report`, the ``goals_stable`` and ``goal_stability`` keys of
:func:`summarize`) checks each goal of the learned task-space policy with
:mod:`mamp_jax.metrics.stability`: it must be a fixed point up to the spurious threshold (the Newton
estimate of the fixed point next to it within ``threshold`` data units) whose Jacobian has eigenvalues
with negative real parts (of ``J - I``, the per-step field) and spectral radius below 1 (of ``J``, the
step), taken by central differences over ``GOAL_RADIUS`` (normalised units) around the goal.
Eigenvalues are scale-free (the same in normalised and data units). Together with % spurious
and the mean goal distance of the grid it tells a multistable model from one that only imitates.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import manifolds
from .data.types import denormalize, normalize
from .metrics.curves import curve_metrics
from .metrics.grid import GridResult, classify_ends, end_and_next_states, end_states, grid_points
from .metrics.stability import GoalLinearization, GoalStability, classify, goal_linearization
from .model import Model, Params, goals_data_units, stepper
from .rollout import rollout

GOAL_RADIUS = 1e-3
"""Half-step (normalised units) of the central differences that give the policy's Jacobian at each goal:
the linearisation at a 1e-3 scale of the workspace, see :mod:`mamp_jax.metrics.stability`."""


class Evaluation(NamedTuple):
    """Per-run results; each field has the run axes of the params in front."""

    reproductions: jnp.ndarray  # (n_demos, T, dim) rollouts from the demo starts, data units
    rmse: jnp.ndarray  # (n_demos,)
    dtw: jnp.ndarray  # (n_demos,)
    frechet: jnp.ndarray  # (n_demos,)
    grid: GridResult  # starts and ends in data units
    goals: GoalLinearization  # the policy's residual and Jacobian at each goal, see goal_report
    # (n_demos,) True where the reproduction ends nearer to its own demonstration's goal (the goal nearest
    # the demo's last point) than to any other: a model that sends two goals' demos to one goal has a low
    # score even when its RMSE is small (overlapping demos) and no grid start is spurious.
    reached_own_goal: jnp.ndarray
    # (n_demos,) True where the reproduction, continued for the grid's number of steps, still ends within
    # the threshold of its own goal: the goal holds it. A goal the field only slows down at, and then flows
    # past to a neighbouring goal, is reached within the demonstration's duration but not held (its grid
    # basin, GridResult.basin_pct, is then near 0 % while no start is spurious).
    held_own_goal: jnp.ndarray


def reproduce(model: Model, params: Params, starts, n_steps: int):
    """``(n, n_steps + 1, dim)`` rollouts from ``starts`` ``(n, dim)`` (data units in and out)."""
    s = params.stats
    z0 = normalize(starts, s.x_min, s.x_max)
    zs = rollout(stepper(model, params), z0, n_steps)
    return jnp.swapaxes(denormalize(zs, s.x_min, s.x_max), 0, 1)


def evaluate_one(model: Model, params: Params, demos, lengths, *, grid: int, grid_steps: int,
                 threshold: float, grid_batch: int | None = None) -> Evaluation:
    """Evaluates one model against ``demos`` ``(n_demos, T, dim)`` (data units, edge-padded)."""
    T = demos.shape[1]
    reproductions = reproduce(model, params, demos[:, 0], T - 1)
    curves = curve_metrics(reproductions, demos, lengths)

    s = params.stats
    goal_points = goals_data_units(s)
    starts_norm = grid_points(grid, model.dim)
    step = stepper(model, params)
    # One step more tells a trapped spurious end from one still on its way.
    ends_norm, next_norm = end_and_next_states(step, starts_norm, grid_steps, grid_batch)
    goals = goal_linearization(step, s.goals, scale=0.5 * (s.x_max - s.x_min), tolerance=threshold,
                               radius=GOAL_RADIUS)
    # Each goal's own equilibrium where it is displaced (found, but beyond the threshold): ends trapped there.
    displaced = jnp.isfinite(goals.offset) & ~goals.near_equilibrium
    equilibria = jnp.where(displaced[:, None], denormalize(goals.equilibrium, s.x_min, s.x_max), jnp.nan)
    result = classify_ends(denormalize(starts_norm, s.x_min, s.x_max), denormalize(ends_norm, s.x_min, s.x_max),
                           goal_points, threshold, next_ends=denormalize(next_norm, s.x_min, s.x_max),
                           box=saturation_box(model, s), equilibria=equilibria)
    own = _nearest(demos[:, -1], goal_points)  # edge-padded: the last row is each demo's last point
    reached = _nearest(reproductions[:, -1], goal_points) == own
    held = held_at_own_goal(step, normalize(reproductions[:, -1], s.x_min, s.x_max), demos[:, -1], s, grid_steps,
                            threshold)
    return Evaluation(reproductions, curves["rmse"], curves["dtw"], curves["frechet"], result, goals, reached,
                      held)


def saturation_box(model: Model, stats):
    """The box the saturated step holds the state in (data units; infinite on sphere coordinates), or
    ``None`` for a model configured without saturation (a model object without a config counts as one
    with the Euclidean box)."""
    config = getattr(model, "config", None)
    if config is not None and not config.saturate:
        return None
    space = manifolds.space_for(config.space if config is not None else "euclidean", model.dim)
    mask = manifolds.euclidean_mask(space)
    return jnp.where(mask, stats.x_min, -jnp.inf), jnp.where(mask, stats.x_max, jnp.inf)


def held_at_own_goal(step, reproduction_ends, demo_ends, stats, n_steps: int, threshold: float):
    """``(n_demos,)`` True where a reproduction's end ``(n_demos, dim)`` (normalised), continued for
    ``n_steps`` steps of ``step``, is within ``threshold`` (data units) of its own goal: the goal nearest its
    demonstration's last point ``demo_ends`` ``(n_demos, dim)`` (data units)."""
    later = denormalize(end_states(step, reproduction_ends, n_steps), stats.x_min, stats.x_max)
    return at_own_goal(later, demo_ends, stats, threshold)


def at_own_goal(states, demo_ends, stats, threshold: float):
    """``(n_demos,)`` True where ``states`` ``(n_demos, dim)`` (data units) are within ``threshold`` of their
    own goal: the goal nearest their demonstration's last point ``demo_ends`` ``(n_demos, dim)``."""
    goal_points = goals_data_units(stats)
    own = _nearest(demo_ends, goal_points)
    return jnp.linalg.norm(states - goal_points[own], axis=-1) <= threshold


def _nearest(points, goals):
    """``(n,)`` index of the goal ``(n_goals, dim)`` nearest each of ``points`` ``(n, dim)``."""
    return jnp.argmin(jnp.linalg.norm(points[:, None, :] - goals[None, :, :], axis=-1), axis=-1)


def evaluate(model: Model, params: Params, demos, lengths, *, grid: int, grid_steps: int, threshold: float,
             grid_batch: int | None = None, run_axes: int = 1, demos_batched: bool = False) -> Evaluation:
    """:func:`evaluate_one` vmapped over ``run_axes`` leading axes of ``params`` (and of the demos when
    ``demos_batched``), compiled as one program (once per model and settings, reused across calls)."""
    if grid < 2 or grid ** model.dim > MAX_GRID_POINTS:
        raise ValueError(f"grid={grid} in {model.dim}-D is {grid ** model.dim} starts (need >= 2 per axis and at "
                         f"most {MAX_GRID_POINTS:.0e}; lower --grid for high-dimensional data)")
    fn = _compiled_evaluate(model, grid, grid_steps, threshold, grid_batch, run_axes, demos_batched)
    return fn(params, jnp.asarray(demos, jnp.float32), jnp.asarray(lengths))


MAX_GRID_POINTS = 10**8  # the ends alone are 0.8 GB per run in 2-D at this size


@functools.lru_cache(maxsize=32)
def _compiled_evaluate(model: Model, grid, grid_steps, threshold, grid_batch, run_axes, demos_batched):
    def one(p, d, n):
        return evaluate_one(model, p, d, n, grid=grid, grid_steps=grid_steps, threshold=threshold,
                            grid_batch=grid_batch)

    fn = one
    axis = 0 if demos_batched else None
    for _ in range(run_axes):
        fn = jax.vmap(fn, in_axes=(0, axis, axis))
    return jax.jit(fn)


def goal_report(evaluation: Evaluation) -> GoalStability:
    """Eigenvalues and verdict per goal (numpy, computed on the host), with the run axes in front."""
    return classify(evaluation.goals)


def summarize(evaluation: Evaluation) -> dict:
    """JSON-ready metrics: mean/std over runs and the per-run values.

    ``rmse``/``dtwd``/``frechet`` are averaged over demonstrations within a run; ``spurious_pct`` is the
    percentage of grid starts ending farther than the threshold from every goal, and ``spurious_moving_pct``
    the part of it still moving at the end (late rather than trapped, see
    :func:`mamp_jax.metrics.grid.classify_ends`), ``spurious_edge_pct`` the part of it trapped on the
    workspace box's edge (the field points out of the box there, and the saturated step holds the state:
    a trap of the box rather than a spurious equilibrium of the field), ``spurious_displaced_pct`` the part
    trapped at a goal's own equilibrium that lies beyond the threshold from it (the goal is displaced by the
    report's ``offset``; the start is in its basin); ``own_goal_pct`` the percentage of
    demonstrations whose reproduction ends at their own goal (nearest to it of all goals), and
    ``held_own_goal_pct`` of those still within the threshold of it after the grid's number of steps more;
    ``goal_distance`` is the mean distance of the grid end states to their nearest goal. ``basin_pct`` holds,
    per run, the percentage of grid starts ending at each goal, and ``min_basin_pct`` the smallest of them:
    near 0 % when a goal is reached by no start (the field flows past it), which no spurious start reveals.

    The goals' stability (see :func:`goal_report`): ``goals_stable`` is one boolean, True when every goal of
    every run is a stable equilibrium. ``goal_stability`` holds ``per_seed`` (that verdict per run), the
    worst goal of each run as mean/std/per_seed entries ``max_real`` (largest real part of the eigenvalues
    of ``J - I``), ``spectral_radius`` (of ``J``) and ``offset`` (data units from the goal to the fixed
    point next to it; must be within the evaluation threshold), and ``goals``: per run, one entry per goal
    with ``stable``, ``near_equilibrium``, ``residual`` and ``offset`` (data units), ``max_real``,
    ``spectral_radius`` and ``eigenvalues`` as ``[real, imag]`` pairs. Non-finite numbers are ``null``.
    """
    per_run = {
        "rmse": np.asarray(evaluation.rmse).mean(axis=-1),
        "dtwd": np.asarray(evaluation.dtw).mean(axis=-1),
        "frechet": np.asarray(evaluation.frechet).mean(axis=-1),
        "spurious_pct": np.asarray(evaluation.grid.spurious_pct),
        "spurious_moving_pct": np.asarray(evaluation.grid.still_moving_pct),
        "spurious_edge_pct": np.asarray(evaluation.grid.at_edge_pct),
        "spurious_displaced_pct": np.asarray(evaluation.grid.at_displaced_goal_pct),
        "own_goal_pct": 100.0 * np.asarray(evaluation.reached_own_goal).mean(axis=-1),
        "held_own_goal_pct": 100.0 * np.asarray(evaluation.held_own_goal).mean(axis=-1),
        "goal_distance": np.asarray(evaluation.grid.mean_goal_distance),
    }
    report = goal_report(evaluation)
    n_goals = report.stable.shape[-1]
    basins = np.asarray(evaluation.grid.basin_pct(n_goals)).reshape(-1, n_goals)
    per_run["min_basin_pct"] = basins.min(axis=-1)
    out = {name: _mean_std(values) for name, values in per_run.items()}
    out["basin_pct"] = {"per_seed": [[float(v) for v in run] for run in basins]}

    flat = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[report.stable.ndim - 1:]), report)
    stable_runs = np.all(flat.stable, axis=-1)
    out["goals_stable"] = bool(np.all(stable_runs))
    out["goal_stability"] = {
        "per_seed": [bool(v) for v in stable_runs],
        # The worst goal of each run: NaN (a diverged model) counts as the worst.
        "max_real": _mean_std(_worst(flat.max_real)),
        "spectral_radius": _mean_std(_worst(flat.spectral_radius)),
        "offset": _mean_std(_worst(flat.offset)),
        "goals": [[{
            "stable": bool(flat.stable[r, g]),
            "near_equilibrium": bool(flat.near_equilibrium[r, g]),
            "residual": _finite(flat.residual[r, g]),
            "offset": _finite(flat.offset[r, g]),
            "max_real": _finite(flat.max_real[r, g]),
            "spectral_radius": _finite(flat.spectral_radius[r, g]),
            "eigenvalues": [[_finite(e.real), _finite(e.imag)] for e in flat.eigenvalues[r, g]],
        } for g in range(n_goals)] for r in range(flat.stable.shape[0])],
    }
    return out


def _mean_std(values) -> dict:
    values = np.atleast_1d(values).astype(float)
    with np.errstate(invalid="ignore"):  # an infinite value (no equilibrium found) has no spread: NaN, null in JSON
        std = float(values.std())
    return {"mean": float(values.mean()), "std": std,
            "per_seed": [float(v) for v in values.reshape(-1)]}


def _worst(values):
    """Per run, the largest value over the goals (last axis); NaN if any is NaN."""
    return np.max(values, axis=-1)


def _finite(value):
    value = float(value)
    return value if np.isfinite(value) else None
