"""The benchmark scripts run at a tiny size and report what they measured (no rows recorded)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mamp_jax.config import preset

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _run(script, *args, env_extra=None):
    env = {**os.environ, "MAMP_BENCH_NO_RECORD": "1", **(env_extra or {})}
    out = subprocess.run([sys.executable, str(BENCH / script), *args], cwd=BENCH, capture_output=True, text=True,
                         env=env, check=True).stdout
    return [json.loads(chunk) for chunk in _json_objects(out)]


def _json_objects(text):
    """The indented JSON objects the scripts print, one per row."""
    depth, start = 0, None
    for i, ch in enumerate(text):
        if ch == "{":
            depth, start = depth + 1, i if depth == 0 else start
        elif ch == "}":
            depth -= 1
            if depth == 0:
                yield text[start:i + 1]


@pytest.mark.slow
def test_seed_scaling_reports_each_seed_count():
    rows = _run("seed_scaling.py", "--size", "tiny", "--seeds", "1,4", "--chunk", "5", "--repeats", "1")
    assert [r["seeds"] for r in rows] == [1, 4]
    assert rows[0]["cost_vs_one_seed"] == 1.0 and rows[1]["cost_vs_one_seed"] > 0
    for r in rows:
        assert r["compile_seconds"] > 0 and r["seconds_per_chunk"] > 0
        assert r["model_iterations_per_second"] == pytest.approx(r["iterations_per_second"] * r["seeds"], rel=1e-3)
        assert r["projected_models_per_hour"] == pytest.approx(
            r["model_iterations_per_second"] * 3600 / preset("tiny").iterations, rel=1e-3)


@pytest.mark.slow
def test_train_sweep_moves_one_axis_at_a_time():
    rows = _run("train_sweep.py", "--size", "tiny", "--methods", "multi_condor", "--batch", "16", "--window", "",
                "--latent", "", "--goals", "3", "--chunk", "5", "--repeats", "1")
    by_axis = {r["axis"]: r for r in rows}
    assert set(by_axis) == {"batch", "goals"}
    assert by_axis["batch"]["batch_size"] == 16 and by_axis["batch"]["n_goals"] == 2
    assert by_axis["goals"]["n_goals"] == 3 and by_axis["goals"]["data"] == "synthetic:three_goals"
    assert by_axis["goals"]["batch_size"] != 16  # the others stay at the preset


def test_grid_eval_sweeps_sizes_and_steps():
    rows = _run("grid_eval.py", "--preset", "tiny", "--grid", "4,8", "--steps", "3,6", "--batch", "16",
                "--repeats", "1")
    assert [(r["grid_points"], r["steps"]) for r in rows] == [(16, 3), (16, 6), (64, 3), (64, 6)]
    assert all(r["batch"] == 16 and r["start_steps_per_second"] > 0 for r in rows)


def test_cost_growth_fits_the_loglog_slope(tmp_path):
    results = tmp_path / "results.jsonl"
    rows = [{"benchmark": "seed_scaling", "device": "cpu:test", "method": "condor", "seeds": s,
             "seconds_per_chunk": 0.5 * s} for s in (1, 4, 16)]  # linear in seeds
    rows += [{"benchmark": "grid_eval", "device": "cpu:test", "grid_points": n, "steps": k,
              "seconds": 1e-3 * (n * k) ** 0.5} for n in (100, 10_000) for k in (100, 400)]  # square root
    rows.append({"benchmark": "seed_scaling", "device": "gpu:other", "method": "condor", "seeds": 2,
                 "seconds_per_chunk": 99.0})  # another device: ignored
    results.write_text("\n".join(json.dumps(r) for r in rows))
    out = subprocess.run([sys.executable, str(BENCH / "cost_growth.py"), "--device", "cpu:test", "--results",
                          str(results), "--out", str(tmp_path / "growth.png")], cwd=BENCH, capture_output=True,
                         text=True, env={**os.environ, "MAMP_BENCH_NO_RECORD": "1"}, check=True).stdout
    table = {r["axis"]: r for r in map(json.loads, (line for line in out.splitlines() if line.startswith("{")))}
    assert table["condor: seeds per call"]["loglog_slope"] == pytest.approx(1.0)
    assert table["condor: seeds per call"]["time_ratio"] == pytest.approx(16.0)
    assert table["grid: start states (100 steps)"]["loglog_slope"] == pytest.approx(0.5)
    assert table["grid: steps (10000 starts)"]["loglog_slope"] == pytest.approx(0.5)
    assert (tmp_path / "growth.png").stat().st_size > 10_000


@pytest.mark.slow
def test_sharded_sweep_splits_the_seeds_and_matches_the_one_device_run():
    env = {"JAX_NUM_CPU_DEVICES": "2"}
    rows = _run("sharded_sweep.py", "--size", "tiny", "--seeds", "4", "--devices", "1,all", "--iterations", "20",
                "--chunk", "10", env_extra=env)
    assert [r["devices"] for r in rows] == [1, 2]
    for r in rows:
        assert r["seconds_per_chunk"] > 0 and r["compile_seconds"] > 0
        assert r["speedup"] == pytest.approx(r["one_device_seconds_per_chunk"] / r["seconds_per_chunk"], rel=1e-2)
        assert r["efficiency"] == pytest.approx(r["speedup"] / r["devices"], rel=1e-2)
        # 20 iterations over 2 devices: the same models, to float rounding.
        assert r["max_param_difference_relative"] < 1e-5 and r["max_loss_difference_relative"] < 1e-4
    assert rows[0]["max_param_difference"] == 0.0  # a one-device mesh runs the very same arithmetic
    bad = subprocess.run([sys.executable, str(BENCH / "sharded_sweep.py"), "--size", "tiny", "--seeds", "3",
                          "--devices", "2", "--iterations", "10", "--chunk", "10"], cwd=BENCH, capture_output=True,
                         text=True, env={**os.environ, "MAMP_BENCH_NO_RECORD": "1", **env})
    assert bad.returncode != 0 and "3 seeds do not split evenly over 2 devices" in bad.stderr
