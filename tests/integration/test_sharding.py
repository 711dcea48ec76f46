"""Runs sharded over several (simulated) devices equal the unsharded runs (tests/core/sharding_check.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CHECK = Path(__file__).with_name("sharding_check.py")


@pytest.fixture(scope="module")
def check():
    env = {**os.environ, "JAX_NUM_CPU_DEVICES": "4", "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, str(CHECK)], capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("SHARDING_CHECK ")]
    assert line, proc.stdout[-2000:]
    return json.loads(line[-1][len("SHARDING_CHECK "):])


def test_runs_are_spread_over_every_device(check):
    assert check["devices"] == 4 and check["sharded_devices"] == 4
    assert check["shape"][0] == 6 and check["logs_shape"][0] == 6  # the padding runs are dropped
    assert check["data_axis_devices"] == 2


def test_sharded_training_equals_unsharded(check):
    assert check["max_difference"] < 1e-5 and check["loss_difference"] < 1e-5


def test_sharded_float16_training_equals_unsharded(check):
    plain, sharded = check["half_skipped"]
    assert len(sharded) == 6 and plain == sharded and min(plain) > 0  # per run, the padding runs dropped
    # The two programs differ in float32's last bits (as above, < 1e-5), which float16 layers can round to
    # neighbouring float16 values (a relative step of 2^-11): measured 4.3e-5 after 40 iterations.
    assert check["half_max_difference"] < 5e-4


def test_too_many_devices_is_a_clear_error(check):
    assert "devices=9" in check["too_many"] and "JAX_NUM_CPU_DEVICES" in check["too_many"]


def test_train_command_shards_seeds(check):
    assert check["cli_rc"] == 0 and check["cli_params"]
    assert check["cli_rc_bad"] == 2 and not check["cli_bad_left"]  # 3 seeds over 4 devices: an error, no folder


def test_run_groups_and_several_devices_are_refused_together(check):
    assert "run_groups=2 with 4 devices" in check["groups_refused"]
