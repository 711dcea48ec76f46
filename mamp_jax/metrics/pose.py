"""Pose metrics: how far converged states are from the nearest goal, in position (data units) and orientation
(degrees). :func:`pose_errors` is for R^3 x S^3 states ``(..., 7)`` = ``(px, py, pz, qw, qx, qy, qz)``;
:func:`space_errors` for any :class:`~mamp_jax.manifolds.Space` (Euclidean parts together as the position,
the worst sphere part as the angle: the rotation angle for S^3, q and -q alike, the great-circle angle for
other spheres)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..manifolds import POSE, Space, euclidean_mask, great_circle, quat_angle


class PoseErrors(NamedTuple):
    """Per state: the goal pose it is nearest to and its errors to that goal.

    Attributes:
        nearest: ``(n,)`` index of the nearest goal pose, nearness measured in tolerance units
            ``max(position_error / position_tolerance, angle_error / angle_tolerance)``.
        position_error: ``(n,)`` distance to that goal's position (data units; 0 without Euclidean parts).
        angle_error: ``(n,)`` angle to that goal's orientation (degrees; 0 without sphere parts).
        converged: ``(n,)`` True where both errors are within their tolerances.
    """

    nearest: jnp.ndarray
    position_error: jnp.ndarray
    angle_error: jnp.ndarray
    converged: jnp.ndarray

    @property
    def converged_pct(self):
        return 100.0 * jnp.mean(self.converged, axis=-1)


def sphere_angle(a, b, space: Space):
    """``(...)`` the largest angle in degrees between the sphere parts of ``a`` and ``b`` (``(..., dim)``,
    broadcasting): the rotation angle for S^3 parts (q and -q alike), the great-circle angle for other spheres;
    ``0`` without sphere parts."""
    out = 0.0
    for part, s in zip(space.parts, space.slices):
        if part.kind == "S":
            radians = quat_angle(a[..., s], b[..., s]) if part.size == 4 else great_circle(a[..., s], b[..., s], 0.0)
            out = jnp.maximum(out, jnp.degrees(radians))
    return out


def space_errors(states, goals, space: Space, position_tolerance: float = 10.0,
                 angle_tolerance: float = 5.0) -> PoseErrors:
    """Errors of ``states`` ``(n, dim)`` to the nearest of ``goals`` ``(n_goals, dim)`` in ``space``."""
    states, goals = jnp.asarray(states), jnp.asarray(goals)
    mask = euclidean_mask(space)
    diff = jnp.where(mask, states[:, None, :] - goals[None, :, :], 0.0)
    position = jnp.sqrt(jnp.sum(diff * diff, axis=-1))  # (n, n_goals)
    angle = sphere_angle(states[:, None, :], goals[None, :, :], space) + jnp.zeros_like(position)
    score = jnp.maximum(position / position_tolerance, angle / angle_tolerance)
    nearest = jnp.argmin(score, axis=-1)
    pick = lambda a: jnp.take_along_axis(a, nearest[:, None], axis=-1)[:, 0]
    p, a = pick(position), pick(angle)
    return PoseErrors(nearest, p, a, (p <= position_tolerance) & (a <= angle_tolerance))


def pose_errors(states, goal_poses, position_tolerance: float = 10.0, angle_tolerance: float = 5.0) -> PoseErrors:
    """Errors of R^3 x S^3 ``states`` ``(n, 7)`` to the nearest of ``goal_poses`` ``(n_goals, 7)``.

    Defaults: 10 data units (1 cm when positions are in mm) and 5 degrees, the orientation issue's target.
    """
    return space_errors(states, goal_poses, POSE, position_tolerance, angle_tolerance)


__all__ = ["PoseErrors", "pose_errors", "space_errors", "sphere_angle"]
