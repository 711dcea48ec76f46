"""Checkpoint selection during training, CONDOR's protocol.

Every ``config.select_every`` iterations the current model is scored on a coarse grid
(``select_grid`` points per axis, ``select_steps`` Euler steps) and on its reproductions of the
training demonstrations; the best model so far is kept. Fewer failures win: spurious grid starts and,
with several goals and ``select_held``, demonstrations whose reproduction, continued for ``select_steps``
more steps, no longer ends within the threshold of its own goal (a goal the field flows past to a
neighbouring goal leaves no grid start spurious, so the grid alone cannot see it). Ties are broken by
RMSE + DTWD + FD (data units) on the demonstrations, subsampled to about ``select_points`` points each
for speed. Everything is a pure function of arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .config import Config
from .data.types import denormalize
from .evaluate import held_at_own_goal
from .metrics.curves import curve_metrics
from .metrics.grid import classify_ends, end_states, grid_points
from .model import Model, Params, goals_data_units
from .rollout import rollout


class Score(NamedTuple):
    failures: jax.Array  # spurious grid starts plus demonstrations not held at their goal (float32 scalar)
    error: jax.Array  # mean RMSE + DTWD + FD over the demonstrations (data units)


def score(model: Model, params: Params, data, config: Config) -> Score:
    """The selection score of ``params`` on the training ``data`` (lower is better)."""
    s = params.stats
    step = lambda z: model.step_normalized(params, z)
    if config.space != "euclidean":  # sphere parts: random starts (select_grid^3), judged in position and angle
        spurious = _curved_spurious(model, params, config)
    else:
        starts = grid_points(config.select_grid, model.dim)
        ends = end_states(step, starts, config.select_steps)
        grid = classify_ends(starts, denormalize(ends, s.x_min, s.x_max), goals_data_units(s), config.threshold)
        spurious = jnp.sum(grid.spurious).astype(jnp.float32)

    if hasattr(data, "theta"):  # the continuous case: every contour point is a goal, no demos to compare
        return Score(spurious, jnp.mean(grid.goal_distance))
    T = data.demos.shape[1]
    stride = max(1, T // config.select_points)
    full = jnp.swapaxes(rollout(step, data.demos[:, 0], T - 1), 0, 1)
    reproduced = full[:, ::stride]
    demos = data.demos[:, ::stride]
    lengths = (data.lengths + stride - 1) // stride
    curves = curve_metrics(denormalize(reproduced, s.x_min, s.x_max), denormalize(demos, s.x_min, s.x_max),
                           lengths)
    # Length-0 demos are padding (stacked single-goal datasets): left out of the mean.
    real = data.lengths > 0
    per_demo = jnp.where(real, curves["rmse"] + curves["dtw"] + curves["frechet"], 0.0)
    error = jnp.sum(per_demo) / jnp.maximum(jnp.sum(real), 1)
    failures = spurious
    if config.select_held and s.goals.shape[0] > 1:
        held = held_at_own_goal(step, full[:, -1], denormalize(data.demos[:, -1], s.x_min, s.x_max), s,
                                config.select_steps, config.threshold)
        failures = failures + jnp.sum(real & ~held)
    return Score(failures, error)


def _curved_spurious(model: Model, params: Params, config: Config):
    """Number of ``select_grid**3`` random starts (fixed key) that do not end at a goal pose."""
    from .evaluate_pose import random_start_errors

    _, _, errors = random_start_errors(model, params, jax.random.key(0), config.select_grid ** 3, config.select_steps,
                                       config.threshold, config.angle_threshold)
    return jnp.sum(~errors.converged).astype(jnp.float32)


def better(new: Score, best: Score) -> jax.Array:
    """True where ``new`` beats ``best``: fewer failures, or as many and a lower error."""
    return (new.failures < best.failures) | ((new.failures == best.failures) & (new.error < best.error))


def worst() -> Score:
    return Score(jnp.array(jnp.inf, jnp.float32), jnp.array(jnp.inf, jnp.float32))
