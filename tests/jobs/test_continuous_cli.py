"""`mamp train --method continuous` end to end: a user image never seen before, and demonstrations whose
goals define the curve (a circle through them)."""

import json

import cv2
import numpy as np
import pytest

from mamp_jax.cli import main
from mamp_jax.config import preset
from mamp_jax.data.contour_data import circle_through_goals
from mamp_jax.prepared import prepare_spec

FAST = ["--preset", "tiny", "--iterations", "60", "--no-progress", "--set", "chunk=30", "grid=6", "grid_steps=20",
        "converge_steps=100", "hold_steps=50"]


def test_train_on_a_user_image_writes_contour_metrics_and_figure(tmp_path, capsys):
    image = np.full((300, 360, 3), 255, np.uint8)  # an L-shaped bracket, not one of the built-in drawings
    cv2.fillPoly(image, [np.array([[40, 40], [120, 40], [120, 200], [320, 200], [320, 260], [40, 260]])], (30, 30, 30))
    path = tmp_path / "bracket.png"
    cv2.imwrite(str(path), image)
    out = tmp_path / "run"
    assert main(["train", "--method", "continuous", "--data", f"image:{path}", "--out", str(out), *FAST]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("spurious_pct", "goal_distance", "chamfer", "chamfer_mean", "chamfer_fraction", "orientation_error",
                "orientation_error_sum", "latent_radius", "chamfer_converged_fraction", "coverage_pct", "largest_gap",
                "tangential_drift", "hold_max_fraction", "attracting_pct"):
        assert np.isfinite(metrics[key]["mean"]), key
    assert 20 <= metrics["converged_steps"]["mean"] <= 100  # from grid_steps on, never past converge_steps
    assert metrics["hold_max_fraction"]["mean"] < 1e-4  # the contour is anchored: states placed on it stay
    assert 0.0 <= metrics["spurious_pct"]["mean"] <= 100.0
    assert 300 < metrics["contour_size"] < 400  # bounding-box diagonal of 280 x 220 px = 356
    assert (out / "plots" / "contour_field.png").stat().st_size > 10_000
    assert json.loads((out / "config.json").read_text())["status"] == "complete"
    table = capsys.readouterr().out  # the summary table: the contour's own rows, with the run's values
    coverage = next(line for line in table.splitlines() if "contour covered by grid ends" in line)
    assert f"{metrics['coverage_pct']['mean']:.4g}" in coverage and coverage.rstrip().endswith("% of length")
    assert "Chamfer distance / contour size" in table and "reproduction RMSE" not in table


@pytest.mark.slow
def test_demonstrations_define_a_circle_through_their_goals_and_are_imitated(tmp_path):
    config = preset("tiny", "continuous").replace(n_goals=3, imitation_weight=1.0)
    prepared = prepare_spec("synthetic:three_goals?n_points=60", config)
    data = prepared.dataset
    contour = np.asarray(data.goals)
    goals = np.asarray(data.demos.goals)  # the demos' goals, same normalised box as the contour
    nearest = np.min(np.linalg.norm(contour[None] - goals[:, None], axis=-1), axis=1)
    spacing = np.median(np.linalg.norm(np.diff(contour, axis=0), axis=-1))
    assert np.all(nearest < 2 * spacing)  # the curve passes through every goal
    assert np.all(np.abs(np.asarray(data.demos.demos)) <= 1.0 + 1e-5)  # demos inside the common box
    out = tmp_path / "demo-run"
    assert main(["train", "--method", "continuous", "--data", "synthetic:three_goals?n_points=60", "--out", str(out),
                 *FAST]) == 0
    losses = np.load(out / "losses.npz")
    assert "imitation" in losses.files and np.all(np.isfinite(losses["imitation"]))


def test_circle_through_collinear_goals_is_a_clear_error():
    from mamp_jax.data import prepare

    demos = [np.c_[np.linspace(-5, x, 30), np.linspace(5, 0, 30)] for x in (0.0, 5.0, 10.0)]  # goals on y = 0
    data = prepare(demos, n_goals=3, window=5)
    try:
        circle_through_goals(data, 64, 0.1, source="line")
    except ValueError as err:
        assert "collinear" in str(err) and "line" in str(err)
    else:
        raise AssertionError("collinear goals were accepted")
