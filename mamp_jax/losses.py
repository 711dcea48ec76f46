"""Loss terms, one small pure function each. Batches are ``(batch, ...)``; results are scalars."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from .rollout import rollout

_EPS = 1e-12  # keeps sqrt differentiable at zero distance


def _sq_dist(a, b):
    return jnp.sum((a - b) ** 2, axis=-1)


def imitation(step: Callable, windows, unroll: int | bool | str = 1):
    """Mean squared error of an Euler rollout against demonstration windows.

    The rollout starts at ``windows[:, 0]`` and runs ``window - 1`` steps; gradients flow through the
    whole window (backpropagation through time).

    Args:
        step: ``(batch, dim) -> (batch, dim)`` one step of the task-space system.
        windows: ``(batch, window, dim)`` consecutive demonstration states.
    """
    return window_mse(imitation_rollout(step, windows, unroll), windows)


def imitation_rollout(step: Callable, windows, unroll: int | bool | str = 1):
    """``(window - 1, batch, dim)`` states of the rollout from ``windows[:, 0]`` (the start excluded)."""
    return rollout(step, windows[:, 0], windows.shape[1] - 1, unroll=unroll)[1:]


def window_mse(predicted, windows):
    """MSE of predicted states ``(window - 1, batch, dim)`` against ``windows[:, 1:]``."""
    return jnp.mean((predicted - jnp.swapaxes(windows[:, 1:], 0, 1)) ** 2)


def contrastive(anchor, positive, negative, margin: float):
    """CONDOR's contrastive term: pull ``anchor`` onto ``positive``, push it ``margin`` from ``negative``.

    ``0.5 * mean`` over the positive and negative pairs taken together, as in CONDOR, so that
    published weights and margins carry over unchanged.
    """
    pull = _sq_dist(anchor, positive)
    push = jax.nn.relu(margin - jnp.sqrt(_sq_dist(anchor, negative) + _EPS)) ** 2
    return 0.25 * (jnp.mean(pull) + jnp.mean(push))


def triplet(anchor, positive, negative, margin: float, swap: bool = True):
    """Triplet variant: ``relu(d(a, p) - d(a, n) + margin)`` with squared distances.

    With ``swap`` the negative distance is the smaller of ``d(a, n)`` and ``d(p, n)`` (harder negative).
    """
    d_pos = _sq_dist(anchor, positive)
    d_neg = _sq_dist(anchor, negative)
    if swap:
        d_neg = jnp.minimum(d_neg, _sq_dist(positive, negative))
    return jnp.mean(jax.nn.relu(d_pos - d_neg + margin))


def stability(y_task, y_latent, kind: str, margin: float, latent_step_margin: bool = False):
    """Stability loss averaged over the horizon: match ``y_latent[k]`` and separate ``y_task[k-1]``.

    With ``latent_step_margin`` the separation margin of each sample is capped by the length of the
    designed latent system's own step there, ``min(margin, |y_latent[k] - y_latent[k-1]|)``: the push
    then fades where the latent system itself slows down, at its goal, instead of forbidding an
    equilibrium there.
    """
    term = contrastive if kind == "contrastive" else triplet
    margins = jnp.full(y_task.shape[:-1], margin)[1:]
    if latent_step_margin:
        step = jnp.sqrt(_sq_dist(y_latent[1:], y_latent[:-1]) + _EPS)
        margins = jnp.minimum(margins, jax.lax.stop_gradient(step))
    per_step = jax.vmap(term)(y_task[1:], y_latent[1:], y_task[:-1], margins)
    return jnp.mean(per_step)


def reference_points(n_goals: int, latent_dim: int, distance: float):
    """``(n_goals, latent_dim)`` default teacher-forcing targets: ``distance / sqrt(2)`` times the first
    ``n_goals`` unit vectors, so every pair is ``distance`` apart and all are non-negative (the encoder's
    GELU output can reach them)."""
    if n_goals > latent_dim:
        raise ValueError(f"n_goals={n_goals} reference points need latent_dim >= n_goals (got {latent_dim})")
    return jnp.eye(n_goals, latent_dim) * (distance / jnp.sqrt(2.0))


def mapping(latent_goals, references):
    """Teacher-forcing (mapping) loss ``MSE(psi(goal_i), ref_i)`` over goals and latent components."""
    return jnp.mean((latent_goals - references) ** 2)


def partitioned_prior(latent_goals):
    """The partitioned system's prior (thesis eq. 7): the two goals' last latent component to -1 and +1,
    the other components onto their mean."""
    head = latent_goals[:, :-1]
    spread = jnp.mean((head - jax.lax.stop_gradient(jnp.mean(head, axis=0))) ** 2)
    return spread + 0.5 * ((latent_goals[0, -1] + 1.0) ** 2 + (latent_goals[1, -1] - 1.0) ** 2)


def decayed_weight(weight: float, decay: float, step):
    """``weight * decay ** step``: the teacher-forcing weight after ``step`` iterations (decay 1 keeps it)."""
    if decay == 1.0:
        return jnp.asarray(weight, jnp.float32)
    return weight * jnp.power(jnp.float32(decay), jnp.asarray(step, jnp.float32))


# --- Continuous case (thesis section 3.2) -------------------------------------------------------------


def contrastive_norm(y_curve, y_negative, margin: float, rest_target=None):
    """The contrastive norm (eq. 13): curve points onto ``|y[:2]| = 1``, negatives away from it.

    ``y_curve`` ``(n, latent)`` encodes points of the goal curve: ``((|y[:2]|^2 - 1)^2)`` is pulled to 0.
    ``y_negative`` ``(m, latent)`` encodes hard negatives and random workspace points: the hinge
    ``max(0, margin - (|y[:2]|^2 - 1)^2)`` pushes them at least ``margin`` off the circle in that measure
    (without negatives the encoder maps the whole workspace onto the circle).

    ``rest_target`` (broadcastable to ``y[..., 2:]``): where the remaining components of the latent field
    settle (0, or the contour's mean latent goal). The curve term then also pulls ``y[2:]`` there, so the
    encoded contour lies on the latent attractor set itself, not only above the circle: without it the
    contour points are no equilibria of the latent field and the flow crosses the contour (measured: every
    grid start of the star ended at one interior point, 100 % spurious). ``None`` leaves ``y[2:]`` free.
    """
    off = (jnp.sum(y_negative[..., :2] ** 2, axis=-1) - 1.0) ** 2
    return _on_curve(y_curve, rest_target) + jnp.mean(jax.nn.relu(margin - off))


def _on_curve(y_curve, rest_target):
    """The norm losses' curve term: ``(|y[:2]|^2 - 1)^2`` plus, with ``rest_target``, ``|y[2:] - target|^2``."""
    on = (jnp.sum(y_curve[..., :2] ** 2, axis=-1) - 1.0) ** 2
    if rest_target is not None:
        on = on + jnp.sum((y_curve[..., 2:] - rest_target) ** 2, axis=-1)
    return jnp.mean(on)


def signed_norm(y_curve, y_negative, side, margin: float, rest_target=None):
    """A one-sided contrastive norm: negatives outside the curve to ``|y[:2]|^2 >= 1 + sqrt(margin)``, inside
    to ``<= 1 - sqrt(margin)`` (``side`` ``(m,)``: +1 outside, -1 inside).

    Eq. 13 only asks negatives to be off the circle, either way; then the latent radius need not grow
    monotonically across the contour and the circle's logistic pull can point away from the contour in
    task space. With sides the radius orders inside < contour < outside, the same threshold
    (``|r^2 - 1| >= sqrt(margin)``) as eq. 13. The curve term is :func:`contrastive_norm`'s.
    """
    excess = jnp.sum(y_negative[..., :2] ** 2, axis=-1) - 1.0
    return _on_curve(y_curve, rest_target) + jnp.mean(jax.nn.relu(jnp.sqrt(margin) - side * excess) ** 2)


def inside_closed_curve(points, curve):
    """``(n,)`` True where ``points`` ``(n, 2)`` are inside the closed polygon ``curve`` ``(m, 2)`` (winding
    number; vectorised over points and edges)."""
    a = curve[None, :, :] - points[:, None, :]
    b = jnp.roll(curve, -1, axis=0)[None, :, :] - points[:, None, :]
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = jnp.sum(a * b, axis=-1)
    winding = jnp.sum(jnp.arctan2(cross, dot), axis=-1) / (2.0 * jnp.pi)
    return jnp.abs(winding) > 0.5


def latent_angle(y):
    """``theta = atan2(y[1], y[0])`` of latent states ``(..., latent)``, in ``(-pi, pi]``."""
    return jnp.arctan2(y[..., 1], y[..., 0])


def angle_features(theta):
    """``z(theta) = (sin theta, cos theta)``: continuous across the +-pi cut."""
    return jnp.stack([jnp.sin(theta), jnp.cos(theta)], axis=-1)


ORIENTATION_LOSSES = ("none", "mse_theta", "mse_z", "contrastive_theta", "contrastive_z")


def orientation(y_curve, theta, kind: str, margin: float):
    """The orientation mapping: curve point ``i`` to the latent angle ``theta[i]`` assigned along the curve.

    ``kind``: ``"mse_theta"`` (MSE on the angle itself: discontinuous at +-pi), ``"mse_z"`` (MSE on
    :func:`angle_features`), ``"contrastive_theta"`` / ``"contrastive_z"`` (the same distances with a
    tolerance: ``max(0, d - margin)`` per point, so deviations below ``margin`` cost nothing), ``"none"``.

    The thesis prints the contrastive form as ``max(0, margin - MSE)``; that hinge is zero only when the
    prediction is *far* from its target and would push orientations apart, the opposite of the stated
    intent ("encourages similarity while tolerating small deviations"), so the tolerance form is used.
    ``z`` of the prediction is ``y[:2] / |y[:2]|``: no atan2 is differentiated for the ``_z`` variants.
    """
    if kind == "none":
        return jnp.zeros((), jnp.float32)
    if kind.endswith("_theta"):
        d = (latent_angle(y_curve) - theta) ** 2
    else:
        plane = y_curve[..., :2]
        unit = plane / jnp.sqrt(jnp.sum(plane**2, axis=-1, keepdims=True) + 1e-12)
        predicted = jnp.stack([unit[..., 1], unit[..., 0]], axis=-1)  # (sin, cos) = (y1, y0) / r
        d = jnp.sum((predicted - angle_features(theta)) ** 2, axis=-1) / 2.0
    if kind.startswith("contrastive"):
        d = jax.nn.relu(d - margin)
    return jnp.mean(d)


def wrapped_angle_error(predicted, target):
    """``|predicted - target|`` on the circle, in ``[0, pi]`` (radians)."""
    return jnp.abs(jnp.mod(predicted - target + jnp.pi, 2.0 * jnp.pi) - jnp.pi)
