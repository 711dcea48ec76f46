"""experiments/lasa_condor.py trains several LASA shapes as one vmapped program and writes its table."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(*args):
    cmd = [sys.executable, str(ROOT / "experiments" / "lasa_condor.py"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)


COMMON = ["--preset", "tiny", "--grid", "4", "--grid-steps", "10", "--set", "iterations=20", "chunk=10"]


@pytest.fixture(scope="module")
def two_shapes(tmp_path_factory):
    """One model per shape for Line and Sshape (one seed each)."""
    out = tmp_path_factory.mktemp("lasa") / "a"
    _run("--shapes", "Line,Sshape", "--out", str(out), *COMMON)
    return out


def test_lasa_experiment_writes_table_and_merges(two_shapes, tmp_path):
    common = COMMON
    (tmp_path / "a.json").write_text(two_shapes.with_suffix(".json").read_text())
    (tmp_path / "a.png").write_bytes(two_shapes.with_suffix(".png").read_bytes())
    (tmp_path / "a.md").write_text(two_shapes.with_suffix(".md").read_text())
    _run("--shapes", "Angle", "--out", str(tmp_path / "b"), *common)
    a = json.loads((tmp_path / "a.json").read_text())
    assert [r["shape"] for r in a["shapes"]] == ["Line", "Sshape"]
    # One model per shape: the two shapes get different models, hence different errors.
    assert a["shapes"][0]["rmse"] != a["shapes"][1]["rmse"]
    assert (tmp_path / "a.png").stat().st_size > 10_000
    assert "| Line |" in (tmp_path / "a.md").read_text()

    _run("--merge", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(tmp_path / "m"))
    merged = json.loads((tmp_path / "m.json").read_text())
    assert [r["shape"] for r in merged["shapes"]] == ["Angle", "Line", "Sshape"]
    assert merged["summary"]["shapes"] == 3
    assert merged["summary"]["rmse"] == np.mean([r["rmse"] for r in merged["shapes"]])


@pytest.mark.slow
def test_lasa_experiment_trains_several_seeds_per_shape(two_shapes, tmp_path):
    """--seeds K: K models per shape in the same call; each row is the mean over its shape's seeds."""
    _run("--shapes", "Line,Sshape", "--seeds", "2", "--out", str(tmp_path / "s"), *COMMON)
    table = json.loads((tmp_path / "s.json").read_text())
    assert table["summary"]["models"] == 4 and table["summary"]["seeds_per_shape"] == 2
    seconds = table["summary"]["train_seconds"] + table["summary"]["eval_seconds"]
    assert abs(table["summary"]["models_per_hour"] - 4 * 3600 / seconds) < 1e-6 * table["summary"]["models_per_hour"]
    # Seed 1 of Line is another model than the one-seed run's: the mean over both seeds differs from that row.
    one = json.loads(two_shapes.with_suffix(".json").read_text())
    assert table["shapes"][0]["shape"] == "Line" and table["shapes"][0]["rmse"] != one["shapes"][0]["rmse"]
    assert "2 seeds (models) per shape (4 models)" in (tmp_path / "s.md").read_text()


def test_lasa_experiment_reports_float16_skipped_steps(two_shapes, tmp_path):
    # A scale of 2^40 overflows float16's cotangents for the first steps: those are skipped, and counted.
    _run("--shapes", "Line", "--out", str(tmp_path / "h"), *COMMON, "activation_dtype=float16",
         "loss_scale=1099511627776")
    summary = json.loads((tmp_path / "h.json").read_text())["summary"]
    assert 0 < summary["skipped_steps"] == summary["max_skipped_steps_per_model"] <= 20
    assert f"{summary['skipped_steps']} steps skipped for an overflow" in (tmp_path / "h.md").read_text()
    assert "skipped_steps" not in json.loads(two_shapes.with_suffix(".json").read_text())["summary"]
