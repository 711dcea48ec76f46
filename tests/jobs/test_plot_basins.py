"""The basin plot shows trapped and still-moving spurious starts apart; figures are palette PNGs."""

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from matplotlib import image  # noqa: E402

from mamp_jax import plot  # noqa: E402


def _orange_and_red_pixels(path):
    rgb = image.imread(path)[..., :3]
    orange = (rgb[..., 0] > 0.9) & (np.abs(rgb[..., 1] - 0.65) < 0.08) & (rgb[..., 2] < 0.1)
    red = (rgb[..., 0] > 0.9) & (rgb[..., 1] < 0.1) & (rgb[..., 2] < 0.1)
    return int(orange.sum()), int(red.sum())


def test_still_moving_spurious_ends_are_drawn_in_their_own_colour(tmp_path):
    g = np.linspace(-1, 1, 10)
    starts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    ends = np.where(starts[:, :1] > 0, 0.9, -0.2) * np.ones((1, 2))
    goals = np.array([[0.9, 0.9]])
    spurious = starts[:, 0] < 0
    moving = spurious & (starts[:, 1] > 0.5)
    both = plot.basins(tmp_path / "both.png", starts, ends, np.zeros(100, int), spurious, goals,
                       still_moving=moving)
    trapped_only = plot.basins(tmp_path / "trapped.png", starts, ends, np.zeros(100, int), spurious, goals)
    orange, red = _orange_and_red_pixels(both)
    assert orange > 20 and red > 20
    orange, red = _orange_and_red_pixels(trapped_only)
    assert orange == 0 and red > 20


def test_spurious_ends_held_on_the_box_edge_are_drawn_in_purple(tmp_path):
    g = np.linspace(-1, 1, 10)
    starts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    spurious = starts[:, 0] < 0
    at_edge = spurious & (starts[:, 1] > 0)
    ends = np.where(at_edge[:, None], [[-0.5, 1.0]], np.where(starts[:, :1] > 0, 0.9, -0.2) * np.ones((1, 2)))
    goals = np.array([[0.9, 0.9]])

    def purple(path):  # matplotlib's "purple" is (0.5, 0, 0.5)
        rgb = image.imread(path)[..., :3]
        r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
        return int(((np.abs(r - 0.5) < 0.08) & (g < 0.1) & (np.abs(b - 0.5) < 0.08)).sum())

    marked = plot.basins(tmp_path / "edge.png", starts, ends, np.zeros(100, int), spurious, goals, at_edge=at_edge)
    plain = plot.basins(tmp_path / "plain.png", starts, ends, np.zeros(100, int), spurious, goals)
    assert purple(marked) > 20 and purple(plain) == 0
    assert _orange_and_red_pixels(marked)[1] > 20  # the other trapped starts stay red


def test_starts_trapped_at_a_displaced_goal_keep_their_goals_colour_and_are_not_red(tmp_path):
    g = np.linspace(-1, 1, 10)
    starts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    goals = np.array([[0.9, 0.9]])
    ends = np.tile([[0.7, 0.9]], (100, 1))  # every start ends at the goal's equilibrium, 0.2 beside it
    spurious = np.ones(100, bool)
    shown = plot.basins(tmp_path / "displaced.png", starts, ends, np.zeros(100, int), spurious, goals,
                        still_moving=np.zeros(100, bool), at_displaced_goal=spurious)
    unmarked = plot.basins(tmp_path / "unmarked.png", starts, ends, np.zeros(100, int), spurious, goals,
                           still_moving=np.zeros(100, bool))
    # Only the goal's 0 % share label stays red (no start ends within the threshold of it).
    assert _orange_and_red_pixels(shown)[1] < 0.25 * _orange_and_red_pixels(unmarked)[1]


def test_figures_are_written_as_palette_pngs_that_keep_a_plots_exact_colours(tmp_path):
    from PIL import Image

    plt = plot._plt()
    fig, ax = plt.subplots(figsize=(3, 3))
    ax.plot([0, 1], [0, 1], color=(1.0, 0.0, 0.0), lw=4)
    ax.plot([0, 1], [1, 0], color=(0.0, 0.0, 1.0), lw=4)
    path = plot.save_figure(fig, tmp_path / "lines.png")
    image = Image.open(path)
    assert image.mode == "P" and len(image.getcolors()) <= 256
    rgb = np.asarray(image.convert("RGB"))
    assert np.all(rgb == [255, 0, 0], axis=-1).sum() > 100 and np.all(rgb == [0, 0, 255], axis=-1).sum() > 100
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed


