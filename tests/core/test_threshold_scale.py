"""The spurious threshold follows the workspace: the same demonstrations in mm, m and km give the same
metrics, and an absolute threshold that does not fit the data is warned about."""

import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

from mamp_jax.config import Config, preset
from mamp_jax.data import load_spec
from mamp_jax.metrics.threshold import (
    ThresholdWarning,
    spurious_threshold,
    threshold_pct,
    threshold_value,
    threshold_warning,
    workspace_diagonal,
)
from mamp_jax.pipeline import train_job

UNITS = {"mm": 1.0, "m": 1e-3, "km": 1e-6}


def test_relative_threshold_is_a_share_of_the_workspace_diagonal_in_any_unit():
    lo, hi = np.array([0.0, 0.0]), np.array([300.0, 400.0])  # diagonal 500
    config = Config()
    assert threshold_value(config, lo, hi) == pytest.approx(10.0)  # 2 % by default
    for scale in (1e-6, 1e-3, 1e3, 1e9):
        assert threshold_value(config, lo * scale, hi * scale) == pytest.approx(10.0 * scale, rel=1e-5)
        assert threshold_pct(config, lo * scale, hi * scale) == pytest.approx(2.0, rel=1e-5)
    assert threshold_value(config.replace(threshold_pct=2.5), lo, hi) == pytest.approx(12.5)
    # An absolute threshold is taken as given, whatever the workspace.
    assert threshold_value(config.replace(threshold=2.0), lo, hi) == 2.0
    assert threshold_value(config.replace(threshold=2.0), lo * 1e-3, hi * 1e-3) == 2.0


def test_the_diagonal_of_a_pose_workspace_counts_only_its_position():
    lo = np.array([0.0, 0.0, 0.0, -1.0, -1.0, -1.0, -1.0])
    hi = np.array([3.0, 4.0, 0.0, 1.0, 1.0, 1.0, 1.0])  # position box 3 x 4 x 0, a quaternion
    assert float(workspace_diagonal(lo, hi, "R3xS3")) == pytest.approx(5.0)
    pose = Config(method="multi_puma", n_goals=2, space="R3xS3")
    assert float(spurious_threshold(pose, lo, hi)) == pytest.approx(0.1)


@pytest.mark.parametrize("threshold, scale, warned", [
    (2.0, 1.0, False),     # CONDOR's 2 mm on a 500 mm workspace: 0.4 %
    (2.0, 1e-3, True),     # the same 2 units on the workspace in metres: 400 % of it
    (2.0, 1e6, True),      # on the workspace in nanometres-scale units: 4e-7 %
    (25.0, 1.0, False),    # exactly 5 %
    (26.0, 1.0, True),
    (0.05, 1.0, False),    # exactly 0.01 %
    (0.04, 1.0, True),
    (0.0, 1e-3, False),    # relative: never warned
])
def test_an_absolute_threshold_outside_the_band_is_warned_about(threshold, scale, warned):
    lo, hi = np.array([0.0, 0.0]) * scale, np.array([300.0, 400.0]) * scale
    message = threshold_warning(Config(threshold=threshold), lo, hi)
    assert (message is not None) == warned
    if warned:
        assert f"threshold={threshold:g}" in message and "% of the workspace diagonal" in message


@pytest.mark.parametrize("overrides, problem", [
    ({"threshold": -1.0}, "threshold=-1.0"),
    ({"threshold": math.nan}, "threshold=nan"),
    ({"threshold": math.inf}, "threshold=inf"),
    ({"threshold_pct": 0.0}, "threshold_pct=0.0"),
    ({"threshold_pct": 150.0}, "threshold_pct=150.0"),
])
def test_bad_thresholds_are_refused_by_the_config(overrides, problem):
    with pytest.raises(ValueError, match=problem.replace(".", r"\.")):
        Config(**overrides)


def _scaled_files(tmp_path, scale):
    demos, _ = load_spec("synthetic:two_goals")
    folder = tmp_path / f"demos_x{scale:g}"
    folder.mkdir()
    for i, demo in enumerate(demos):
        np.save(folder / f"demo_{i}.npy", np.asarray(demo, np.float64) * scale)
    return f"files:{folder}"


