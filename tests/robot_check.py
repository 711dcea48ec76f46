"""Runs the MJX robot checks in their own process (MJX needs XLA_FLAGS=--xla_cpu_use_fusion_emitters=false, set
before JAX starts; the rest of the suite runs without it). Prints one JSON object; tests/test_robot.py asserts."""

import json
import sys
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mamp_jax.data.files import load_files
from mamp_jax.robot import demos
from mamp_jax.robot import kinematics as kin
from mamp_jax.robot import simulate as sim
from mamp_jax.robot.scene import GRASP_ROTATION, MM_PER_M, READY_QPOS, SceneConfig, build_scene

out = {}
model = build_scene(contacts=False)
arm = kin.arm_of(model)
mx = mjx.put_model(model)
data = mjx.make_data(mx).replace(qpos=jnp.asarray(model.key("ready").qpos, jnp.float32))

# Jacobian against forward differences of the TCP position (autodiff through MJX kinematics).
q = jnp.asarray(READY_QPOS) + 0.1
d = kin.positions(mx, kin.with_arm(data, q))
jac = kin.tcp_jacobian(mx, arm, d)
jac_ad = jax.jacfwd(lambda qq: kin.tcp_pose(arm, kin.positions(mx, kin.with_arm(data, qq)))[0])(q)
out["jacobian_error"] = float(jnp.max(jnp.abs(jac[:3] - jac_ad)))
out["manipulability_ready"] = float(kin.manipulability(jac))
stretched = jnp.zeros(7)  # the arm straight up: a singular configuration
out["manipulability_stretched"] = float(kin.manipulability(
    kin.tcp_jacobian(mx, arm, kin.positions(mx, kin.with_arm(data, stretched)))))

# IK to a reachable pose.
target = jnp.array([0.5, 0.1, 0.4])
q_ik = jax.jit(lambda: kin.solve_ik(mx, arm, data, jnp.asarray(READY_QPOS), target, jnp.asarray(GRASP_ROTATION),
                                    iterations=100))()
pos, rot = kin.tcp_pose(arm, kin.positions(mx, kin.with_arm(data, q_ik)))
out["ik_position_error_mm"] = float(jnp.linalg.norm(pos - target) * MM_PER_M)
out["ik_angle_error_deg"] = float(np.degrees(np.arccos(np.clip((np.trace(np.asarray(rot).T @ GRASP_ROTATION) - 1) / 2,
                                                                -1, 1))))

# Demonstrations: 1 per handle, recorded, saved, read back by the file loader.
config = demos.DemoConfig(demos_per_handle=1, n_points=60, ik_iterations=6)
joints, poses, handle = demos.generate(model, config=config)
handles_mm = SceneConfig().handle_positions() * MM_PER_M
out["demo_end_error_mm"] = float(np.max(np.linalg.norm(poses[:, -1, :3] - handles_mm[handle], axis=-1)))
out["demo_quat_norm_error"] = float(np.max(np.abs(np.linalg.norm(poses[..., 3:], axis=-1) - 1)))
out["demo_joints_in_limits"] = bool(np.all((joints >= arm.q_lower - 1e-6) & (joints <= arm.q_upper + 1e-6)))
out["demo_roundtrip_error"] = float(np.max(np.abs(demos.joints_to_poses(model, joints) - poses)))
out["demo_path_length_mm"] = [float(np.sum(np.linalg.norm(np.diff(p[:, :3], axis=0), axis=-1))) for p in poses]
out["demo_straight_mm"] = [float(np.linalg.norm(p[-1, :3] - p[0, :3])) for p in poses]
with tempfile.TemporaryDirectory() as tmp:
    demos.save(f"{tmp}/demos", joints, poses, handle)
    loaded = load_files(f"{tmp}/demos/positions")
    out["loaded_shapes"] = [list(np.shape(a)) for a in loaded]
for bad, label in ((np.zeros((2, 5)), "shape"), (np.full((1, 5, 7), np.nan), "nan")):
    try:
        demos.joints_to_poses(model, bad)
        out[f"bad_joints_{label}"] = "accepted"
    except ValueError as e:
        out[f"bad_joints_{label}"] = str(e)

# Closed loop with a known field, in millimetres.
h = jnp.asarray(handles_mm, jnp.float32)


def oracle(x):  # 4 mm per step to the nearest handle; with contacts arriving from above (80 mm over it
    delta = h[jnp.argmin(jnp.linalg.norm(h - x, axis=-1))] - x  # until within 15 mm in x, y)
    if with_contacts:
        delta = jnp.where(jnp.linalg.norm(delta[:2]) > 15.0, delta + jnp.array([0.0, 0.0, 80.0]), delta)
    return x + delta * jnp.minimum(1.0, 4.0 / (jnp.linalg.norm(delta) + 1e-6))


arms = int(sys.argv[1]) if len(sys.argv) > 1 else 4
scenarios = sys.argv[2].split(",") if len(sys.argv) > 2 else sim.SCENARIOS
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 170
with_contacts = len(sys.argv) > 4 and sys.argv[4] == "contacts"
if with_contacts:  # grasp and lift with real contacts
    model = build_scene(contacts=True)
for scenario in scenarios:
    cfg = sim.SimConfig(scenario=scenario, arms=arms, steps=steps)
    result = sim.simulate(model, oracle, cfg)
    m = sim.metrics(result, cfg, model)
    box = np.asarray(result.traces.box)
    m["box_travel_mm"] = float(np.max(np.linalg.norm(box - box[:, :1], axis=-1)) * MM_PER_M)
    m["phases_seen"] = sorted({int(p) for p in np.unique(np.asarray(result.traces.phase))})
    out[scenario] = m
print("ROBOT_CHECK " + json.dumps(out))
