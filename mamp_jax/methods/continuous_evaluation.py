"""Evaluation of continuous-case models (a closed curve of goals): grid, Chamfer, orientation.

Data units throughout (pixels for image contours). Parameters may carry leading run axes (seeds): the
evaluation is vmapped over them and compiled once per model and settings.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..data.types import denormalize
from ..losses import latent_angle, wrapped_angle_error
from ..metrics.contour import nearest_distances, nearest_points
from ..metrics.grid import GridResult, end_states, grid_points
from ..model import Model, Params, goals_data_units


class ContourEvaluation(NamedTuple):
    """Per-run results (run axes in front).

    Attributes:
        grid: the grid starts and ends (data units); ``nearest_goal`` is the index of the contour point
            nearest to each end, ``spurious`` marks ends farther than the threshold from the contour.
        chamfer: the thesis' Chamfer distance between contour and grid ends (squared data units).
        chamfer_mean: the Chamfer distance with plain distances (data units).
        size: the contour's bounding-box diagonal (data units), to express distances as a fraction.
        orientation_error: ``(n_points,)`` wrapped angle between ``atan2(psi(x)[1], psi(x)[0])`` and the
            assigned ``theta`` per contour point (radians).
        latent_radius: ``(n_points,)`` ``|psi(x)[:2]|`` per contour point (1 when the norm loss holds).
    """

    grid: GridResult
    chamfer: jnp.ndarray
    chamfer_mean: jnp.ndarray
    size: jnp.ndarray
    orientation_error: jnp.ndarray
    latent_radius: jnp.ndarray


def evaluate_contour_one(model: Model, params: Params, theta, *, grid: int, grid_steps: int, threshold: float,
                         grid_batch: int | None = None) -> ContourEvaluation:
    s = params.stats
    contour = goals_data_units(s)  # (n_points, 2): the goals are the contour
    starts = grid_points(grid, model.dim)
    ends = denormalize(end_states(lambda z: model.step_normalized(params, z), starts, grid_steps, grid_batch),
                       s.x_min, s.x_max)

    # Each direction of the nearest-point search once: ends -> contour (spurious, goal distance, Chamfer)
    # and contour -> ends (the Chamfer's coverage half).
    distance, index = nearest_points(ends, contour, batch=4096)
    coverage = nearest_distances(contour, ends)
    result = GridResult(denormalize(starts, s.x_min, s.x_max), ends, index, distance, ~(distance <= threshold))
    y = model.encode_normalized(params, s.goals)
    size = jnp.linalg.norm(jnp.max(contour, axis=0) - jnp.min(contour, axis=0))
    chamfer = jnp.mean(coverage**2) + jnp.mean(distance**2)  # = metrics.contour.chamfer_squared
    chamfer_plain = 0.5 * (jnp.mean(coverage) + jnp.mean(distance))  # = metrics.contour.chamfer_mean
    return ContourEvaluation(result, chamfer, chamfer_plain, size, wrapped_angle_error(latent_angle(y), theta),
                             jnp.linalg.norm(y[..., :2], axis=-1))


def evaluate_contour(model: Model, params: Params, theta, *, grid: int, grid_steps: int, threshold: float,
                     grid_batch: int | None = None, run_axes: int = 1) -> ContourEvaluation:
    """:func:`evaluate_contour_one` vmapped over ``run_axes`` leading axes of ``params``; ``theta``
    ``(n_points,)`` is the orientation assigned to the contour points (``params.stats.goals``)."""
    fn = _compiled(model, grid, grid_steps, threshold, grid_batch, run_axes)
    return fn(params, jnp.asarray(theta, jnp.float32))


@functools.lru_cache(maxsize=16)
def _compiled(model, grid, grid_steps, threshold, grid_batch, run_axes):
    fn = lambda p, t: evaluate_contour_one(model, p, t, grid=grid, grid_steps=grid_steps, threshold=threshold,
                                           grid_batch=grid_batch)
    for _ in range(run_axes):
        fn = jax.vmap(fn, in_axes=(0, None))
    return jax.jit(fn)


def summarize_contour(ev: ContourEvaluation) -> dict:
    """JSON-ready metrics (mean/std/per_seed over runs).

    ``spurious_pct``: grid ends farther than the threshold from the contour; ``goal_distance``: mean
    distance of the ends to the contour; ``chamfer`` (squared data units, the thesis' definition),
    ``chamfer_mean`` (data units) and ``chamfer_fraction`` (``chamfer_mean`` over the contour's size);
    ``orientation_error``: mean wrapped angle error per contour point (radians) and
    ``orientation_error_sum`` its sum over the contour points (the thesis' Table 2 convention, which
    depends on the number of points); ``latent_radius``: mean ``|psi(x)[:2]|`` on the contour.
    """
    from ..evaluate import _mean_std

    per_run = {
        "spurious_pct": np.asarray(ev.grid.spurious_pct),
        "goal_distance": np.asarray(ev.grid.mean_goal_distance),
        "chamfer": np.asarray(ev.chamfer),
        "chamfer_mean": np.asarray(ev.chamfer_mean),
        "chamfer_fraction": np.asarray(ev.chamfer_mean) / np.asarray(ev.size),
        "orientation_error": np.asarray(ev.orientation_error).mean(axis=-1),
        "orientation_error_sum": np.asarray(ev.orientation_error).sum(axis=-1),
        "latent_radius": np.asarray(ev.latent_radius).mean(axis=-1),
    }
    out = {k: _mean_std(v) for k, v in per_run.items()}
    out["contour_size"] = float(np.asarray(ev.size).reshape(-1)[0])
    return out
