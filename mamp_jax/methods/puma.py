"""PUMA (Perez-Dattari et al., 2024) and its multi-goal extension (the thesis' section 3.3).

No latent system is designed: the encoder psi and the decoder phi are trained so that psi of every task-space
rollout approaches psi of a goal (a triplet loss: each step closer by at least a margin), with distances that
fit the geometry (Euclidean, or great-circle on the latent sphere, eq. 15-17). With several goals each sampled
start is assigned one by a selection function (:mod:`mamp_jax.methods.puma_losses`): (a) the nearest goal in task space,
(b) the nearest latent goal, or (c), the default, the goal of the demonstration whose point is nearest in
latent space (eq. 18-19). States may have sphere parts (R^3 x S^3 for a position and a unit quaternion,
``config.space``); they move by the exponential map, and the boundary loss (thesis 3.3.3) keeps the Euclidean
part's velocities at the faces of the box pointing inwards.

Sampled starts: uniform in the box on Euclidean parts, uniform on spheres, quaternions given the sign of the
goal they are most aligned with (:func:`mamp_jax.manifolds.canonical_quaternions`; q and -q are one rotation,
and the demonstrations live in one hemisphere). Goals are selected once per start (the rollout window is short).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import losses, manifolds, nn
from ..config import Config
from ..model import Params, make_model
from ..rollout import rollout
from . import puma_losses
from .condor import Method, sample_windows


def distances(config: Config, dim: int):
    """``(task_distance, latent_distance)`` of ``config.distance_metric`` for ``dim``-coordinate states."""
    if config.distance_metric == "spherical":
        return manifolds.space_for(config.space, dim).distance, manifolds.great_circle
    return manifolds.euclidean_distance, manifolds.euclidean_distance


def sample_starts(key, n: int, space: manifolds.Space, goals):
    """``(n, dim)`` stability starts in normalised units (see the module docstring)."""
    return manifolds.canonical_quaternions(manifolds.uniform_states(key, n, space), goals, space)


def make_puma(config: Config, dim: int, layers: nn.Layers | None = None) -> Method:
    """PUMA (``config.method == "puma"``, one goal) or multi-goal PUMA (``"multi_puma"``); ``layers``: how its
    networks compute (default float32)."""
    model = make_model(config, dim, layers)
    space = manifolds.space_for(config.space, dim)
    in_box = manifolds.euclidean_mask(space)
    task_distance, latent_distance = distances(config, dim)
    if config.selection_distance == "euclidean":
        select_task, select_latent = manifolds.euclidean_distance, manifolds.euclidean_distance
    else:
        select_task, select_latent = task_distance, latent_distance
    horizon = config.stability_window - 1
    use_imitation = config.imitation_weight > 0
    use_boundary = config.boundary_weight > 0 and in_box.any()

    def selected_goals(params, x0, y0, latent_goals, data):
        """``(batch,)`` goal index of each start, by ``config.goal_selection``."""
        if latent_goals.shape[0] == 1:
            return jnp.zeros(x0.shape[0], jnp.int32)
        if config.goal_selection == "task":
            return puma_losses.select_goal_task(x0, params.stats.goals, select_task)
        y0 = jax.lax.stop_gradient(y0)
        if config.goal_selection == "latent":
            return puma_losses.select_goal_latent(y0, jax.lax.stop_gradient(latent_goals), select_latent)
        demo_latents = jax.lax.stop_gradient(model.encode_normalized(params, data.demos))
        return puma_losses.select_goal_demo(y0, demo_latents, data.goal_ids, select_latent)

    def loss(net, stats, key, data, step=0):
        params = Params(net, stats)
        k_demo, k_space = jax.random.split(key)
        step_fn = model.stepper(params)
        zero = jnp.zeros((), jnp.float32)

        if use_imitation:
            windows = sample_windows(k_demo, data, config.batch_size)
            predicted = losses.imitation_rollout(step_fn, windows, unroll=model.unroll(config.unroll))
            imitation = losses.window_mse(predicted, windows)
        else:
            imitation = zero

        x0 = sample_starts(k_space, config.batch_size, space, stats.goals)
        xs = rollout(step_fn, x0, horizon, unroll=model.unroll())  # (horizon + 1, batch, dim)
        ys = model.encode_normalized(params, xs)
        latent_goals = model.latent_goals(params)
        goal_ids = selected_goals(params, x0, ys[0], latent_goals, data)
        stability = puma_losses.triplet_stability(ys, latent_goals[goal_ids], config.triplet_margin, latent_distance)

        total = config.imitation_weight * imitation + config.stability_weight * stability
        logs = {"imitation": imitation, "stability": stability}
        if use_boundary:
            # The decoder's own velocity (before the box clips it), at every state of the rollout.
            states = xs[:-1].reshape(-1, dim)
            velocity = model.velocity_normalized(params, states)
            boundary = puma_losses.boundary_loss(states[:, in_box], velocity[:, in_box], config.boundary_eps)
            total = total + config.boundary_weight * boundary
            logs["boundary"] = boundary
        return total, {"loss": total, **logs}

    return Method(model, loss)


__all__ = ["distances", "make_puma", "sample_starts"]
