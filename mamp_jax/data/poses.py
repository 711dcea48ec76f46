"""Synthetic end-effector pose demonstrations for PUMA-style learning: positions in R^3 and, optionally,
unit quaternions (R^3 x S^3), converging onto a few goal poses.

States are ``(T, 3)`` positions (mm, in a ``[0, 600]^3`` box: the reach of a manipulator's tabletop task, so a
1 cm tolerance is a real one) or ``(T, 7)``
poses ``(px, py, pz, qw, qx, qy, qz)`` with scalar-first unit quaternions (the convention of
:mod:`mamp_jax.manifolds`). Every demonstration eases into its goal (velocity 0 at the end); the
orientation follows the shortest slerp from a random start orientation to the goal's, so consecutive
quaternions share a hemisphere (checked with :func:`mamp_jax.manifolds.continuous_quaternions`).
"""

from __future__ import annotations

import numpy as np

from ..names import canonical

__all__ = ["POSE_SETS", "WORKSPACE_MM", "make_pose_set", "pose_demos", "pose_goals", "pose_set_space",
           "poses_from_matrices", "random_quaternions", "slerp"]

WORKSPACE_MM = 600.0  # edge of the cube the demonstrations start in


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """``(n, 4)`` uniformly random unit quaternions, ``w >= 0``."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``(len(s), 4)`` spherical interpolation from ``q0`` to ``q1`` (the shorter way round) at ``s`` in [0, 1]."""
    q1 = q1 if np.dot(q0, q1) >= 0 else -q1
    cos = np.clip(np.dot(q0, q1), -1.0, 1.0)
    angle = np.arccos(cos)
    s = np.asarray(s)[:, None]
    if angle < 1e-8:
        out = (1 - s) * q0 + s * q1
    else:
        out = (np.sin((1 - s) * angle) * q0 + np.sin(s * angle) * q1) / np.sin(angle)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def pose_goals(n_goals: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Goal positions ``(n_goals, 3)`` on a row through the box centre and goal quaternions ``(n_goals, 4)``
    at least 90 degrees apart (fixed per seed)."""
    if n_goals < 1:
        raise ValueError(f"pose goals: n_goals must be >= 1, got {n_goals}")
    rng = np.random.default_rng(1000 + seed)
    unit = WORKSPACE_MM / 100.0
    x = np.linspace(25.0, 75.0, n_goals) if n_goals > 1 else np.array([50.0])
    positions = unit * np.stack([x, np.full(n_goals, 50.0), np.full(n_goals, 30.0)], axis=1)
    quats = [random_quaternions(rng, 1)[0]]
    while len(quats) < n_goals:  # rejection: every pair of goal orientations >= 90 degrees apart
        q = random_quaternions(rng, 1)[0]
        if all(2 * np.arccos(min(1.0, abs(np.dot(q, p)))) >= np.pi / 2 for p in quats):
            quats.append(q)
    return positions, np.stack(quats)


def pose_demos(n_demos: int = 10, n_points: int = 200, n_goals: int = 2, orientation: bool = True,
               seed: int = 0, close_paths: bool = False) -> list[np.ndarray]:
    """Demonstrations ending at the :func:`pose_goals`, demo ``i`` at goal ``i % n_goals``.

    ``close_paths``: the starts of each goal's demonstrations lie next to another goal, so paths to
    different goals pass close to each other (the case where choosing the goal of the nearest
    demonstration point beats choosing the nearest goal).
    """
    if n_demos < n_goals:
        raise ValueError(f"pose demos: {n_demos} demos cannot reach {n_goals} goals (need n_demos >= n_goals)")
    if n_points < 2:
        raise ValueError(f"pose demos: n_points must be >= 2, got {n_points}")
    rng = np.random.default_rng(seed)
    unit = WORKSPACE_MM / 100.0
    goal_pos, goal_quat = pose_goals(n_goals, seed)
    t = np.linspace(0.0, 1.0, n_points)
    s = 1.0 - (1.0 - t) ** 3  # eases into the goal: zero velocity at the end
    demos = []
    for i in range(n_demos):
        g = i % n_goals
        if close_paths and n_goals > 1:
            start = goal_pos[(g + 1) % n_goals] + unit * (rng.normal(0.0, 6.0, 3) + [0.0, 0.0, 35.0])
        else:
            start = unit * rng.uniform(5.0, 95.0, 3)
        direction = goal_pos[g] - start
        normal = np.cross(direction, rng.normal(size=3))
        normal /= max(np.linalg.norm(normal), 1e-9)
        bend = rng.uniform(-0.2, 0.2) * np.linalg.norm(direction)
        position = start + s[:, None] * direction + bend * np.sin(np.pi * s)[:, None] * normal
        if orientation:
            q = slerp(random_quaternions(rng, 1)[0], goal_quat[g], s)
            q *= np.sign(np.dot(q[-1], goal_quat[g]))  # end exactly on the goal's representative
            demos.append(np.concatenate([position, q], axis=1))
        else:
            demos.append(position)
    return demos


# Built-in pose sets for ``poses:NAME`` specs: (orientation, close_paths); every set has 2 goal poses.
POSE_SETS = {
    "two_poses": (True, False),  # R^3 x S^3
    "two_poses_close": (True, True),  # R^3 x S^3, paths to the two goals pass close to each other
    "two_points": (False, False),  # R^3
    "two_points_close": (False, True),
}


def poses_from_matrices(positions, rotations) -> np.ndarray:
    """``(T, 7)`` poses ``(px, py, pz, qw, qx, qy, qz)`` from positions ``(T, 3)`` and rotation matrices
    ``(T, 3, 3)`` (e.g. a robot's recorded end-effector frames), quaternions made sign-continuous in time."""
    from ..manifolds import continuous_quaternions, quat_from_matrix

    positions, rotations = np.asarray(positions, np.float64), np.asarray(rotations, np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or rotations.shape != (len(positions), 3, 3):
        raise ValueError(f"poses_from_matrices: expected positions (T, 3) and rotations (T, 3, 3), got "
                         f"{positions.shape} and {rotations.shape}")
    if not (np.isfinite(positions).all() and np.isfinite(rotations).all()):
        raise ValueError("poses_from_matrices: non-finite value (NaN/inf) in the positions or rotations")
    quats = np.asarray(continuous_quaternions(quat_from_matrix(rotations)), np.float64)
    return np.concatenate([positions, quats], axis=1)


def pose_set_space(name: str) -> str:
    """The ``config.space`` of the built-in set ``name``: ``"R3xS3"`` with orientation, else ``"euclidean"``."""
    name = canonical(name, POSE_SETS) or name
    if name not in POSE_SETS:
        raise ValueError(f"unknown pose set {name!r} (valid: {', '.join(POSE_SETS)})")
    return "R3xS3" if POSE_SETS[name][0] else "euclidean"


def make_pose_set(name: str, seed: int = 0, n_demos: int = 10, n_points: int = 200) -> list[np.ndarray]:
    """The built-in set ``name`` of :data:`POSE_SETS`: ``n_demos`` demonstrations to 2 goal poses."""
    name = canonical(name, POSE_SETS) or name
    if name not in POSE_SETS:
        raise ValueError(f"unknown pose set {name!r} (valid: {', '.join(POSE_SETS)})")
    orientation, close = POSE_SETS[name]
    return pose_demos(n_demos=n_demos, n_points=n_points, n_goals=2, orientation=orientation, seed=seed,
                      close_paths=close)
