"""Checkpoint selection during training, CONDOR's protocol.

Every ``config.select_every`` iterations the current model is scored on a coarse grid
(``select_grid`` points per axis, ``select_steps`` Euler steps) and on its reproductions of the
training demonstrations; the best model so far is kept. Fewer failures win: spurious grid starts and,
with several goals and ``select_held``, demonstrations whose reproduction, continued for ``select_steps``
more steps, no longer ends within the threshold of its own goal (a goal the field flows past to a
neighbouring goal leaves no grid start spurious, so the grid alone cannot see it). Ties are broken by
RMSE + DTWD + FD (data units) on the demonstrations, subsampled to about ``select_points`` points each
for speed, towards the later checkpoint when the errors are within :data:`TIE_TOLERANCE`. The spurious
threshold is the run's (a share of the workspace diagonal by default). Everything is a pure function of
arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .config import Config
from .data.types import denormalize
from .evaluate import at_own_goal, held_at_own_goal
from .metrics.contour import nearest_distances
from .metrics.curves import curve_metrics
from .metrics.grid import classify_ends, end_states, grid_points
from .metrics.threshold import spurious_threshold
from .model import Model, Params, goals_data_units, stepper
from .rollout import final_state, rollout


class Score(NamedTuple):
    failures: jax.Array  # spurious grid starts plus demonstrations not held at their goal (float32 scalar)
    error: jax.Array  # mean RMSE + DTWD + FD over the demonstrations (data units)


def score(model: Model, params: Params, data, config: Config) -> Score:
    """The selection score of ``params`` on the training ``data`` (lower is better)."""
    s = params.stats
    step = stepper(model, params)
    if config.space != "euclidean" or hasattr(data, "theta"):
        return _score_grid_apart(model, params, data, config, step)
    T = data.demos.shape[1]
    multi_goal_held = config.select_held and s.goals.shape[0] > 1
    starts = grid_points(config.select_grid, model.dim)
    grid_ends, reproduced_steps, held_ends = joint_rollout(
        step, starts, data.demos[:, 0], config.select_steps, T - 1,
        T - 1 + (config.select_steps if multi_goal_held else 0))
    grid = classify_ends(starts, denormalize(grid_ends, s.x_min, s.x_max), goals_data_units(s),
                         spurious_threshold(config, s.x_min, s.x_max))
    full = jnp.concatenate([data.demos[:, :1], jnp.swapaxes(reproduced_steps, 0, 1)], axis=1)
    failures, error = jnp.sum(grid.spurious).astype(jnp.float32), _demo_error(full, data, config, s)
    if multi_goal_held:
        later = denormalize(held_ends, s.x_min, s.x_max)
        held = at_own_goal(later, denormalize(data.demos[:, -1], s.x_min, s.x_max), s,
                           spurious_threshold(config, s.x_min, s.x_max))
        failures = failures + jnp.sum((data.lengths > 0) & ~held)
    return Score(failures, error)


def joint_rollout(step, grid_starts, demo_starts, grid_steps: int, record_steps: int, demo_steps: int):
    """The grid starts ``(n_grid, dim)`` and the demonstrations' starts ``(n_demos, dim)`` rolled out as one
    batch while both need steps, then the set that needs more goes on alone: one chain of
    ``max(grid_steps, demo_steps)`` dependent steps instead of their sum, and no step more than each set's own
    (on a GPU a selection round is bound by the chain's length, on a CPU by its arithmetic).

    Returns the grid's states after ``grid_steps`` ``(n_grid, dim)``, the demonstrations' first
    ``record_steps`` states after their starts ``(record_steps, n_demos, dim)`` and their states after
    ``demo_steps`` ``(n_demos, dim)`` (``record_steps <= demo_steps``). Each row is the rollout it would be
    alone, up to the float rounding of a larger batch."""
    if not 0 <= record_steps <= demo_steps:
        raise ValueError(f"record_steps={record_steps} must be in [0, demo_steps={demo_steps}]")
    n_grid = grid_starts.shape[0]

    def joint(x, _):
        x = step(x)
        return x, x[n_grid:]

    x, recorded = jax.lax.scan(joint, jnp.concatenate([grid_starts, demo_starts]), None,
                               length=min(grid_steps, demo_steps))
    grid_end, demo_end = x[:n_grid], x[n_grid:]
    if grid_steps > demo_steps:
        grid_end = final_state(step, grid_end, grid_steps - demo_steps)
    elif record_steps > recorded.shape[0]:
        later = rollout(step, demo_end, demo_steps - grid_steps)
        recorded, demo_end = jnp.concatenate([recorded, later[1:]]), later[-1]
    else:
        demo_end = final_state(step, demo_end, demo_steps - grid_steps)
    return grid_end, recorded[:record_steps], demo_end


def _demo_error(full, data, config: Config, stats):
    """Mean RMSE + DTWD + FD (data units) of the reproductions ``full`` ``(n_demos, T, dim)`` (normalised)
    against the demonstrations, both subsampled to about ``select_points`` points."""
    T = data.demos.shape[1]
    stride = max(1, T // config.select_points)
    lengths = (data.lengths + stride - 1) // stride
    curves = curve_metrics(denormalize(full[:, ::stride], stats.x_min, stats.x_max),
                           denormalize(data.demos[:, ::stride], stats.x_min, stats.x_max), lengths)
    # Length-0 demos are padding (stacked single-goal datasets): left out of the mean.
    real = data.lengths > 0
    per_demo = jnp.where(real, curves["rmse"] + curves["dtw"] + curves["frechet"], 0.0)
    return jnp.sum(per_demo) / jnp.maximum(jnp.sum(real), 1)


def _score_grid_apart(model: Model, params: Params, data, config: Config, step) -> Score:
    """Sphere parts (random starts, judged in position and angle) and the continuous case (no demos)."""
    s = params.stats
    if config.space != "euclidean":
        spurious = _curved_spurious(model, params, config)
    else:
        starts = grid_points(config.select_grid, model.dim)
        ends = end_states(step, starts, config.select_steps)
        grid = classify_ends(starts, denormalize(ends, s.x_min, s.x_max), goals_data_units(s),
                         spurious_threshold(config, s.x_min, s.x_max))
        spurious = jnp.sum(grid.spurious).astype(jnp.float32)
    if hasattr(data, "theta"):  # the continuous case: every contour point is a goal, no demos to compare
        # The plain Chamfer distance: its contour -> ends half grows when the ends gather on a few points.
        spread = nearest_distances(goals_data_units(s), grid.ends)
        return Score(spurious, 0.5 * (jnp.mean(grid.goal_distance) + jnp.mean(spread)))
    T = data.demos.shape[1]
    full = jnp.swapaxes(rollout(step, data.demos[:, 0], T - 1), 0, 1)
    failures, error = spurious, _demo_error(full, data, config, s)
    if config.select_held and s.goals.shape[0] > 1:
        held = held_at_own_goal(step, full[:, -1], denormalize(data.demos[:, -1], s.x_min, s.x_max), s,
                                config.select_steps, spurious_threshold(config, s.x_min, s.x_max))
        failures = failures + jnp.sum((data.lengths > 0) & ~held)
    return Score(failures, error)


def _curved_spurious(model: Model, params: Params, config: Config):
    """Number of ``select_grid**3`` random starts (fixed key) that do not end at a goal pose."""
    from .methods.puma_evaluation import random_start_errors

    _, _, errors = random_start_errors(model, params, jax.random.key(0), config.select_grid ** 3, config.select_steps,
                                       spurious_threshold(config, params.stats.x_min, params.stats.x_max),
                                       config.angle_threshold)
    return jnp.sum(~errors.converged).astype(jnp.float32)


TIE_TOLERANCE = 0.02
"""Between checkpoints with as many failures, a later one whose error is at most this much (relative) above the
best one's is kept: training went on, and an error that close is no worse imitation. Without it, a run whose
every checkpoint fails the same (e.g. every grid start spurious) keeps whichever early one happens to be 0.1 %
better."""


def better(new: Score, best: Score) -> jax.Array:
    """True where ``new`` (the later checkpoint) beats ``best``: fewer failures, or as many and an error no more
    than :data:`TIE_TOLERANCE` above ``best``'s."""
    tie = (new.failures == best.failures) & (new.error <= best.error * (1.0 + TIE_TOLERANCE))
    return (new.failures < best.failures) | tie


def worst() -> Score:
    return Score(jnp.array(jnp.inf, jnp.float32), jnp.array(jnp.inf, jnp.float32))
