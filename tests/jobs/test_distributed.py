"""Two processes (jax.distributed, gloo CPU collectives, 2 simulated devices each) train one seed sweep with
``mamp train --coordinator ... --devices all``: the seeds are split over the 4 devices of both processes,
process 0 alone writes the run, and the result equals the one-process run."""

import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

from mamp_jax.checkpoint import load_run

TRAIN = ["-m", "mamp_jax.cli", "train", "--method", "multi_condor", "--data", "synthetic:two_goals", "--preset",
         "tiny", "--seeds", "4", "--no-progress", "--set", "iterations=60", "chunk=30", "grid=6", "grid_steps=20"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _env(devices: int):
    return {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(devices), "MPLBACKEND": "Agg"}


pytestmark = pytest.mark.slow  # two extra JAX processes with gloo: about 45 s on 2 cores


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("distributed")
    port = _free_port()
    procs = [subprocess.Popen([sys.executable, *TRAIN, "--devices", "all", "--out", str(base / f"p{i}"),
                               "--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id", str(i)],
                              env=_env(2), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    # The same 4 devices in one process: the same per-device programs, so the results agree to rounding.
    single = subprocess.run([sys.executable, *TRAIN, "--devices", "all", "--out", str(base / "single")], env=_env(4),
                            capture_output=True, text=True, timeout=600)
    return base, [p.returncode for p in procs], outs, single


def test_two_processes_train_one_sweep(runs):
    base, codes, outs, single = runs
    assert codes == [0, 0], [err[-2000:] for _, err in outs]
    assert single.returncode == 0, single.stderr[-2000:]
    assert (base / "p0" / "metrics.json").is_file()
    assert not (base / "p1").exists()  # only process 0 writes
    metrics = json.loads((base / "p0" / "metrics.json").read_text())
    assert "x4 (2 processes)" in metrics["run"]["device"]


def test_two_process_result_equals_the_one_process_run(runs):
    base = runs[0]
    multi, _, _ = load_run(base / "p0")
    one, _, _ = load_run(base / "single")
    assert jax.tree.leaves(multi.net)[0].shape[0] == 4
    for a, b in zip(jax.tree.leaves(multi), jax.tree.leaves(one)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)


def test_incomplete_distributed_options_are_a_clear_error(tmp_path):
    proc = subprocess.run([sys.executable, *TRAIN, "--coordinator", "localhost:1", "--out", str(tmp_path / "r")],
                          env=_env(1), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--num-processes N and --process-id I together" in proc.stderr
    assert not (tmp_path / "r").exists()
