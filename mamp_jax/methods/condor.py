"""CONDOR (Perez-Dattari et al., 2023): imitation + contrastive stability around one latent attractor."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .. import losses
from ..config import Config
from ..model import Model, Params, make_model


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
        step = lambda z: model.step_normalized(params, z)
        imitation = losses.imitation(step, windows, unroll=config.unroll)

        # Stability is enforced everywhere in the box, not only along the demonstrations.
        x0 = jax.random.uniform(k_space, (config.batch_size, dim), minval=-1.0, maxval=1.0)
        y_task, y_latent = losses.stability_rollouts(
            lambda z: model.encode_normalized(params, z), step, lambda y: model.latent_field(params, y),
            x0, config.stability_window - 1)
        stability = losses.stability(y_task, y_latent, config.stability_loss,
                                     config.margin if config.stability_loss == "contrastive"
                                     else config.triplet_margin)

        total = config.imitation_weight * imitation + config.stability_weight * stability
        return total, {"loss": total, "imitation": imitation, "stability": stability}

    return Method(model, loss)
