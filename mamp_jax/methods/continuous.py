"""The continuous case (the thesis' section 3.2): a whole closed curve of goals, e.g. an object's contour.

The encoder maps the contour onto the latent unit circle of the first two components (contrastive
norm, eq. 13), each contour point to its own angle (orientation mapping), and the latent field
(:func:`mamp_jax.dynamics.circle`) makes the circle attracting with no angular drift. CONDOR's
stability loss, from random workspace starts, ties the task-space policy to that latent system, so
every start ends on the contour. Demonstrations ending on the curve can be imitated as well.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import losses, nn
from ..config import Config
from ..data.contour_data import ContinuousData
from ..model import Params, make_model
from ..rollout import rollout
from .condor import Method, sample_windows


def make_continuous(config: Config, dim: int = 2, layers: nn.Layers | None = None) -> Method:
    """The continuous-case method: stability + contrastive norm + orientation (+ imitation) losses;
    ``layers``: how its networks compute (default float32)."""
    if dim != 2:
        raise ValueError(f"the continuous case is defined for 2-D contours, got dim {dim}")
    model = make_model(config, dim, layers)
    horizon = config.stability_window - 1
    batch = config.batch_size

    def loss(net, stats, key, data: ContinuousData, step=0):
        params = Params(net, stats)
        k_curve, k_negative, k_space, k_demo = jax.random.split(key, 4)
        on_curve = jax.random.randint(k_curve, (batch,), 0, data.goals.shape[0])
        curve, theta = data.goals[on_curve], data.theta[on_curve]
        x0 = jax.random.uniform(k_space, (batch, dim), minval=-1.0, maxval=1.0)
        # (horizon + 1, B, 2)
        states = rollout(lambda z: model.step_normalized(params, z), x0, horizon, unroll=model.unroll())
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

        y_latent = rollout(lambda v: v + model.latent_field(params, v, y_curve), y_task[0], horizon,
                           unroll=model.unroll())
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
                                                 unroll=model.unroll(config.unroll))
            imitation = losses.window_mse(predicted, windows)
            total = total + config.imitation_weight * imitation
            logs["imitation"] = imitation
        return total, {"loss": total, **logs}

    return Method(model, loss)
