"""CONDOR (Perez-Dattari et al., 2023): imitation + contrastive stability around one latent attractor."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import losses
from ..config import Config
from ..model import Model, Params, make_model
from ..rollout import rollout


class Method(NamedTuple):
    """A learning method: its model and a pure loss ``(net, stats, key, data) -> (loss, aux)``."""

    model: Model
    loss: Callable


def sample_windows(key, data, batch_size: int):
    """``(batch, window, dim)`` imitation windows at uniformly drawn (demo, time) pairs."""
    k_demo, k_time = jax.random.split(key)
    demo = jax.random.randint(k_demo, (batch_size,), 0, data.demos.shape[0])
    t = jnp.floor(jax.random.uniform(k_time, (batch_size,)) * data.lengths[demo]).astype(jnp.int32)
    return data.windows[demo, t]


def make_condor(config: Config, dim: int) -> Method:
    model = make_model(config, dim)

    def loss(net, stats, key, data):
        params = Params(net, stats)
        k_demo, k_space = jax.random.split(key)
        windows = sample_windows(k_demo, data, config.batch_size)
        # Stability is enforced everywhere in the box, not only along the demonstrations.
        x0 = jax.random.uniform(k_space, (config.batch_size, dim), minval=-1.0, maxval=1.0)

        predicted, y_task, y_goal = rollouts(params, windows, x0)
        imitation = losses.window_mse(predicted, windows)
        y_latent = rollout(lambda y: y + model.latent_field(params, y, y_goal), y_task[0], horizon)
        margin = config.margin if config.stability_loss == "contrastive" else config.triplet_margin
        stability = losses.stability(y_task, y_latent, config.stability_loss, margin, config.latent_step_margin)

        total = config.imitation_weight * imitation + config.stability_weight * stability
        return total, {"loss": total, "imitation": imitation, "stability": stability}

    horizon = config.stability_window - 1
    n_imitation = config.window - 1

    def rollouts(params, windows, x0):
        """Imitation predictions ``(window - 1, B, dim)``, stability latents ``(horizon + 1, B, latent)`` and
        the latent goal ``(latent,)``."""
        step = lambda z: model.step_normalized(params, z)
        if not (config.shared_rollout and horizon + 1 <= n_imitation):
            predicted = losses.imitation_rollout(step, windows, unroll=config.unroll)
            y_task = model.encode_normalized(params, rollout(step, x0, horizon))
            return predicted, y_task, model.latent_goal(params)
        # The first horizon + 1 steps advance the imitation starts, the stability starts (and, in the first
        # step, the goal) as one batch; psi of each state comes with its step.
        batch = windows.shape[0]
        z = jnp.concatenate([windows[:, 0], x0, params.stats.goals[:1]])
        head, y_task = [], []
        for k in range(horizon + 1):
            y, z = model.step_with_latent(params, z)
            if k == 0:
                y_goal = y[2 * batch]
                y, z = y[:2 * batch], z[:2 * batch]
            head.append(z[:batch])
            y_task.append(y[batch:])
        tail = rollout(step, z[:batch], n_imitation - horizon - 1, unroll=config.unroll)[1:]
        return jnp.concatenate([jnp.stack(head), tail]), jnp.stack(y_task), y_goal

    return Method(model, loss)
