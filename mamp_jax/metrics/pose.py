"""Pose metrics for R^3 x S^3 states ``(..., 7)`` = ``(px, py, pz, qw, qx, qy, qz)``: how far converged states are
from the nearest goal pose, in position (data units) and orientation (degrees, sign-invariant)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..manifolds import quat_angle


class PoseErrors(NamedTuple):
    """Per state: the goal pose it is nearest to and its errors to that goal.

    Attributes:
        nearest: ``(n,)`` index of the nearest goal pose, nearness measured in tolerance units
            ``max(position_error / position_tolerance, angle_error / angle_tolerance)``.
        position_error: ``(n,)`` distance to that goal's position (data units).
        angle_error: ``(n,)`` rotation angle to that goal's orientation (degrees, q and -q alike).
        converged: ``(n,)`` True where both errors are within their tolerances.
    """

    nearest: jnp.ndarray
    position_error: jnp.ndarray
    angle_error: jnp.ndarray
    converged: jnp.ndarray

    @property
    def converged_pct(self):
        return 100.0 * jnp.mean(self.converged, axis=-1)


def pose_errors(states, goal_poses, position_tolerance: float = 10.0, angle_tolerance: float = 5.0) -> PoseErrors:
    """Errors of ``states`` ``(n, 7)`` to the nearest of ``goal_poses`` ``(n_goals, 7)``.

    Defaults: 10 data units (1 cm when positions are in mm) and 5 degrees, the orientation issue's target.
    """
    states, goal_poses = jnp.asarray(states), jnp.asarray(goal_poses)
    position = jnp.linalg.norm(states[:, None, :3] - goal_poses[None, :, :3], axis=-1)  # (n, n_goals)
    angle = jnp.degrees(quat_angle(states[:, None, 3:], goal_poses[None, :, 3:]))
    score = jnp.maximum(position / position_tolerance, angle / angle_tolerance)
    nearest = jnp.argmin(score, axis=-1)
    pick = lambda a: jnp.take_along_axis(a, nearest[:, None], axis=-1)[:, 0]
    p, a = pick(position), pick(angle)
    return PoseErrors(nearest, p, a, (p <= position_tolerance) & (a <= angle_tolerance))


__all__ = ["PoseErrors", "pose_errors"]
