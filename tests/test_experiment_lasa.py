"""experiments/lasa_condor.py trains several LASA shapes as one vmapped program and writes its table."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _run(*args):
    cmd = [sys.executable, str(ROOT / "experiments" / "lasa_condor.py"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)


def test_lasa_experiment_writes_table_and_merges(tmp_path):
    common = ["--preset", "tiny", "--grid", "4", "--grid-steps", "10", "--set", "iterations=20", "chunk=10"]
    _run("--shapes", "Line,Sshape", "--out", str(tmp_path / "a"), *common)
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
