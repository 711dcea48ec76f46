"""Evaluation of models on state spaces with sphere parts (PUMA's R^3 x S^3 poses, ``config.space``).

A grid over a sphere is not a box, so stability is measured from ``n_starts`` random start states instead:
uniform in the workspace box on the Euclidean parts, uniform rotations (or directions) on the sphere parts,
each quaternion given the sign of the goal it is most aligned with (q and -q are one rotation). A start has
converged when it ends within ``threshold`` (data units) and ``angle_threshold`` (degrees) of a goal pose.
Reproductions of the demonstrations are compared on positions (RMSE, DTW, Frechet, data units) and on
orientations: the RMSE of the angle between reproduced and demonstrated orientation over time, and DTW /
Frechet distances between the rotation-vector curves (degrees).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..data.types import denormalize, normalize
from ..evaluate import _mean_std
from ..manifolds import Space, euclidean_mask, space_for
from ..metrics.curves import curve_metrics, rmse_batch
from ..metrics.grid import end_states
from ..metrics.pose import PoseErrors, space_errors, sphere_angle
from ..metrics.threshold import threshold_value
from ..model import Model, Params, goals_data_units, stepper
from ..rollout import rollout


class PoseEvaluation(NamedTuple):
    """Per-run results; each field has the run axes of the params in front."""

    reproductions: jnp.ndarray  # (n_demos, T, dim) rollouts from the demo starts, data units
    reached_own_end: jnp.ndarray  # (n_demos,) bool: the reproduction ends within tolerance of its demo's end
    position: dict  # "rmse", "dtw", "frechet": (n_demos,) on the Euclidean coordinates, data units
    orientation: dict  # "rmse": (n_demos,) angle over time; "dtw", "frechet" on rotation vectors; degrees
    starts: jnp.ndarray  # (n_starts, dim) data units
    ends: jnp.ndarray  # (n_starts, dim) data units
    errors: PoseErrors  # of the ends to the nearest goal pose


def orientation_curves(x, space: Space):
    """``(..., k)`` the orientation coordinates of states ``x (..., dim)`` in degrees: the rotation vector
    ``angle * axis`` of each S^3 part (quaternions made sign-continuous beforehand), the direction times
    ``180 / pi`` of other sphere parts (so chord lengths are about degrees near each other)."""
    pieces = []
    for part, s in zip(space.parts, space.slices):
        if part.kind != "S":
            continue
        q = x[..., s]
        if part.size == 4:
            vec = q[..., 1:]
            norm = jnp.sqrt(jnp.maximum(jnp.sum(vec * vec, axis=-1, keepdims=True), 1e-24))
            pieces.append(jnp.degrees(2.0 * jnp.arctan2(norm, q[..., :1])) * vec / norm)
        else:
            pieces.append(jnp.degrees(q))
    return jnp.concatenate(pieces, axis=-1)


def random_start_errors(model: Model, params: Params, key, n_starts: int, steps: int, threshold: float,
                        angle_threshold: float, batch: int | None = None):
    """``(starts, ends, errors)``: ``n_starts`` random start states (see the module docstring) rolled out for
    ``steps`` steps, in data units, and the :class:`PoseErrors` of the ends to the nearest goal."""
    from .puma import sample_starts

    space = space_for(model.config.space, model.dim)
    s = params.stats
    starts = sample_starts(key, n_starts, space, s.goals)
    ends = end_states(stepper(model, params), starts, steps, batch)
    starts, ends = denormalize(starts, s.x_min, s.x_max), denormalize(ends, s.x_min, s.x_max)
    return starts, ends, space_errors(ends, goals_data_units(s), space, threshold, angle_threshold)


def evaluate_pose_one(model: Model, params: Params, demos, lengths, *, n_starts: int, steps: int,
                      threshold: float, angle_threshold: float, batch: int | None = None,
                      key=None) -> PoseEvaluation:
    """Evaluates one model against ``demos`` ``(n_demos, T, dim)`` (data units, edge-padded)."""
    space = space_for(model.config.space, model.dim)
    s = params.stats
    step = stepper(model, params)
    T = demos.shape[1]
    z0 = normalize(demos[:, 0], s.x_min, s.x_max)
    reproductions = jnp.swapaxes(denormalize(rollout(step, z0, T - 1), s.x_min, s.x_max), 0, 1)
    box = euclidean_mask(space)
    position = curve_metrics(reproductions[..., box], demos[..., box], lengths)
    angles = sphere_angle(reproductions, demos, space)  # (n_demos, T)
    orientation = curve_metrics(orientation_curves(reproductions, space), orientation_curves(demos, space), lengths)
    orientation["rmse"] = rmse_batch(angles[..., None], jnp.zeros_like(angles)[..., None], lengths)
    # Where paths to different goals pass close to each other, a reproduction can end at the wrong goal.
    last = jnp.clip(jnp.asarray(lengths) - 1, 0, T - 1)
    own_end = jnp.take_along_axis(demos, last[:, None, None], axis=1)[:, 0]
    end_position = jnp.linalg.norm(jnp.where(box, reproductions[:, -1] - own_end, 0.0), axis=-1)
    reached_own_end = (end_position <= threshold) & (sphere_angle(reproductions[:, -1], own_end, space)
                                                     <= angle_threshold)

    key = jax.random.key(1) if key is None else key  # not the selection's key 0: fresh starts
    starts, ends, errors = random_start_errors(model, params, key, n_starts, steps, threshold, angle_threshold, batch)
    return PoseEvaluation(reproductions, reached_own_end, position, orientation, starts, ends, errors)


def evaluate_pose(model: Model, params: Params, demos, lengths, config: Config, *, n_starts: int | None = None,
                  steps: int | None = None, run_axes: int = 1) -> PoseEvaluation:
    """:func:`evaluate_pose_one` vmapped over ``run_axes`` leading axes of ``params``, compiled once per
    model and settings (``config.eval_starts`` starts and ``config.grid_steps`` steps unless given)."""
    s = params.stats  # one workspace for every run: the first's sets a relative threshold
    x_min, x_max = (np.asarray(v).reshape(-1, model.dim)[0] for v in (s.x_min, s.x_max))
    fn = _compiled(model, n_starts or config.eval_starts, config.grid_steps if steps is None else steps,
                   threshold_value(config, x_min, x_max), config.angle_threshold, config.grid_batch, run_axes)
    return fn(params, jnp.asarray(demos, jnp.float32), jnp.asarray(lengths))


@functools.lru_cache(maxsize=16)
def _compiled(model, n_starts, steps, threshold, angle_threshold, batch, run_axes):
    def one(p, d, n):
        return evaluate_pose_one(model, p, d, n, n_starts=n_starts, steps=steps, threshold=threshold,
                                 angle_threshold=angle_threshold, batch=batch)

    fn = one
    for _ in range(run_axes):
        fn = jax.vmap(fn, in_axes=(0, None, None))
    return jax.jit(fn)


def summarize_pose(evaluation: PoseEvaluation) -> dict:
    """JSON-ready metrics (mean/std over runs, per-run values): ``converged_pct`` of the random starts,
    ``spurious_pct`` (the rest), the median and 99th-percentile position / angle error of the ends to their
    nearest goal, and the reproductions' ``rmse``/``dtwd``/``frechet`` (positions) and
    ``orientation_rmse_deg``/``orientation_dtwd_deg``/``orientation_frechet_deg``, and ``reached_own_end_pct``
    (reproductions from the demo starts that end within tolerance of their own demonstration's end)."""
    e = jax.device_get(evaluation.errors)
    converged = np.asarray(e.converged, float)
    per_run = {
        "converged_pct": 100.0 * converged.mean(axis=-1),
        "spurious_pct": 100.0 * (1.0 - converged.mean(axis=-1)),
        "position_error_median": np.median(np.asarray(e.position_error), axis=-1),
        "position_error_p99": np.percentile(np.asarray(e.position_error), 99, axis=-1),
        "angle_error_median_deg": np.median(np.asarray(e.angle_error), axis=-1),
        "angle_error_p99_deg": np.percentile(np.asarray(e.angle_error), 99, axis=-1),
        "rmse": np.asarray(evaluation.position["rmse"]).mean(axis=-1),
        "dtwd": np.asarray(evaluation.position["dtw"]).mean(axis=-1),
        "frechet": np.asarray(evaluation.position["frechet"]).mean(axis=-1),
        "orientation_rmse_deg": np.asarray(evaluation.orientation["rmse"]).mean(axis=-1),
        "orientation_dtwd_deg": np.asarray(evaluation.orientation["dtw"]).mean(axis=-1),
        "orientation_frechet_deg": np.asarray(evaluation.orientation["frechet"]).mean(axis=-1),
        "reached_own_end_pct": 100.0 * np.asarray(evaluation.reached_own_end, float).mean(axis=-1),
    }
    out = {name: _mean_std(values) for name, values in per_run.items()}
    out["n_starts"] = int(converged.shape[-1])
    return out


__all__ = ["PoseEvaluation", "evaluate_pose", "evaluate_pose_one", "orientation_curves", "random_start_errors",
           "summarize_pose"]