def _keep_figure(monkeypatch):
    drawn = {}

    def keep(fig, path, dpi=120):
        drawn["fig"] = fig
        return path

    monkeypatch.setattr(plot, "save_figure", keep)
    return drawn


def test_a_grid_is_drawn_as_cells_coloured_by_goal_with_a_legend_of_shares_and_units(monkeypatch, tmp_path):
    drawn = _keep_figure(monkeypatch)
    g = np.linspace(0.0, 90.0, 10)
    starts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    goals = np.array([[20.0, 45.0], [70.0, 45.0]])
    nearest = (starts[:, 0] > 45).astype(int)
    spurious = (starts[:, 0] == 0.0) & (starts[:, 1] == 0.0)  # one corner start trapped
    plot.basins(tmp_path / "b.png", starts, starts * 0 + goals[nearest], nearest, spurious, goals,
                still_moving=np.zeros(100, bool), unit="mm")
    ax = drawn["fig"].axes[0]
    (cells,) = ax.images
    rgba = np.asarray(cells.get_array())
    assert rgba.shape == (10, 10, 4)  # one cell per start, rows along y
    colors = plot._goal_colors(2)
    np.testing.assert_allclose(rgba[5, 9, :3], colors[1][:3])  # right half: goal 1's basin
    np.testing.assert_allclose(rgba[5, 1, :3], colors[0][:3])
    np.testing.assert_allclose(rgba[0, 0, :3], (1.0, 0.0, 0.0))  # the trapped corner, red
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "basin of goal 0: 49.0 %" in labels and "basin of goal 1: 50.0 %" in labels
    assert "trapped (spurious): 1.00 %" in labels and "grid end" in labels
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (mm)", "y (mm)")
    tab10 = plot._plt().get_cmap("tab10")  # goal colours: never tab10's orange, red or purple (failures)
    assert not {tuple(tab10(i)) for i in (1, 3, 4)} & {tuple(c) for c in plot._goal_colors(7)}


def test_losses_put_schedules_on_their_own_axis_and_the_total_on_top(monkeypatch, tmp_path):
    drawn = _keep_figure(monkeypatch)
    rng = np.random.default_rng(0)
    logs = {"loss": rng.random((1, 500)) + 1.0, "imitation": rng.random((1, 500)) + 0.5,
            "mapping_weight": np.linspace(1.0, 0.1, 500)[None]}
    plot.losses(tmp_path / "l.png", logs)
    left, right = drawn["fig"].axes
    assert left.get_yscale() == "log" and right.get_yscale() == "linear"
    assert [line.get_label() for line in left.lines] == ["imitation", "total loss"]  # the total drawn last
    assert left.lines[-1].get_color() == "k"
    assert [line.get_label() for line in right.lines] == ["mapping_weight (schedule, right axis)"]
    assert {t.get_text() for t in left.get_legend().get_texts()} == {
        "imitation", "total loss", "mapping_weight (schedule, right axis)"}


def test_summary_puts_field_basins_and_reproductions_side_by_side(monkeypatch, tmp_path):
    drawn = _keep_figure(monkeypatch)
    xs = ys = np.linspace(0.0, 90.0, 12)
    velocity = np.stack(np.meshgrid(-xs + 45.0, -ys + 45.0), -1) * 0.01
    demos = np.linspace([[0.0, 0.0], [90.0, 90.0]], [[45.0, 45.0], [45.0, 45.0]], 20).transpose(1, 0, 2)
    g = np.linspace(0.0, 90.0, 6)
    starts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    goals = np.array([[45.0, 45.0]])
    grid = (starts, starts * 0 + 45.0, np.zeros(36, int), np.zeros(36, bool), None, None, None)
    plot.summary(tmp_path / "s.png", xs, ys, velocity, demos, np.array([20, 20]), demos, goals, grid,
                 (np.zeros(2), np.full(2, 90.0)), title="t", unit="px")
    panels = [ax for ax in drawn["fig"].axes if ax.get_xlabel()]
    assert [ax.get_title() for ax in panels] == [
        "learned vector field", "basins of the 36 grid starts (0.00% spurious)", "demonstrations and reproductions"]
    assert all(ax.get_xlabel() == "x (px)" and ax.get_legend() is not None for ax in panels)
    reproduction_labels = [t.get_text() for t in panels[2].get_legend().get_texts()]
    assert reproduction_labels[:3] == ["demonstration", "reproduction", "reproduction end"]
