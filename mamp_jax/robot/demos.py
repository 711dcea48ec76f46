"""Kinesthetic-like demonstrations recorded in simulation, and recorded joint trajectories turned into poses.

:func:`generate` draws start poses above the table, plans for each a smooth, curved approach to one handle
(a cubic Bezier through a random side-way control point, arriving from above, minimum-jerk timing, a
little low-pass noise, the orientation turning to the grasp orientation on the way) and follows it with
the arm's damped-least-squares IK, recording the joint angles, as a teacher moving the arm by hand would.
:func:`joints_to_poses` is the same forward-kinematics pipeline for any recorded joint trajectories
(``(n_demos, T, 7)`` radians, e.g. read from files): positions in millimetres and unit quaternions
``(w, x, y, z)``, sign-continuous (:func:`mamp_jax.data.poses.poses_from_matrices`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import kinematics as kin
from .scene import GRASP_ROTATION, MM_PER_M, N_JOINTS, READY_QPOS, SceneConfig


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    demos_per_handle: int = 5
    n_points: int = 200  # samples per demonstration (50 Hz: 4 s)
    start_low: tuple[float, float, float] = (0.35, -0.35, 0.45)  # box of start TCP positions (m)
    start_high: tuple[float, float, float] = (0.65, 0.35, 0.62)
    start_tilt_deg: float = 20.0  # start orientations: tool-down tilted by up to this
    approach_height: float = 0.12  # the last control point is this far above the handle
    wiggle: float = 0.12  # size of the random side-way control point (m)
    noise_mm: float = 1.5  # low-pass hand tremor on the planned path
    ik_iterations: int = 8  # IK iterations per sample while following the path
    seed: int = 0


def _min_jerk(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _bezier(p0, p1, p2, p3, s):
    s = s[:, None]
    return (1 - s) ** 3 * p0 + 3 * (1 - s) ** 2 * s * p1 + 3 * (1 - s) * s**2 * p2 + s**3 * p3


def _random_rotation_near(rotation, max_deg: float, rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(0.0, max_deg))
    return (Rotation.from_rotvec(angle * axis) * Rotation.from_matrix(rotation)).as_matrix()


def plan_paths(scene: SceneConfig, config: DemoConfig):
    """Planned TCP paths ``(n, T, 3)`` (m), rotations ``(n, T, 3, 3)`` and each demo's handle ``(n,)``."""
    from scipy.spatial.transform import Rotation, Slerp

    rng = np.random.default_rng(config.seed)
    handles = scene.handle_positions()
    s = _min_jerk(config.n_points)
    paths, rotations, goal = [], [], []
    for handle in range(len(handles)):
        for _ in range(config.demos_per_handle):
            start = rng.uniform(config.start_low, config.start_high)
            end = handles[handle]
            above = end + [0.0, 0.0, config.approach_height]
            side = rng.normal(size=3) * config.wiggle
            side[2] = abs(side[2])
            path = _bezier(start, 0.5 * (start + above) + side, above, end, s)
            tremor = _low_pass(rng.normal(size=path.shape), 15) * config.noise_mm / MM_PER_M
            path = path + tremor * np.sin(np.pi * s)[:, None]  # no tremor at the start and at the goal
            r0 = _random_rotation_near(GRASP_ROTATION, config.start_tilt_deg, rng)
            turn = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([r0, GRASP_ROTATION])))
            rotations.append(turn(np.clip(s / 0.7, 0.0, 1.0)).as_matrix())
            paths.append(path)
            goal.append(handle)
    return np.stack(paths), np.stack(rotations), np.asarray(goal)


def _low_pass(x, width: int):
    kernel = np.hanning(2 * width + 1)
    kernel /= kernel.sum()
    return np.stack([np.convolve(x[:, i], kernel, mode="same") for i in range(x.shape[1])], axis=1) * np.sqrt(width)


def follow(model, paths, rotations, config: DemoConfig):
    """Joint angles ``(n, T, 7)`` that follow the planned TCP ``paths`` ``(n, T, 3)`` and ``rotations``: IK from
    the ready configuration to each start, then a few IK iterations per sample (vmapped over demos)."""
    from mujoco import mjx

    mx = mjx.put_model(model)
    arm = kin.arm_of(model)
    data = mjx.make_data(mx).replace(qpos=jnp.asarray(model.key("ready").qpos, jnp.float32))

    def one(path, rots):
        q0 = kin.solve_ik(mx, arm, data, jnp.asarray(READY_QPOS), path[0], rots[0], iterations=100)

        def body(q, target):
            q = kin.solve_ik(mx, arm, data, q, target[0], target[1], iterations=config.ik_iterations)
            return q, q

        return jax.lax.scan(body, q0, (path, rots))[1]

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(paths, jnp.float32), jnp.asarray(rotations, jnp.float32)))


