"""Slow end-to-end check (run with `python -m pytest -m slow`): single-goal CONDOR at the quick preset learns
LASA Sshape (the default method is the two-goal Multi-Condor, which a one-goal shape cannot give)."""

import json

import pytest

from mamp_jax.cli import main


@pytest.mark.slow
def test_quick_preset_learns_sshape_without_spurious_attractors(tmp_path):
    out = tmp_path / "sshape"
    assert main(["train", "--method", "condor", "--preset", "quick", "--data", "lasa:Sshape", "--out", str(out),
                 "--no-progress", "--set", "grid=20"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["spurious_pct"]["mean"] == 0.0
    assert metrics["rmse"]["mean"] < 10.0  # mm; the demonstrations span about 55 mm
    assert metrics["goal_distance"]["mean"] < 2.0


@pytest.mark.slow
def test_fast_preset_reaches_its_measured_accuracy_on_sine(tmp_path):
    # docs/results.md, "The fast preset": Sine 3.14 mm on the 2-core CPU, 0 % spurious, 30 / 30 shapes clean.
    out = tmp_path / "sine"
    assert main(["train", "--method", "condor", "--preset", "fast", "--data", "lasa:Sine", "--out", str(out),
                 "--no-progress", "--set", "grid=30", "threshold=condor"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["spurious_pct"]["mean"] == 0.0
    assert metrics["rmse"]["mean"] < 3.5  # mm: the fast preset's target mean over the 30 shapes
    assert metrics["run"]["iterations"] == 4000 and min(metrics["run"]["selected_iteration"]) > 0
