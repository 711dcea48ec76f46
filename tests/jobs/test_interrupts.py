"""Ctrl-C (SIGINT) sent to a real `mamp train` process in each phase of its run: compiling, training,
evaluating, drawing the plots. Whenever it lands, the process exits with 130 (never a crash such as a
segmentation fault), the folder's status says what it holds, trained parameters are never lost, and the
resume hint is printed only where `mamp train --resume` works, which it then does.

One try in training and in evaluation by default; ``-m slow`` adds compile and plotting, and ten tries per phase,
the signal landing at different moments."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mamp_jax import jsonio
from mamp_jax.checkpoint import CONFIG_FILE, PARAMS_FILE, TRAIN_STATE_FILE

DATA = "synthetic:two_goals?n_points=60"
# Python sets its Ctrl-C handler only where SIGINT is not ignored, and a test runner's worker may ignore it.
ENTRY = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
         "sys.argv[0] = 'mamp'; from mamp_jax.cli import run; run()")
# Long enough in each phase that the signal lands inside it on a 2-core machine.
PHASE_SETTINGS = {
    "compile": ["--iterations", "200", "--set", "chunk=100", "grid=6", "grid_steps=20"],
    "training": ["--iterations", "20000", "--set", "chunk=50", "checkpoint_every=50", "grid=6", "grid_steps=20"],
    "evaluation": ["--iterations", "50", "--set", "chunk=50", "grid=200", "grid_steps=3000"],
    "plotting": ["--iterations", "50", "--set", "chunk=50", "grid=6", "grid_steps=20"],
}
TIMEOUT_S = 300


def _status(run: Path) -> str | None:
    try:
        return jsonio.loads((run / CONFIG_FILE).read_text()).get("status")
    except (OSError, ValueError):
        return None


def _reached(phase: str, run: Path) -> bool:
    status = _status(run)
    if phase == "compile":
        return status == "training"
    if phase == "training":
        return (run / TRAIN_STATE_FILE).is_file()
    if phase == "evaluation":
        return status == "evaluating"
    return (run / "plots").is_dir()


def _interrupt(phase: str, run: Path, delay: float) -> tuple[int, str]:
    """Starts `mamp train` into ``run``, sends SIGINT ``delay`` seconds after it reached ``phase``; returns
    its exit code and stderr."""
    env = {**os.environ, "MAMP_JAX_COMPILATION_CACHE": "off"}  # a warm cache would skip the compile phase
    argv = [sys.executable, "-c", ENTRY, "train", "--method", "multi_condor", "--data", DATA, "--preset", "tiny",
            "--no-progress", "--out", str(run), *PHASE_SETTINGS[phase]]
    process = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not _reached(phase, run):
            assert process.poll() is None, f"mamp train ended before its {phase} phase: {process.stderr.read()}"
            assert time.monotonic() < deadline, f"no {phase} phase within {TIMEOUT_S} s"
            time.sleep(0.02)
        time.sleep(delay)
        assert process.poll() is None, f"mamp train finished before the signal: {process.stderr.read()}"
        assert _status(run) != "complete"
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return process.returncode, err


def _check_interrupted(phase: str, run: Path, code: int, err: str) -> None:
    assert code == 130, f"exit {code} after Ctrl-C in the {phase} phase: {err[-2000:]}"
    last = err.strip().splitlines()[-1]
    assert last.startswith("mamp train: interrupted"), last
    assert _status(run) == "interrupted", _status(run)
    trained = phase in ("evaluation", "plotting")
    if trained:  # the parameters were written as training ended
        assert (run / PARAMS_FILE).is_file() and (run / "losses.npz").is_file()
        assert "the trained parameters are saved" in last
    if phase == "training":
        assert (run / TRAIN_STATE_FILE).is_file() and "iterations (saved in" in last
    assert f"continue with: mamp train --resume {run}" in last


# The default run interrupts training and evaluation once; compile and plotting (each then resumed to the end)
# and ten tries of every phase are slow.
@pytest.mark.parametrize("phase", [pytest.param(p, marks=pytest.mark.slow) if p in ("compile", "plotting") else p
                                   for p in PHASE_SETTINGS])
def test_ctrl_c_in_each_phase_exits_130_and_keeps_what_was_done(phase, tmp_path):
    run = tmp_path / "run"
    code, err = _interrupt(phase, run, delay=0.2)
    _check_interrupted(phase, run, code, err)
    if phase in ("plotting", "compile"):  # resume finishes the run (training phase: see test_resume_faults)
        env = {**os.environ, "MAMP_JAX_COMPILATION_CACHE": "off"}
        done = subprocess.run([sys.executable, "-c", ENTRY, "train", "--resume", str(run), "--no-progress"],
                              env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
        assert done.returncode == 0, done.stderr[-2000:]
        assert _status(run) == "complete" and (run / "metrics.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("phase", list(PHASE_SETTINGS))
def test_ctrl_c_ten_times_per_phase(phase, tmp_path):
    for attempt in range(10):
        run = tmp_path / f"run{attempt}"
        code, err = _interrupt(phase, run, delay=0.15 * attempt)
        _check_interrupted(phase, run, code, err)