@pytest.fixture(scope="module")
def metrics_by_unit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("units")
    config = preset("tiny", "multi_condor").replace(iterations=600, chunk=300, grid=16, grid_steps=150,
                                                    select_every=0)
    metrics = {}
    for unit, scale in UNITS.items():
        out = tmp / f"run_{unit}"
        metrics[unit] = {**train_job(config, _scaled_files(tmp, scale), out, progress=False), "out_dir": out}
    return metrics


@pytest.mark.slow
def test_the_same_demos_in_mm_m_and_km_give_the_same_metrics(metrics_by_unit):
    mm = metrics_by_unit["mm"]
    for unit, scale in UNITS.items():
        metrics = metrics_by_unit[unit]
        run = metrics["run"]
        assert not run["threshold_absolute"] and run["threshold_pct"] == pytest.approx(Config().threshold_pct, rel=1e-4)
        assert run["threshold"] == pytest.approx(mm["run"]["threshold"] * scale, rel=1e-4)
        # The normalised data are the same up to float rounding, so the models and their percentages are
        # the same up to that rounding carried through training: a start or two of the 256 at most.
        for key in ("spurious_pct", "held_own_goal_pct", "min_basin_pct"):
            assert metrics[key]["mean"] == pytest.approx(mm[key]["mean"], abs=1.0), (unit, key)
        assert np.allclose(metrics["basin_pct"]["per_seed"], mm["basin_pct"]["per_seed"], atol=1.0), unit
        assert metrics["rmse"]["mean"] == pytest.approx(mm["rmse"]["mean"] * scale, rel=0.02), unit
    # Not perfect by accident: the untrained-looking extremes are absent (the model is judged, not the unit).
    assert 0.0 < mm["min_basin_pct"]["mean"] < 100.0


@pytest.mark.slow
def test_the_metrics_json_records_the_threshold_in_data_units_and_as_a_share(metrics_by_unit):
    written = json.loads((metrics_by_unit["m"]["out_dir"] / "metrics.json").read_text())["run"]
    assert written["threshold"] == pytest.approx(metrics_by_unit["m"]["run"]["threshold"])
    assert written["threshold_pct"] == pytest.approx(Config().threshold_pct, rel=1e-4)
    assert written["threshold_absolute"] is False


def test_an_absolute_threshold_on_metres_data_warns_once_in_the_library(tmp_path):
    spec = _scaled_files(tmp_path, 1e-3)  # the two_goals workspace in metres: diagonal 0.137
    config = preset("tiny", "multi_condor").replace(iterations=2, chunk=2, grid=4, grid_steps=2, select_every=0,
                                                    threshold=2.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_job(config, spec, tmp_path / "run", progress=False)
    messages = [str(w.message) for w in caught if issubclass(w.category, ThresholdWarning)]
    assert len(messages) == 1 and "threshold=2 data units is" in messages[0], messages


@pytest.mark.slow
def test_the_cli_prints_the_warning_as_one_line(tmp_path):
    spec = _scaled_files(tmp_path, 1e-3)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "mamp_jax.cli", "train", "--method", "multi_condor", "--data", spec,
                           "--preset", "tiny", "--iterations", "2", "--out", str(out), "--set", "threshold=2",
                           "grid=4", "grid_steps=2", "select_every=0", "chunk=2"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(lines) == 1 and lines[0].startswith("mamp train: warning: ") and "threshold=2 data units" in lines[0]


def test_named_thresholds_are_the_protocols_absolute_distances():
    from mamp_jax.config import parse_overrides

    assert parse_overrides(["threshold=condor"]) == {"threshold": 2.0}  # CONDOR's 2 mm on LASA
    assert parse_overrides(["threshold=Thesis"]) == {"threshold": 5.0}  # the thesis' 5 px
    with pytest.raises(ValueError, match="'strict' is not a valid float for 'threshold'"):
        parse_overrides(["threshold=strict"])
