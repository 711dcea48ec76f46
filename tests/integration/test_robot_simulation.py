"""The robot in MJX: kinematics, recorded demonstrations, the closed loop (slow: the simulation compiles for minutes
on a CPU).

MJX needs ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` before JAX starts, so the MJX checks run in
their own process (tests/integration/robot_check.py) and these tests assert on what it reports.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

mujoco = pytest.importorskip("mujoco")

from mamp_jax.robot.job import SIM_FLAG  # noqa: E402

CHECK = Path(__file__).with_name("robot_check.py")


def _run_check(*args, timeout=1500):
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {SIM_FLAG}".strip()}
    proc = subprocess.run([sys.executable, str(CHECK), *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("ROBOT_CHECK ")]
    assert line, proc.stdout[-2000:]
    return json.loads(line[-1][len("ROBOT_CHECK "):])


@pytest.fixture(scope="module")
def check():
    return _run_check(4, "static", 320)


def test_kinematics_jacobian_ik_and_manipulability(check):
    assert check["jacobian_error"] < 1e-5
    assert check["ik_position_error_mm"] < 1.0 and check["ik_angle_error_deg"] < 1.0
    assert check["manipulability_ready"] > 0.05 and check["manipulability_stretched"] < 1e-3


def test_recorded_demonstrations(check):
    assert check["demo_end_error_mm"] < 1.0  # they end at their handle
    assert check["demo_quat_norm_error"] < 1e-5 and check["demo_joints_in_limits"]
    assert check["demo_roundtrip_error"] < 1e-4  # the same FK pipeline reads recorded joints back
    assert all(p > 1.1 * s for p, s in zip(check["demo_path_length_mm"], check["demo_straight_mm"]))  # curved
    assert check["loaded_shapes"] == [[60, 3], [60, 3]]  # the project's demo format
    assert "expected (n_demos, T, 7)" in check["bad_joints_shape"] and "NaN" in check["bad_joints_nan"]
    assert check["converted_error"] < 1e-3 and check["converted_handles"] == [1, 1]  # mamp robot-demos --joints
    assert "three.npy" in check["converted_bad"] and "expected (n_demos, T, 7)" in check["converted_bad"]


def test_simulation_compiles_once_for_further_calls(check):
    second = check["second_call"]
    assert second["compilations"] == 1 and second["compile_seconds"] == 0.0
    assert second["starts_differ"] and second["success_pct"] == 100.0


def test_static_closed_loop_reaches_both_handles(check):
    m = check["static"]
    assert m["success_pct"] == 100.0 and m["nan_arms"] == 0
    assert min(m["handle_counts"]) >= 1 and m["final_position_error_mm_max"] <= 10.0
    assert m["final_orientation_error_deg_median"] < 5.0
    assert m["phases_seen"] == [0, 1, 2, 3, 4]  # reach, close, lift, home, done
    assert m["returned_home_pct"] == 100.0 and m["phase_counts"]["done"] == m["arms"]
    assert m["grasp_error_set"] and m["trace_qpos_shape"][1:] == [m["arms"], 16]  # steps, arms, nq
    assert m["near_singular_arms"] == 0


def test_batched_arms_match_one_call():
    out = _run_check(2, "static", 10, "batched")
    assert out["batched_shape"] == [20, 5, 3] and out["batched_tcp_difference"] < 1e-5


def test_pose_policy_round_trips_the_measured_rotation(check):
    assert check["pose_policy_rotation_error"] < 1e-5
    assert check["pose_policy_step_mm"] == pytest.approx(4.0, abs=1e-3)


def test_grasp_and_lift_with_contacts():
    m = _run_check(4, "static", 350, "contacts")["static"]  # reach (<= 5 s), close, lift: 7 s
    assert m["success_pct"] == 100.0 and m["lifted_pct"] == 100.0 and m["nan_arms"] == 0


def test_perturbed_and_moving_target_closed_loop():
    out = _run_check(8, "perturbed,moving_target", 300)
    assert out["perturbed"]["success_pct"] >= 75.0 and out["perturbed"]["nan_arms"] == 0
    assert out["moving_target"]["success_pct"] >= 75.0 and out["moving_target"]["box_travel_mm"] > 20.0
