"""Runs the MJX robot checks in their own process (MJX needs XLA_FLAGS=--xla_cpu_use_fusion_emitters=false, set
before JAX starts; the rest of the suite runs without it). Prints one JSON object;
tests/integration/test_robot_simulation.py asserts."""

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

# MJX kinematics jitted: op by op they dispatch hundreds of small programs (40 s on 2 CPU cores against 5 s).
tcp_pose = jax.jit(lambda q: kin.tcp_pose(arm, kin.positions(mx, kin.with_arm(data, q))))


# The Jacobian against autodiff of the TCP position through MJX kinematics.
@jax.jit
def jacobians(q):
    analytic = kin.tcp_jacobian(mx, arm, kin.positions(mx, kin.with_arm(data, q)))
    return analytic, jax.jacfwd(lambda qq: tcp_pose(qq)[0])(q)


jac, jac_ad = jacobians(jnp.asarray(READY_QPOS) + 0.1)
out["jacobian_error"] = float(jnp.max(jnp.abs(jac[:3] - jac_ad)))
out["manipulability_ready"] = float(kin.manipulability(jac))
stretched = jnp.zeros(7)  # the arm straight up: a singular configuration
out["manipulability_stretched"] = float(kin.manipulability(jacobians(stretched)[0]))

# IK to a reachable pose.
target = jnp.array([0.5, 0.1, 0.4])
q_ik = jax.jit(lambda: kin.solve_ik(mx, arm, data, jnp.asarray(READY_QPOS), target, jnp.asarray(GRASP_ROTATION),
                                    iterations=100))()
pos, rot = tcp_pose(q_ik)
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
    # Recorded joint files go through the same pipeline (mamp robot-demos --joints).
    from mamp_jax.robot.job import demos_job

    summary = demos_job(f"{tmp}/converted", joints_from=f"{tmp}/demos/joints")
    converted = load_files(f"{tmp}/converted/poses")
    out["converted_error"] = float(max(np.max(np.abs(c - p)) for c, p in zip(converted, poses)))
    out["converted_handles"] = summary["handles"]
    np.save(f"{tmp}/three.npy", np.random.default_rng(0).normal(size=(20, 3)))
    try:
        demos_job(f"{tmp}/bad", joints_from=f"{tmp}/three.npy")
        out["converted_bad"] = "accepted"
    except ValueError as e:
        out["converted_bad"] = str(e)
for bad, label in ((np.zeros((2, 5)), "shape"), (np.full((1, 5, 7), np.nan), "nan")):
    try:
        demos.joints_to_poses(model, bad)
        out[f"bad_joints_{label}"] = "accepted"
    except ValueError as e:
        out[f"bad_joints_{label}"] = str(e)

# Closed loop with a known field, in millimetres.
h = jnp.asarray(handles_mm, jnp.float32)


def oracle(x):  # to the nearest handle, a fifth of the way per step, at most 4 mm; with contacts arriving from
    delta = h[jnp.argmin(jnp.linalg.norm(h - x, axis=-1))] - x  # above (80 mm over it until within 15 mm in x, y)
    if with_contacts:
        delta = jnp.where(jnp.linalg.norm(delta[:2]) > 15.0, delta + jnp.array([0.0, 0.0, 80.0]), delta)
    return x + delta * jnp.minimum(0.2, 4.0 / (jnp.linalg.norm(delta) + 1e-6))


arms = int(sys.argv[1]) if len(sys.argv) > 1 else 4
scenarios = sys.argv[2].split(",") if len(sys.argv) > 2 else sim.SCENARIOS
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 320
with_contacts = len(sys.argv) > 4 and sys.argv[4] == "contacts"
if with_contacts:  # grasp and lift with real contacts
    model = build_scene(contacts=True)
for scenario in scenarios:
    cfg = sim.SimConfig(scenario=scenario, arms=arms, steps=steps)
    simulator = sim.Simulator(model, sim.position_policy(oracle), cfg)
    result = simulator()
    if scenario == "static":  # a second call with other starts reuses the compiled program
        again = simulator(seed=cfg.seed + 1)
        out["second_call"] = {"compilations": simulator.compilations, "compile_seconds": again.compile_seconds,
                              "starts_differ": bool(np.any(np.asarray(again.traces.qpos[0]) !=
                                                           np.asarray(result.traces.qpos[0]))),
                              "success_pct": sim.metrics(again, cfg, model)["success_pct"]}
    m = sim.metrics(result, cfg, model)
    box = np.asarray(result.traces.box)
    m["box_travel_mm"] = float(np.max(np.linalg.norm(box - box[:, :1], axis=-1)) * MM_PER_M)
    m["phases_seen"] = sorted({int(p) for p in np.unique(np.asarray(result.traces.phase))})
    m["trace_qpos_shape"] = list(np.shape(result.traces.qpos))
    m["grasp_error_set"] = bool(np.isfinite(np.asarray(result.states.grasp_error)).all())
    out[scenario] = m

# Arms simulated in batches (SimConfig.arm_batch, the last batch padded) match one call (argument "batched").
if "batched" in sys.argv[4:]:
    whole = sim.simulate(model, sim.position_policy(oracle), sim.SimConfig(arms=5, steps=20))
    batched = sim.simulate(model, sim.position_policy(oracle), sim.SimConfig(arms=5, steps=20, arm_batch=2))
    out["batched_tcp_difference"] = float(np.max(np.abs(np.asarray(whole.traces.tcp) -
                                                        np.asarray(batched.traces.tcp))))
    out["batched_shape"] = list(np.shape(batched.traces.tcp))

# The pose policy's quaternion round trip: a pose "model" that keeps the orientation it is given and steps
# the position like the oracle returns the measured rotation as its target.
rot = jnp.asarray(GRASP_ROTATION) @ jnp.asarray(sim._tilted(jax.random.key(3), jnp.eye(3), 30.0))
goals = np.concatenate([handles_mm, np.tile([[0.0, 1.0, 0.0, 0.0]], (2, 1))], axis=1)
pose_step = jax.jit(sim.pose_policy(lambda x: jnp.concatenate([oracle(x[:3]), x[3:]]), goals))
x_next, rot_next = pose_step(jnp.array([500.0, 0.0, 300.0]), rot)
out["pose_policy_rotation_error"] = float(jnp.max(jnp.abs(rot_next - rot)))
out["pose_policy_step_mm"] = float(jnp.linalg.norm(x_next - jnp.array([500.0, 0.0, 300.0])))
print("ROBOT_CHECK " + json.dumps(out))
