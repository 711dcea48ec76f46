"""CONDOR (Perez-Dattari et al., 2023) and Multi-Condor (the thesis' section 3.1).

CONDOR: imitation + contrastive stability around one latent attractor. Multi-Condor: the same losses
around a multi-goal latent field (:mod:`mamp_jax.dynamics`), the goals encoded inside the step, plus the
teacher-forcing loss that maps each encoded goal onto a reference latent point with a decaying weight.
The ablations of the thesis' Table 1 are the same loss with some weights at zero
(:data:`mamp_jax.config.METHODS`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import losses, nn
from ..config import Config
from ..model import Model, Params, make_model
from ..rollout import rollout


class Method(NamedTuple):
    """A learning method: its model and a pure loss ``(net, stats, key, data, step) -> (loss, aux)``.

    ``step`` is the iteration number (for weights that change during training).
    """

    model: Model
    loss: Callable


def sample_windows(key, data, batch_size: int):
    """``(batch, window, dim)`` imitation windows at uniformly drawn (demo, time) pairs.

    Demonstrations of length 0 are padding (see :func:`mamp_jax.methods.stacked.split_by_goal`); they
    come last and are never drawn.
    """
    k_demo, k_time = jax.random.split(key)
    n_real = jnp.sum(data.lengths > 0)
    demo = jax.random.randint(k_demo, (batch_size,), 0, n_real)
    t = jnp.floor(jax.random.uniform(k_time, (batch_size,)) * data.lengths[demo]).astype(jnp.int32)
    return data.windows[demo, t]


def references(config: Config, n_goals: int):
    """``(n_goals, latent_dim)`` teacher-forcing targets named by ``config.mapping_refs``."""
    if config.mapping_refs == "onehot":
        return losses.reference_points(n_goals, config.latent_dim, config.mapping_distance)
    # Random directions, fixed seed, all of norm mapping_distance / sqrt(2) (pairs about that far apart).
    directions = jax.random.normal(jax.random.key(0), (n_goals, config.latent_dim))
    directions = directions / jnp.linalg.norm(directions, axis=-1, keepdims=True)
    return jnp.abs(directions) * (config.mapping_distance / jnp.sqrt(2.0))


_REMAT_POLICIES = {"step": jax.checkpoint_policies.nothing_saveable,
                   "dots": jax.checkpoint_policies.dots_saveable}


def rematerialised(fn: Callable, params, mode: str) -> Callable:
    """``z -> fn(params, z)`` with what ``Config.remat`` keeps of it for the backward pass: ``"off"`` all
    activations, ``"step"``/``"dots"`` under ``jax.checkpoint``'s policies, ``"bfloat16"`` all of them stored
    in bfloat16 (:func:`stored_in_bfloat16`)."""
    if mode == "bfloat16":
        return functools.partial(stored_in_bfloat16(fn), params)
    step = functools.partial(fn, params)
    if mode == "off":
        return step
    return jax.checkpoint(step, policy=_REMAT_POLICIES[mode])


@jax.tree_util.register_pytree_node_class
class _Stored:
    """A pullback's residuals as stored (``leaves``), with its structure and their own dtypes as static data."""

    def __init__(self, leaves, treedef, dtypes: tuple):
        self.leaves, self.treedef, self.dtypes = leaves, treedef, dtypes

    def tree_flatten(self):
        return self.leaves, (self.treedef, self.dtypes)

    @classmethod
    def tree_unflatten(cls, aux, leaves):
        return cls(list(leaves), *aux)


def stored_in_bfloat16(fn: Callable) -> Callable:
    """``fn(params, z)`` with the same forward pass, whose backward pass reads its stored float32 activations
    rounded to bfloat16: half the memory traffic between the passes, which is what bounds many vmapped
    models on a GPU. The parameters themselves are kept as they are; the gradient is approximate (each
    stored activation rounded to 8 mantissa bits), the loss exact."""

    @jax.custom_vjp
    def wrapped(params, z):
        return fn(params, z)

    def forward(params, z):
        out, pullback = jax.vjp(fn, params, z)
        kept = {id(leaf) for leaf in jax.tree.leaves(params)}
        leaves, treedef = jax.tree.flatten(pullback)
        if not all(hasattr(leaf, "dtype") for leaf in leaves):  # the pullback must expose its residuals
            raise NotImplementedError(f"Config.remat='bfloat16' needs jax.vjp's pullback to be a pytree of its "
                                      f"residual arrays, which it is not in JAX {jax.__version__}; use remat='off'")
        stored = [leaf.astype(jnp.bfloat16) if leaf.dtype == jnp.float32 and leaf.ndim and id(leaf) not in kept
                  else leaf for leaf in leaves]
        return out, _Stored(stored, treedef, tuple(leaf.dtype for leaf in leaves))

    def backward(stored, cotangent):
        leaves = [leaf.astype(dtype) for leaf, dtype in zip(stored.leaves, stored.dtypes)]
        return jax.tree.unflatten(stored.treedef, leaves)(cotangent)

    wrapped.defvjp(forward, backward)
    return wrapped


