"""The loss figure: running means drawn at few points; a seed sweep as its median and 10-90 % band."""

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from mamp_jax import plot  # noqa: E402


def test_smoothed_curves_are_running_means_at_evenly_spaced_iterations():
    values = np.random.default_rng(0).random((3, 5000))
    iteration, curves = plot._smoothed_curves(values, max_points=400, width=50)
    assert curves.shape == (3, len(iteration)) and 390 <= len(iteration) <= 400
    assert iteration[0] == 50 and iteration[-1] == 5000  # each the last iteration of its window, 1-based
    for i, end in [(0, 50), (7, iteration[7]), (-1, 5000)]:
        np.testing.assert_allclose(curves[:, i], values[:, end - 50:end].mean(axis=1), rtol=1e-12)
    short = np.arange(20.0)[None]  # no longer than the window: drawn as it is
    iteration, curves = plot._smoothed_curves(short, max_points=400)
    np.testing.assert_array_equal(iteration, np.arange(1, 21))
    np.testing.assert_array_equal(curves, short)


@pytest.mark.parametrize("runs", [3, 64])
def test_many_runs_are_drawn_as_median_and_band(tmp_path, monkeypatch, runs):
    drawn = {}

    def keep(fig, path):
        drawn["ax"] = fig.axes[0]
        return path

    monkeypatch.setattr(plot, "save_figure", keep)
    rng = np.random.default_rng(1)
    logs = {name: rng.random((runs, 3000)) + 0.1 for name in ("imitation", "loss")}
    plot.losses(tmp_path / "losses.png", logs)
    ax = drawn["ax"]
    if runs <= 8:  # one line per run
        assert len(ax.lines) == 2 * runs and not ax.collections and "median" not in ax.get_title()
    else:  # one median line and one band per term, each at most 2 000 points
        assert len(ax.lines) == 2 and len(ax.collections) == 2
        assert all(len(line.get_xdata()) <= 2000 for line in ax.lines)
        assert "median of 64 runs" in ax.get_title()
        median = np.median(np.cumsum(logs["imitation"], axis=1)[:, 49] / 50)
        np.testing.assert_allclose(ax.lines[0].get_ydata()[0], median, rtol=1e-12)
