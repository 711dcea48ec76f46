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