def make_condor(config: Config, dim: int, layers: nn.Layers | None = None) -> Method:
    """CONDOR, or Multi-Condor when ``config.latent_dynamics`` is a multi-goal field; ``layers``: how its
    networks compute (:class:`~mamp_jax.nn.Layers`, default float32)."""
    model = make_model(config, dim, layers)
    use_imitation = config.imitation_weight > 0
    use_stability = config.stability_weight > 0
    use_mapping = config.mapping_weight > 0

    def loss(net, stats, key, data, step=0):
        params = Params(net, stats)
        k_demo, k_space = jax.random.split(key)
        windows = sample_windows(k_demo, data, config.batch_size)
        # Stability is enforced everywhere in the box, not only along the demonstrations.
        x0 = jax.random.uniform(k_space, (config.batch_size, dim), minval=-1.0, maxval=1.0)

        predicted, y_task, latent_goals = rollouts(params, windows, x0)
        zero = jnp.zeros((), jnp.float32)
        imitation = losses.window_mse(predicted, windows) if use_imitation else zero
        if use_stability:
            y_latent = rollout(lambda y: y + model.latent_field(params, y, latent_goals), y_task[0], horizon,
                               unroll=model.unroll())
            margin = config.margin if config.stability_loss == "contrastive" else config.triplet_margin
            stability = losses.stability(y_task, y_latent, config.stability_loss, margin,
                                         config.latent_step_margin)
        else:
            stability = zero
        total = config.imitation_weight * imitation + config.stability_weight * stability
        logs = {"imitation": imitation, "stability": stability}
        if use_mapping:
            weight = losses.decayed_weight(config.mapping_weight, config.mapping_decay, step)
            if config.latent_dynamics == "partitioned":
                mapping = losses.partitioned_prior(latent_goals)
            else:
                mapping = losses.mapping(latent_goals, references(config, latent_goals.shape[0]))
            total = total + weight * mapping
            logs.update(mapping=mapping, mapping_weight=weight)
        return total, {"loss": total, **logs}

    horizon = config.stability_window - 1
    n_imitation = config.window - 1

    def rollouts(params, windows, x0):
        """Imitation predictions ``(window - 1, B, dim)``, stability latents ``(horizon + 1, B, latent)`` and
        the latent goals ``(n_goals, latent)``. Skipped parts are ``None``."""
        # The anchored step's goal velocities, once per loss evaluation: every step of every rollout reads them.
        anchored = (params, model.anchors(params))
        step = rematerialised(lambda pa, z: model.step_normalized(pa[0], z, pa[1]), anchored, config.remat)
        step_with_latent = rematerialised(lambda pa, z: model.step_with_latent(pa[0], z, pa[1]), anchored,
                                          config.remat)
        goals = params.stats.goals
        if not use_stability:
            predicted = losses.imitation_rollout(step, windows, unroll=model.unroll(config.unroll))
            return predicted, None, model.latent_goals(params)
        if not use_imitation:
            states = rollout(step, jnp.concatenate([x0, goals]), horizon, unroll=model.unroll())
            y = model.encode_normalized(params, states)
            return None, y[:, :x0.shape[0]], y[0, x0.shape[0]:]
        if not (config.shared_rollout and horizon + 1 <= n_imitation):
            predicted = losses.imitation_rollout(step, windows, unroll=model.unroll(config.unroll))
            y_task = model.encode_normalized(params, rollout(step, x0, horizon, unroll=model.unroll()))
            return predicted, y_task, model.latent_goals(params)
        # The first horizon + 1 steps advance the imitation starts, the stability starts (and, in the first
        # step, the goals) as one batch; psi of each state comes with its step.
        batch = windows.shape[0]
        z = jnp.concatenate([windows[:, 0], x0, goals])
        head, y_task = [], []
        for k in range(horizon + 1):
            y, z = step_with_latent(z)
            if k == 0:
                latent_goals = y[2 * batch:]
                y, z = y[:2 * batch], z[:2 * batch]
            head.append(z[:batch])
            y_task.append(y[batch:])
        tail = rollout(step, z[:batch], n_imitation - horizon - 1, unroll=model.unroll(config.unroll))[1:]
        return jnp.concatenate([jnp.stack(head), tail]), jnp.stack(y_task), latent_goals

    return Method(model, loss)
