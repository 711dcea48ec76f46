"""Does the designed latent system itself keep one attractor per goal?

Multi-Condor's guarantee lives in latent space: the task-space policy inherits a goal's stability from a
latent attractor at ``psi(goal)``. That holds only while the latent goals stay apart relative to the
field's width: with the multivariate Gaussian field and latent goals well inside one ``sigma`` of each
other, the sum of the goals' pulls has a single attractor between them, and any multistability seen in
task space is then learned by the decoder, not built in. The goal-mapping (teacher-forcing) loss exists
to prevent that. This module measures it: from each latent goal it follows the latent system
``y <- y + f(y)`` (the unit step the stability loss rolls out) and reports how far the state drifts,
against the smallest distance between two latent goals.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

DRIFT_TOLERANCE = 0.1
"""A latent goal keeps its own attractor when the latent flow started on it ends within this fraction of
the smallest latent goal separation (and so nearer to it than to any other goal)."""


class LatentAttractors(NamedTuple):
    """Per run (leading axes as the params'):

    separation: ``(...,)`` smallest distance between two latent goals (latent units).
    drift: ``(..., n_goals)`` distance from each latent goal to where the latent flow started on it ends.
    nearest: ``(..., n_goals)`` index of the latent goal nearest to that end.
    distinct: ``(...,)`` every goal's drift below ``DRIFT_TOLERANCE * separation`` (one attractor per goal).
    """

    separation: np.ndarray
    drift: np.ndarray
    nearest: np.ndarray
    distinct: np.ndarray


def latent_attractors(field: Callable, latent_goals, *, steps: int = 5000) -> LatentAttractors:
    """Follow ``y <- y + field(y, latent_goals)`` for ``steps`` steps from each of ``latent_goals``
    ``(n_goals, latent_dim)`` (one run; vmap or :func:`model_latent_attractors` for several)."""
    latent_goals = jnp.asarray(latent_goals)
    if latent_goals.ndim != 2 or latent_goals.shape[0] < 2:
        raise ValueError(f"latent_goals: expected (n_goals >= 2, latent_dim), got shape {latent_goals.shape}")
    if steps < 1:
        raise ValueError(f"steps: must be >= 1, got {steps}")
    ends = _flow_ends(field, latent_goals, steps)
    return _classify(latent_goals, ends)


def _flow_ends(field, latent_goals, steps):
    def flow(y0):
        return jax.lax.fori_loop(0, steps, lambda _, y: y + field(y, latent_goals), y0)

    return jax.vmap(flow)(latent_goals)


def _classify(latent_goals, ends) -> LatentAttractors:
    goals, ends = np.asarray(latent_goals, np.float64), np.asarray(ends, np.float64)
    n = goals.shape[-2]
    pairwise = np.linalg.norm(goals[..., :, None, :] - goals[..., None, :, :], axis=-1)
    separation = np.min(np.where(np.eye(n, dtype=bool), np.inf, pairwise), axis=(-2, -1))
    drift = np.linalg.norm(ends - goals, axis=-1)
    nearest = np.argmin(np.linalg.norm(ends[..., :, None, :] - goals[..., None, :, :], axis=-1), axis=-1)
    finite = np.all(np.isfinite(ends), axis=(-2, -1))
    distinct = finite & np.all(drift < DRIFT_TOLERANCE * separation[..., None], axis=-1) \
        & np.all(nearest == np.arange(n), axis=-1)
    return LatentAttractors(separation, drift, nearest, distinct)


def model_latent_attractors(model, params, *, steps: int = 5000) -> LatentAttractors:
    """:func:`latent_attractors` of a trained model's own latent field and goals; ``params`` may carry
    leading run axes (seeds, datasets), which the result keeps."""
    run_shape = params.stats.goals.shape[:-2]
    flat = jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[len(run_shape):]), params)
    goals, ends = _model_flow_ends(model, flat, steps)
    result = _classify(goals, ends)
    return LatentAttractors(*(np.reshape(a, run_shape + a.shape[1:]) for a in result))


@functools.partial(jax.jit, static_argnums=(0, 2))
def _model_flow_ends(model, flat_params, steps):
    # Compiled once per (model, steps, run count): a re-evaluation of the same model reuses it.
    def one(p):
        goals = model.latent_goals(p)
        return goals, _flow_ends(lambda y, g: model.latent_field(p, y, g), goals, steps)

    return jax.vmap(one)(flat_params)


def summarize_latent(result: LatentAttractors) -> dict:
    """The ``latent_attractors`` entry of ``metrics.json``: per-run lists, flattened over run axes."""
    drift_ratio = np.max(result.drift / result.separation[..., None], axis=-1)
    return {
        "distinct": [bool(v) for v in np.ravel(result.distinct)],
        "separation": [float(v) for v in np.ravel(result.separation)],
        "max_drift_ratio": [float(v) for v in np.ravel(drift_ratio)],
        "tolerance": DRIFT_TOLERANCE,
    }