@jax.jit
def _batched_tcp_pose(mx, arm, data, q):
    # The model is an argument, not a closure: further calls with the same scene and batch shape (recording,
    # converting, reading back) reuse one compiled program.
    return jax.vmap(lambda qq: kin.tcp_pose(arm, kin.positions(mx, kin.with_arm(data, qq))))(q)


def tcp_poses(model, joints):
    """TCP positions ``(..., 3)`` (m) and rotations ``(..., 3, 3)`` of joint angles ``(..., 7)``."""
    from mujoco import mjx

    mx = mjx.put_model(model)
    data = mjx.make_data(mx)
    flat = jnp.asarray(joints, jnp.float32).reshape(-1, N_JOINTS)
    pos, rot = _batched_tcp_pose(mx, kin.arm_of(model), data, flat)
    shape = np.shape(joints)[:-1]
    return np.asarray(pos).reshape(*shape, 3), np.asarray(rot).reshape(*shape, 3, 3)


def joints_to_poses(model, joints):
    """Poses ``(px, py, pz [mm], qw, qx, qy, qz)`` of joint trajectories (rad): an ``(n, T, 7)`` array gives
    ``(n, T, 7)``; a list of ``(T_i, 7)`` arrays (any lengths) a list of ``(T_i, 7)``. All points go through
    one forward-kinematics call; each demo's quaternions are made sign-continuous on their own."""
    from ..data.poses import poses_from_matrices

    ragged = isinstance(joints, (list, tuple))
    if not ragged:
        array = np.asarray(joints, np.float64)
        if array.ndim != 3 or array.shape[-1] != N_JOINTS:
            raise ValueError(f"joint trajectories: expected (n_demos, T, {N_JOINTS}) radians, got shape {array.shape}")
        joints = list(array)
    demos = [np.asarray(j, np.float64) for j in joints]
    for demo in demos:
        if demo.ndim != 2 or demo.shape[-1] != N_JOINTS:
            raise ValueError(f"joint trajectories: expected (n_demos, T, {N_JOINTS}) radians, got a demo of shape "
                             f"{demo.shape}")
    flat = np.concatenate(demos)
    if not np.isfinite(flat).all():
        raise ValueError("joint trajectories: non-finite value (NaN/inf)")
    pos, rot = tcp_poses(model, flat)
    cuts = np.cumsum([len(d) for d in demos])[:-1]
    poses = [poses_from_matrices(p * MM_PER_M, r) for p, r in zip(np.split(pos, cuts), np.split(rot, cuts))]
    return poses if ragged else np.stack(poses)


def generate(model, scene: SceneConfig | None = None, config: DemoConfig | None = None):
    """``(joints (n, T, 7), poses (n, T, 7), handle (n,))`` of ``2 * demos_per_handle`` recorded demos."""
    scene, config = scene or SceneConfig(), config or DemoConfig()
    paths, rotations, handle = plan_paths(scene, config)
    joints = follow(model, paths, rotations, config)
    return joints, joints_to_poses(model, joints), handle


def save(out: Path, joints, poses, handle) -> list[Path]:
    """One ``.npy`` per demo in ``out/{joints,poses,positions}/demo_XX.npy`` (the project's demo format:
    ``files:out/positions`` trains a position model, ``files:out/poses`` a pose model); written to a
    temporary folder first, so a failure leaves nothing half-written."""
    import shutil
    import tempfile

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".demos-", dir=out.parent))
    try:
        positions = [np.asarray(p)[:, :3] for p in poses]  # the demos may differ in length
        for name, arrays in (("joints", joints), ("poses", poses), ("positions", positions)):
            (tmp / name).mkdir()
            for i, a in enumerate(arrays):
                np.save(tmp / name / f"demo_{i:02d}.npy", np.asarray(a, np.float32))
        np.save(tmp / "handle.npy", np.asarray(handle))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(out.rglob("*.npy"))
