"""Tool-centre-point kinematics of the scene's arm in MJX: pose, Jacobian, damped-least-squares IK step.

Every function is pure and works on one arm; ``jax.vmap`` batches them over arms. Joint vectors ``q`` are
the arm's 7 joint angles ``(7,)``; the rest of ``qpos`` (fingers, box) is left as it is in ``data``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .scene import N_JOINTS


class Arm(NamedTuple):
    """Static indices of the arm in a compiled scene (Python ints, closed over by jitted code)."""

    tcp_site: int
    tcp_body: int
    q_lower: np.ndarray  # (7,) joint limits (rad)
    q_upper: np.ndarray


def arm_of(model) -> Arm:
    """Indices and joint limits of the arm in a compiled :class:`mujoco.MjModel` of the scene."""
    site = model.site("tcp")
    return Arm(int(site.id), int(site.bodyid[0]), np.asarray(model.jnt_range[:N_JOINTS, 0]),
               np.asarray(model.jnt_range[:N_JOINTS, 1]))


def with_arm(data, q):
    """``data`` with the arm's joint angles set to ``q`` ``(7,)``."""
    return data.replace(qpos=data.qpos.at[:N_JOINTS].set(q))


def positions(mx, data):
    """Kinematics and centre-of-mass quantities (what the Jacobian needs) for ``data.qpos``."""
    from mujoco import mjx

    return mjx.com_pos(mx, mjx.kinematics(mx, data))


def tcp_pose(arm: Arm, data):
    """``(position (3,), rotation (3, 3))`` of the tool centre point in metres, from computed kinematics."""
    return data.site_xpos[arm.tcp_site], data.site_xmat[arm.tcp_site].reshape(3, 3)


def tcp_jacobian(mx, arm: Arm, data):
    """``(6, 7)`` Jacobian of the TCP (linear rows first, then angular) with respect to the arm's joints."""
    from mujoco import mjx

    jacp, jacr = mjx.jac(mx, data, data.site_xpos[arm.tcp_site], jnp.asarray(arm.tcp_body))
    return jnp.concatenate([jacp[:N_JOINTS].T, jacr[:N_JOINTS].T], axis=0)


def rotation_error(rot, rot_desired):
    """Axis-angle-like error ``(3,)`` that rotates ``rot`` towards ``rot_desired`` (small-angle exact)."""
    return 0.5 * jnp.sum(jnp.cross(rot.T, rot_desired.T), axis=0)


def dls_step(jacobian, error, damping: float):
    """Damped least squares: ``J^T (J J^T + damping^2 I)^-1 error`` (joint increment ``(7,)``)."""
    jjt = jacobian @ jacobian.T
    return jacobian.T @ jnp.linalg.solve(jjt + damping**2 * jnp.eye(jjt.shape[0]), error)


def manipulability(jacobian):
    """Yoshikawa's measure ``sqrt(det(J J^T))`` of the ``(6, 7)`` Jacobian (0 at a singularity)."""
    return jnp.sqrt(jnp.maximum(jnp.linalg.det(jacobian @ jacobian.T), 0.0))


def ik_step(mx, arm: Arm, data, q, position, rotation, damping: float, orientation_weight: float):
    """``q`` moved by one damped-least-squares step towards the TCP ``position`` (m) and ``rotation``, the
    orientation error and Jacobian rows weighted by ``orientation_weight``; clipped to the joint limits.
    ``data`` must hold the kinematics of ``q`` (:func:`positions`)."""
    pos, rot = tcp_pose(arm, data)
    error = jnp.concatenate([position - pos, orientation_weight * rotation_error(rot, rotation)])
    jac = tcp_jacobian(mx, arm, data).at[3:].multiply(orientation_weight)
    return jnp.clip(q + dls_step(jac, error, damping), arm.q_lower, arm.q_upper)


def solve_ik(mx, arm: Arm, data, q0, position, rotation, iterations: int = 50, damping: float = 0.05,
             orientation_weight: float = 0.3):
    """Joint angles ``(7,)`` whose TCP reaches ``position`` (m) and ``rotation`` (purely kinematic: no
    dynamics), by ``iterations`` damped-least-squares steps from ``q0``, clipped to the joint limits."""

    def body(q, _):
        d = positions(mx, with_arm(data, q))
        return ik_step(mx, arm, d, q, position, rotation, damping, orientation_weight), None

    return jax.lax.scan(body, jnp.asarray(q0), None, length=iterations)[0]
