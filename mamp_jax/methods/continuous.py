"""The continuous case (the thesis' section 3.2): a whole closed curve of goals, e.g. an object's contour.

The encoder maps the contour onto the latent unit circle of the first two components (contrastive
norm, eq. 13), each contour point to its own angle (orientation mapping), and the latent field
(:func:`mamp_jax.dynamics.circle`) makes the circle attracting with no angular drift. CONDOR's
stability loss, from random workspace starts, ties the task-space policy to that latent system, so
every start ends on the contour. Demonstrations ending on the curve can be imitated as well.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import losses
from ..config import Config
from ..data.types import Contour, Dataset
from ..model import Params, make_model
from ..rollout import rollout
from .condor import Method, sample_windows


class ContinuousData(NamedTuple):
    """Training data of the continuous case (a pytree of arrays, normalised units).

    Attributes:
        goals: ``(n_points, 2)`` the ordered contour: every point is a goal.
        theta: ``(n_points,)`` the orientation assigned to each contour point.
        negatives: ``(n_negatives, 2)`` hard negatives near the contour.
        negative_ring: ``(n_negatives,)`` +k for the k-th outer ring, -k for the k-th inner ring.
        x_min, x_max: ``(2,)`` workspace bounds in data units.
        vel_min, vel_max: ``(2,)`` the decoder's output range per step (``-/+ config.contour_speed``).
        demos: optional :class:`~mamp_jax.data.Dataset` of demonstrations ending on the curve (same
            workspace), for the imitation term; ``None`` without.
    """

    goals: jnp.ndarray
    theta: jnp.ndarray
    negatives: jnp.ndarray
    negative_ring: jnp.ndarray
    x_min: jnp.ndarray
    x_max: jnp.ndarray
    vel_min: jnp.ndarray
    vel_max: jnp.ndarray
    demos: Dataset | None = None

    @property
    def dim(self) -> int:
        return self.goals.shape[-1]


def continuous_data(contour: Contour, config: Config, demos: Dataset | None = None) -> ContinuousData:
    """:class:`ContinuousData` of a :class:`~mamp_jax.data.Contour` (and optional demonstrations)."""
    points = np.asarray(contour.points, np.float32)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 8:
        raise ValueError(f"contour: points must be (n_points >= 8, 2), got {points.shape}")
    if demos is not None and demos.dim != 2:
        raise ValueError(f"demos for a contour must be 2-D, got dim {demos.dim}")
    speed = np.full(2, config.contour_speed, np.float32)
    return ContinuousData(jnp.asarray(points), jnp.asarray(contour.theta, jnp.float32),
                          jnp.asarray(contour.negatives, jnp.float32), jnp.asarray(contour.negative_ring, jnp.int32),
                          jnp.asarray(contour.x_min, jnp.float32),
                          jnp.asarray(contour.x_max, jnp.float32), jnp.asarray(-speed), jnp.asarray(speed), demos)


def make_continuous(config: Config, dim: int = 2) -> Method:
    """The continuous-case method: stability + contrastive norm + orientation (+ imitation) losses."""
    if dim != 2:
        raise ValueError(f"the continuous case is defined for 2-D contours, got dim {dim}")
    model = make_model(config, dim)
    horizon = config.stability_window - 1
    batch = config.batch_size

    def loss(net, stats, key, data: ContinuousData, step=0):
        params = Params(net, stats)
        k_curve, k_negative, k_space, k_demo = jax.random.split(key, 4)
        on_curve = jax.random.randint(k_curve, (batch,), 0, data.goals.shape[0])
        curve, theta = data.goals[on_curve], data.theta[on_curve]
        x0 = jax.random.uniform(k_space, (batch, dim), minval=-1.0, maxval=1.0)
        states = rollout(lambda z: model.step_normalized(params, z), x0, horizon)  # (horizon + 1, B, 2)
        points = [states.reshape(-1, dim), curve]
        ring = None
        if config.hard_negatives:
            picked = jax.random.randint(k_negative, (batch,), 0, data.negatives.shape[0])
            points.append(data.negatives[picked])
            ring = data.negative_ring[picked]
        y = model.encode_normalized(params, jnp.concatenate(points))  # one encoder pass for every set
        y_task = y[: (horizon + 1) * batch].reshape(horizon + 1, batch, -1)
        y_curve = y[(horizon + 1) * batch:(horizon + 2) * batch]
        # Negatives: hard ones near the curve and the random workspace starts.
        y_negative = jnp.concatenate([y[(horizon + 2) * batch:], y_task[0]])

        y_latent = rollout(lambda v: v + model.latent_field(params, v, y_curve), y_task[0], horizon)
        stability = losses.stability(y_task, y_latent, config.stability_loss, config.margin,
                                     config.latent_step_margin)
        # The remaining components' equilibrium: 0, or the contour's mean latent goal ("circle_mean").
        rest = 0.0 if config.latent_dynamics == "circle" else jnp.mean(y_curve[:, 2:], axis=0)
        if config.norm_sides == "signed":
            outside = ~losses.inside_closed_curve(x0, data.goals)
            side = jnp.where(outside, 1.0, -1.0)
            if config.hard_negatives:
                side = jnp.concatenate([jnp.where(ring > 0, 1.0, -1.0), side])
            norm = losses.signed_norm(y_curve, y_negative, side, config.norm_margin, rest)
        else:
            norm = losses.contrastive_norm(y_curve, y_negative, config.norm_margin, rest)
        orientation = losses.orientation(y_curve, theta, config.orientation_loss, config.orientation_margin)
        total = config.stability_weight * stability + config.norm_weight * norm + \
            config.orientation_weight * orientation
        logs = {"stability": stability, "norm": norm, "orientation": orientation}
        if data.demos is not None and config.imitation_weight > 0:
            windows = sample_windows(k_demo, data.demos, batch)
            predicted = losses.imitation_rollout(lambda z: model.step_normalized(params, z), windows,
                                                 unroll=config.unroll)
            imitation = losses.window_mse(predicted, windows)
            total = total + config.imitation_weight * imitation
            logs["imitation"] = imitation
        return total, {"loss": total, **logs}

    return Method(model, loss)
