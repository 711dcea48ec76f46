"""Long-run soak (slow): 10^5 iterations and a 10^6-point grid in bounded memory (benchmarks/soak.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_soak_1e5_iterations_and_1e6_grid_points_in_bounded_memory():
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MAMP_BENCH_NO_RECORD": "1"}
    proc = subprocess.run([sys.executable, "soak.py", "--iterations", "100000", "--grid", "1000", "--steps", "500"],
                          cwd=ROOT / "benchmarks", capture_output=True, text=True, env=env, check=True)
    row = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert row["iterations"] == 100_000 and row["grid_points"] == 1_000_000
    assert row["finite_losses"] and 0.0 <= row["spurious_pct"] <= 100.0
    # Host memory: the loss logs of 10^5 iterations are a few MB; the grid adds its start/end arrays
    # (10^6 x 2 float32 each) and one lax.map batch of intermediates, never the whole rollout.
    assert row["peak_rss_mib_after_training"] - row["peak_rss_mib_start"] < 1500
    assert row["peak_rss_mib_after_grid"] - row["peak_rss_mib_after_training"] < 500
