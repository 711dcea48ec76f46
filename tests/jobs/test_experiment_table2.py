"""experiments/table2.py: the orientation-loss rows with the coverage columns, the learned-step row beside
them, and the table of contours with each one's own threshold."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # three trainings and evaluations, each compiled: 40 s of the default suite's 10 minutes
def test_table2_reports_coverage_for_each_row_and_a_table_of_contours(tmp_path):
    out = tmp_path / "t2"
    cmd = [sys.executable, str(ROOT / "experiments" / "table2.py"), "--preset", "tiny", "--seeds", "2",
           "--iterations", "40", "--variants", "mse_z", "--no-symmetric-row", "--shapes", "shape:ellipse",
           "--grid", "6", "--grid-steps", "20", "--out", str(out), "--set", "chunk=20", "converge_steps=60",
           "hold_steps=30"]
    subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
    table = json.loads(out.with_suffix(".json").read_text())
    assert list(table["rows"]) == ["mse_z", "mse_z_learned_step"]
    for row in [*table["rows"].values(), *table["shapes"].values()]:
        assert len(row["coverage_pct"]["per_seed"]) == 2
        assert 0.0 <= row["coverage_pct"]["mean"] <= 100.0 and 0.0 <= row["largest_gap"]["mean"] <= 1.0
        assert row["converged_steps"]["mean"] <= 60
    # The anchored default holds the contour by construction; the learned step does not.
    assert table["rows"]["mse_z"]["hold_max_fraction"]["mean"] < 1e-4
    assert table["rows"]["mse_z_learned_step"]["tangential_drift"]["mean"] > 1e-3
    ellipse = table["shapes"]["shape:ellipse"]
    assert ellipse["threshold"] == pytest.approx(0.01 * ellipse["contour_size"])  # 1 % of the contour's size
    md = out.with_suffix(".md").read_text()
    assert "coverage %" in md and "learned step" in md and "`shape:ellipse`" in md
    shape_line = next(line for line in md.splitlines() if line.startswith("| `shape:ellipse`"))
    assert f"{ellipse['coverage_pct']['mean']:.1f} ±" in shape_line
    assert np.isfinite(table["summary"]["contour_size"])
