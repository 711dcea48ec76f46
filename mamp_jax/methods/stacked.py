"""Baseline: stacked single-attractor CONDOR models, one per goal, the workspace split by distance.

Each goal's demonstrations train their own CONDOR model (all goals at once, ``vmap`` over the goal
axis); the combined policy applies the model whose goal is nearest to the current state (in data
units). Nothing couples the models, so nothing prevents the boundaries between the regions from
trapping states: the thesis' "multiple single-attractor Condor" row of Table 1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..data.types import Dataset, denormalize
from ..model import Model, Params, data_unit_functions, make_model

__all__ = ["goal_keys", "make_stacked_model", "single_goal_config", "split_by_goal"]


def single_goal_config(config: Config) -> Config:
    """The CONDOR configuration each of the stacked models trains with."""
    return config.replace(method="condor", latent_dynamics="single", n_goals=1, mapping_weight=0.0)


def split_by_goal(data: Dataset) -> Dataset:
    """``(n_goals, ...)`` stack of single-goal datasets, one per goal of ``data``.

    Goal ``k``'s dataset holds the demonstrations that end at goal ``k`` (``data.goal_ids``), then
    padding entries of length 0 so every goal has as many entries as the most populated one; training
    never samples the padding. The workspace box and velocity bounds stay those of the whole set.
    """
    ids = np.asarray(data.goal_ids)
    n_goals = int(np.asarray(data.goals).shape[0])
    members = [np.flatnonzero(ids == k) for k in range(n_goals)]
    if any(m.size == 0 for m in members):
        empty = [k for k, m in enumerate(members) if m.size == 0]
        raise ValueError(f"goal(s) {empty} have no demonstration ending there; cannot train one model per goal")
    width = max(m.size for m in members)
    index = np.stack([np.concatenate([m, np.full(width - m.size, m[0])]) for m in members])
    real = np.stack([np.arange(width) < m.size for m in members])
    lengths = np.where(real, np.asarray(data.lengths)[index], 0).astype(np.int32)
    tile = lambda a: np.broadcast_to(np.asarray(a), (n_goals,) + np.asarray(a).shape).copy()
    return Dataset(
        demos=np.asarray(data.demos)[index], lengths=lengths, windows=np.asarray(data.windows)[index],
        goals=np.asarray(data.goals)[:, None, :], goal_ids=np.zeros((n_goals, width), np.int32),
        x_min=tile(data.x_min), x_max=tile(data.x_max), vel_min=tile(data.vel_min), vel_max=tile(data.vel_max),
    )


def goal_keys(keys, n_goals: int):
    """``(n_runs * n_goals,)`` keys: goal ``k`` of run ``r`` trains with ``fold_in(keys[r], k)``."""
    return jax.vmap(lambda key: jax.vmap(lambda k: jax.random.fold_in(key, k))(jnp.arange(n_goals)))(
        keys).reshape(-1)


def make_stacked_model(config: Config, dim: int) -> Model:
    """The combined model: ``params.net`` leaves carry a leading ``n_goals`` axis, ``params.stats`` is the
    whole set's (all goals)."""
    sub = make_model(single_goal_config(config), dim)

    def nearest_goal(params, z):
        s = params.stats
        offsets = denormalize(z, s.x_min, s.x_max)[..., None, :] - denormalize(s.goals, s.x_min, s.x_max)
        return jnp.argmin(jnp.sum(offsets**2, axis=-1), axis=-1)  # (...,)

    def per_model(fn, params, z):
        """``fn`` of every sub-model, ``(n_goals, ...)``, and the one of the model in charge at ``z``."""
        outs = jax.vmap(lambda net, goal: fn(Params(net, params.stats._replace(goals=goal[None])), z))(
            params.net, params.stats.goals)
        pick = nearest_goal(params, z)
        return jnp.take_along_axis(outs, pick[None, ..., None], axis=0)[0]

    def init(key, stats):
        keys = jax.random.split(key, stats.goals.shape[0])
        return Params(jax.vmap(lambda k: sub.init(k, stats).net)(keys), stats)

    def encode_normalized(params, z):
        return per_model(sub.encode_normalized, params, z)

    # Each sub-model anchors its own goal, computing its anchors at each call: no shared anchors.
    def velocity_normalized(params, z, anchors=None):
        return per_model(sub.velocity_normalized, params, z)

    def step_normalized(params, z, anchors=None):
        return per_model(sub.step_normalized, params, z)

    def step_with_latent(params, z, anchors=None):
        return encode_normalized(params, z), step_normalized(params, z)

    def latent_goals(params):
        return jax.vmap(lambda net, goal: sub.encode_normalized(Params(net, params.stats), goal))(
            params.net, params.stats.goals)

    def latent_field(params, y, latent_goals_=None):
        raise NotImplementedError("stacked_condor has one latent space per goal; use the sub-models' fields")

    encode, velocity, policy = data_unit_functions(encode_normalized, step_normalized)

    return Model(init, encode_normalized, velocity_normalized, step_normalized, step_with_latent, latent_field,
                 latent_goals, lambda params: None, encode, velocity, policy, config, dim, sub.layers)
