"""PUMA loss pieces for multiple goals (thesis section 3.3): goal selection, triplet stability, boundary.

All functions are pure and jit/grad friendly; batches are batch-first except the stability window, which is
``(window, batch, latent)`` (time first, as a ``lax.scan`` rollout stacks it).

Distances are pluggable: ``distance(a, b)`` is any callable reducing the last axis with broadcasting over the
leading ones, returning ``a.shape[:-1]`` broadcast with ``b.shape[:-1]``. The default is
:func:`mamp_jax.manifolds.euclidean_distance`; a :class:`mamp_jax.manifolds.Space` (or its ``.distance``)
gives the per-space metric (great-circle on sphere parts).

Goal selection (which goal ``y_g*`` the stability loss pulls a sampled state towards):

* ``"task"``   (a) :func:`select_goal_task`: the goal nearest to the state in task space;
* ``"latent"`` (b) :func:`select_goal_latent`: the latent goal nearest to the latent state;
* ``"demo"``   (c) :func:`select_goal_demo`, the default (thesis eq. 18-19): the goal of the demonstration whose
  point is nearest to the latent state. (a) and (b) can send a state lying on one demonstration to another
  demonstration's goal when that goal happens to be nearer (demonstrations passing near each other's goals,
  thesis Fig. 22); (c) follows the demonstration the state is on.

Each is a brute-force nearest neighbour, ``argmin`` over a ``(batch, n_candidates)`` distance matrix computed on
device (no KD-tree): memory is ``batch x n_candidates`` floats for the matrix (for (c) ``n_candidates`` is the
number of demonstration points, ``n_demos * T``); the ``(batch, n_candidates, dim)`` broadcast inside
``distance`` is normally fused into the reduction by XLA. E.g. a batch of 256 against 10 demos of 1000 points
is 2.56 M floats (10 MB).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from ..manifolds import euclidean_distance

Distance = Callable[[jax.Array, jax.Array], jax.Array]
SELECTIONS = ("task", "latent", "demo")
DEFAULT_SELECTION = "demo"


def nearest(points, candidates, distance: Distance = euclidean_distance):
    """``(batch,)`` index of the candidate nearest to each of ``points`` ``(batch, dim)``; ``candidates (n, dim)``."""
    points, candidates = jnp.asarray(points), jnp.asarray(candidates)
    if points.ndim != 2 or candidates.ndim != 2 or points.shape[-1] != candidates.shape[-1]:
        raise ValueError(f"expected points (batch, dim) and candidates (n, dim), got {points.shape} and "
                         f"{candidates.shape}")
    return jnp.argmin(distance(points[:, None, :], candidates[None, :, :]), axis=1)


def select_goal_task(x, goals, distance: Distance = euclidean_distance):
    """(a) Index ``(batch,)`` of the goal nearest to each task-space state ``x (batch, dim)``; ``goals (n, dim)``."""
    return nearest(x, goals, distance)


def select_goal_latent(y, latent_goals, distance: Distance = euclidean_distance):
    """(b) Index ``(batch,)`` of the latent goal nearest to each latent state ``y (batch, latent)``."""
    return nearest(y, latent_goals, distance)


def select_goal_demo(y, demo_latents, demo_goal_ids, distance: Distance = euclidean_distance):
    """(c) Goal index ``(batch,)`` of the demonstration point nearest to each latent state ``y (batch, latent)``.

    ``demo_latents`` is either ``(n_points, latent)`` with ``demo_goal_ids (n_points,)`` (the goal of each point's
    demonstration) or ``(n_demos, T, latent)`` with ``demo_goal_ids (n_demos,)`` (as in ``Demos.goal_ids``).
    """
    demo_latents, demo_goal_ids = jnp.asarray(demo_latents), jnp.asarray(demo_goal_ids)
    if demo_latents.ndim == 3:
        n_demos, T, _ = demo_latents.shape
        if demo_goal_ids.shape == (n_demos,):
            demo_goal_ids = jnp.repeat(demo_goal_ids, T)
        demo_latents = demo_latents.reshape(n_demos * T, -1)
    if demo_goal_ids.shape != demo_latents.shape[:1]:
        raise ValueError(f"demo_goal_ids {demo_goal_ids.shape} do not match demo points {demo_latents.shape}")
    return demo_goal_ids[nearest(y, demo_latents, distance)]


def select_goal(method: str = DEFAULT_SELECTION, *, x=None, y=None, goals=None, latent_goals=None,
                demo_latents=None, demo_goal_ids=None, distance: Distance = euclidean_distance):
    """Dispatch on ``method`` in :data:`SELECTIONS` ("task" needs ``x, goals``; "latent" ``y, latent_goals``;
    "demo" ``y, demo_latents, demo_goal_ids``). Returns goal indices ``(batch,)``."""
    if method == "task":
        return select_goal_task(x, goals, distance)
    if method == "latent":
        return select_goal_latent(y, latent_goals, distance)
    if method == "demo":
        return select_goal_demo(y, demo_latents, demo_goal_ids, distance)
    raise ValueError(f"goal selection must be one of {SELECTIONS}, got {method!r}")


def triplet_stability(y_window, y_goal_selected, margin: float, distance: Distance = euclidean_distance):
    """Triplet stability loss: ``mean_b sum_t max(0, m + d(g, y(t+1)) - d(g, y(t)))``, ``t = 0 .. window-2``.

    Args:
        y_window: ``(window, batch, latent)`` latent rollout, time first.
        y_goal_selected: ``(batch, latent)`` the selected goal of each sample (e.g. ``latent_goals[idx]``), or
            ``(window, batch, latent)`` a goal per time step (the pair ``t -> t+1`` uses the goal of ``t``).
        margin: ``m``; each step must get closer to its goal by at least ``m`` to cost nothing.
    Returns:
        scalar, summed over the window and averaged over the batch.
    """
    y_window, g = jnp.asarray(y_window), jnp.asarray(y_goal_selected)
    if y_window.ndim != 3:
        raise ValueError(f"y_window must be (window, batch, latent), got {y_window.shape}")
    g = g[None] if g.ndim == 2 else g[:-1]
    hinge = jax.nn.relu(margin + distance(g, y_window[1:]) - distance(g, y_window[:-1]))  # (window - 1, batch)
    return jnp.mean(jnp.sum(hinge, axis=0))


def boundary_loss(x, velocity, eps: float, weight: float = 1.0, include_outside: bool = False):
    """Penalise velocities pointing out of the box ``[-1, 1]^d`` at states near its faces (thesis 3.3.3).

    For every state ``x (batch, d)`` with velocity ``velocity (batch, d)`` and each of the ``2 d`` faces, the face
    is active when the state is within ``eps`` of it (``|x_i - 1| < eps`` or ``|x_i + 1| < eps``; with
    ``include_outside`` also any state beyond it, ``x_i > 1 - eps`` / ``x_i < -1 + eps``), and costs
    ``relu(<v, n_out>)``, the outward velocity component (``n_out = +e_i`` on the upper face, ``-e_i`` on the
    lower). Normalisation: ``weight * mean_b [ (1 / (2 d)) * sum_faces active * relu(<v, n_out>) ]``, i.e. the sum
    over faces divided by ``2 d`` and averaged over the batch (inactive faces count as zero, they are not
    dropped from the average). The activity mask carries no gradient; the gradient flows through ``velocity``.
    """
    x, v = jnp.asarray(x), jnp.asarray(velocity)
    if x.ndim != 2 or x.shape != v.shape:
        raise ValueError(f"expected x and velocity (batch, d) of one shape, got {x.shape} and {v.shape}")
    if include_outside:
        upper, lower = x > 1.0 - eps, x < -1.0 + eps
    else:
        upper, lower = jnp.abs(x - 1.0) < eps, jnp.abs(x + 1.0) < eps
    per_face = jnp.where(upper, jax.nn.relu(v), 0.0) + jnp.where(lower, jax.nn.relu(-v), 0.0)  # (batch, d)
    return weight * jnp.mean(jnp.sum(per_face, axis=-1) / (2 * x.shape[-1]))
