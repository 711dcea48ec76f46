"""Figures a researcher looks at: demonstrations, reproductions, the learned field, basins, losses.

Functions take host arrays in data units and write PNG files; 3-D or higher data is drawn on its
first two axes.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# Goal colours: tab10 without its orange, red and purple, which mark the grid starts that reach no goal.
_GOAL_COLOR_INDICES = (0, 2, 5, 6, 9, 8, 7)


def _goal_colors(n_goals: int):
    plt = _plt()
    if n_goals <= len(_GOAL_COLOR_INDICES):
        cmap = plt.get_cmap("tab10")
        return [cmap(i) for i in _GOAL_COLOR_INDICES[:n_goals]]
    cmap = plt.get_cmap("tab20")
    return [cmap(i % cmap.N) for i in range(n_goals)]


def _draw_demos(ax, demos, lengths, label=None, **kw):
    for i, (demo, n) in enumerate(zip(demos, lengths)):
        ax.plot(demo[:n, 0], demo[:n, 1], label=label if i == 0 else None, **kw)


def _draw_goals(ax, goals, label: bool = True, ms: float = 16):
    """One star per goal in its basin colour; ``label``: a legend entry per goal (one for all beyond 4)."""
    colors = _goal_colors(len(goals))
    for g, (color, goal) in enumerate(zip(colors, goals)):
        name = None
        if label:
            name = f"goal {g}" if len(goals) <= 4 else ("goals" if g == 0 else None)
        ax.plot(goal[0], goal[1], marker="*", ms=ms, color=color, mec="k", zorder=5, ls="none", label=name)


def _label_axes(ax, unit: str) -> None:
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")


def _finish(fig, ax, path, title, bounds=None, unit: str = "data units", legend: bool = True):
    # Wrapped: a mix's name plus the figures in the title outgrow a 6-inch figure.
    _style_panel(ax, title, bounds, unit, legend)
    fig.tight_layout()
    return save_figure(fig, path)


def _style_panel(ax, title, bounds, unit: str, legend: bool = True) -> None:
    ax.set_title(textwrap.fill(title, 60), fontsize=10)
    ax.set_aspect("equal", adjustable="box")
    if bounds is not None:
        ax.set_xlim(bounds[0][0], bounds[1][0])
        ax.set_ylim(bounds[0][1], bounds[1][1])
    _label_axes(ax, unit)
    if legend and ax.get_legend_handles_labels()[0]:
        legend_below(ax)


def legend_below(ax, handles=None, ncol: int = 2) -> None:
    """The panel's legend under its x label, where it hides no data."""
    kwargs = {} if handles is None else {"handles": handles}
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=ncol, fontsize=7, frameon=False, markerscale=0.7,
              **kwargs)


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Writes ``fig`` as a 256-colour PNG atomically (temporary file, then rename) and closes it.

    A palette PNG of a plot looks the same as matplotlib's RGBA one at about a third of its size, which
    keeps the committed result figures small enough to travel with the tree to the device machine.
    """
    import io

    from PIL import Image  # matplotlib's own image library

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix or '.png'}")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")  # legends below the axes included
    _plt().close(fig)
    buffer.seek(0)
    try:
        palette_png(Image.open(buffer)).save(tmp, format="png", optimize=True)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def palette_png(image):
    """``image`` (a Pillow image) as 256 colours: median cut keeps the few exact colours of a plot."""
    from PIL import Image

    return image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)


def field_panel(ax, xs, ys, velocity, demos, lengths, goals, bounds, title: str) -> None:
    """One small panel: streamlines coloured by speed, demonstrations (red), goals (stars), no ticks."""
    ax.streamplot(xs, ys, velocity[..., 0], velocity[..., 1], color=np.linalg.norm(velocity, axis=-1),
                  cmap="viridis", density=0.9, linewidth=0.6, arrowsize=0.6)
    _draw_demos(ax, demos, lengths, color="tab:red", lw=0.7)
    ax.plot(goals[:, 0], goals[:, 1], "*", color="gold", mec="k", ms=10)
    ax.set_xlim(bounds[0][0], bounds[1][0])
    ax.set_ylim(bounds[0][1], bounds[1][1])
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def demonstrations(path, demos, lengths, goals, bounds=None, title="demonstrations", unit="data units"):
    """Demonstrations ``(n, T, dim)`` with their starts and goals ``(n_goals, dim)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    _demonstrations_panel(ax, demos, lengths, goals)
    return _finish(fig, ax, path, title, bounds, unit)


def _demonstrations_panel(ax, demos, lengths, goals) -> None:
    _draw_demos(ax, demos, lengths, color="k", lw=1.2, label="demonstration")
    starts = np.asarray([demo[0] for demo in demos]).reshape(-1, np.shape(demos)[-1])
    ax.plot(starts[:, 0], starts[:, 1], "o", color="k", ms=4, ls="none", label="start")
    _draw_goals(ax, goals)


def reproductions(path, demos, lengths, reproduced, goals, bounds=None, title="reproductions", unit="data units"):
    """Demonstrations (wide grey bands) and the rollouts of the learned field from the same starts (thin
    blue lines on top, ends as crosses), so both stay visible where they coincide."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    _reproductions_panel(ax, demos, lengths, reproduced, goals)
    return _finish(fig, ax, path, title, bounds, unit)


def _reproductions_panel(ax, demos, lengths, reproduced, goals) -> None:
    _draw_demos(ax, demos, lengths, color="0.55", lw=5.0, alpha=0.45, solid_capstyle="round",
                label="demonstration")
    for i, rep in enumerate(reproduced):
        ax.plot(rep[:, 0], rep[:, 1], color="tab:blue", lw=1.1, label="reproduction" if i == 0 else None)
    ends = np.asarray([rep[-1] for rep in reproduced]).reshape(-1, np.shape(demos)[-1])
    ax.plot(ends[:, 0], ends[:, 1], "x", color="tab:blue", ms=6, mew=1.5, ls="none", label="reproduction end")
    _draw_goals(ax, goals)


def vector_field(path, xs, ys, velocity, demos, lengths, goals, bounds=None, title="learned vector field",
                 unit="data units"):
    """Streamlines of ``velocity`` ``(len(ys), len(xs), 2)`` sampled on the grid ``xs`` x ``ys``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5))
    _field_panel(fig, ax, xs, ys, velocity, demos, lengths, goals, unit)
    return _finish(fig, ax, path, title, bounds, unit)


def _field_panel(fig, ax, xs, ys, velocity, demos, lengths, goals, unit, density=1.4) -> None:
    speed = np.linalg.norm(velocity, axis=-1)
    strm = ax.streamplot(xs, ys, velocity[..., 0], velocity[..., 1], color=speed, cmap="viridis",
                         density=density, linewidth=0.8, arrowsize=0.8)
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    ax.set_aspect("equal", adjustable="box")
    bar_axis = make_axes_locatable(ax).append_axes("right", size="4%", pad=0.08)  # as tall as the panel
    fig.colorbar(strm.lines, cax=bar_axis, label=f"speed ({unit} per step)")
    _draw_demos(ax, demos, lengths, color="tab:red", lw=1.5, label="demonstration")
    _draw_goals(ax, goals)


# Colours of the grid starts that reach no goal, by why (see basins()).
_FAILURE_COLORS = {"trapped": "red", "moving": "orange", "edge": "purple"}
_FAILURE_NAMES = {"trapped": "trapped (spurious)", "moving": "still moving (spurious)",
                  "edge": "held at the box's edge (spurious)"}


def basins(path, starts, ends, nearest_goal, spurious, goals, bounds=None, title="grid: goal reached",
           still_moving=None, at_edge=None, at_displaced_goal=None, unit="data units"):
    """Grid starts coloured by the goal whose basin they are in, with a legend that gives each basin's share;
    spurious starts in red (trapped), orange (still moving at the end: late rather than trapped) or purple
    (held on the workspace box's edge by the saturation), their ends as dots of the same colour. Starts
    trapped at a goal's displaced equilibrium (``at_displaced_goal``) keep their goal's colour, lighter, and
    their ends are hollow diamonds: the basin is right, the goal's equilibrium is off. A regular grid is
    drawn as filled cells, scattered starts as squares."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    pct, handles = _basins_panel(ax, starts, ends, nearest_goal, spurious, goals, still_moving, at_edge,
                                 at_displaced_goal)
    _style_panel(ax, f"{title} ({pct:.2f}% spurious)", bounds, unit, legend=False)
    legend_below(ax, handles)
    fig.tight_layout()
    return save_figure(fig, path)


def _start_classes(spurious, still_moving, at_edge, at_displaced_goal):
    """Masks ``(ok, displaced, trapped, moving, edge)`` of the grid starts: each start in exactly one."""
    spurious = np.asarray(spurious, bool)
    none = np.zeros_like(spurious)
    moving = none if still_moving is None else np.asarray(still_moving, bool) & spurious
    edge = none if at_edge is None else np.asarray(at_edge, bool) & spurious & ~moving
    displaced = none if at_displaced_goal is None else np.asarray(at_displaced_goal, bool) & spurious & ~moving & ~edge
    trapped = spurious & ~moving & ~edge & ~displaced
    return ~spurious, displaced, trapped, moving, edge


def _grid_shape(starts) -> tuple[np.ndarray, int, int] | None:
    """``(order, n_x, n_y)`` when ``starts`` ``(n, 2)`` form a full regular grid (``starts[order]`` row by
    row, y then x), else None."""
    xs, ys = np.unique(np.round(starts[:, 0], 9)), np.unique(np.round(starts[:, 1], 9))
    if len(xs) * len(ys) != len(starts) or len(xs) < 2 or len(ys) < 2:
        return None
    order = np.lexsort((starts[:, 0], starts[:, 1]))
    return order, len(xs), len(ys)


def _basins_panel(ax, starts, ends, nearest_goal, spurious, goals, still_moving=None, at_edge=None,
                  at_displaced_goal=None, markers: bool = True) -> tuple[float, list]:
    """Draws the basins of the grid starts (see :func:`basins`); returns the spurious percentage and the
    legend's handles, one per colour and marker."""
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch

    starts, ends = np.asarray(starts)[:, :2], np.asarray(ends)[:, :2]
    nearest_goal = np.asarray(nearest_goal)
    ok, displaced, trapped, moving, edge = _start_classes(spurious, still_moving, at_edge, at_displaced_goal)
    colors = [to_rgba(c) for c in _goal_colors(len(goals))]
    rgba = np.zeros((len(starts), 4))
    for g, color in enumerate(colors):
        rgba[ok & (nearest_goal == g)] = (*color[:3], 0.55)
        rgba[displaced & (nearest_goal == g)] = (*color[:3], 0.22)
    for name, mask in (("trapped", trapped), ("moving", moving), ("edge", edge)):
        rgba[mask] = (*to_rgba(_FAILURE_COLORS[name])[:3], 0.75)
    grid = _grid_shape(starts)
    if grid is not None:
        order, n_x, n_y = grid
        xs, ys = np.unique(starts[:, 0]), np.unique(starts[:, 1])
        dx, dy = (xs[-1] - xs[0]) / (n_x - 1), (ys[-1] - ys[0]) / (n_y - 1)
        ax.imshow(rgba[order].reshape(n_y, n_x, 4), origin="lower", interpolation="nearest", zorder=0,
                  extent=(xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2))
    else:
        ax.scatter(starts[:, 0], starts[:, 1], c=rgba, s=12, marker="s", lw=0, zorder=0)
    handles = []
    n = max(len(starts), 1)
    for g, color in enumerate(colors):
        share = 100.0 * np.sum(ok & (nearest_goal == g)) / n
        handles.append(Patch(color=(*color[:3], 0.55), label=f"basin of goal {g}: {share:.1f} %"))
    for name, mask in (("trapped", trapped), ("moving", moving), ("edge", edge)):
        if mask.any():
            handles.append(Patch(color=_FAILURE_COLORS[name], alpha=0.75,
                                 label=f"{_FAILURE_NAMES[name]}: {100.0 * mask.sum() / n:.2f} %"))
    if displaced.any():
        share = 100.0 * displaced.sum() / n
        handles.append(Patch(color="0.8", label=f"at a displaced goal equilibrium: {share:.2f} %"))
    if markers:
        ax.plot(ends[ok, 0], ends[ok, 1], ".", color="k", ms=2, zorder=3)
        handles.append(ax.plot([], [], ".", color="k", ms=4, ls="none", label="grid end")[0])
        for name, mask in (("trapped", trapped), ("moving", moving), ("edge", edge)):
            if mask.any():
                ax.plot(ends[mask, 0], ends[mask, 1], "o", color=_FAILURE_COLORS[name], mec="k", ms=5, zorder=4)
        if displaced.any():
            ax.scatter(ends[displaced, 0], ends[displaced, 1], facecolors="none", s=60, marker="D", lw=1.5,
                       edgecolors=[colors[g] for g in nearest_goal[displaced]], zorder=4)
            handles.append(ax.scatter([], [], facecolors="none", marker="D", edgecolors="k",
                                      label="end at a displaced equilibrium"))
    _draw_goals(ax, goals, label=False)
    handles.append(ax.plot([], [], "*", ms=12, color="0.8", mec="k", ls="none", label="goals")[0])
    return 100.0 * np.mean(np.asarray(spurious, bool)), handles


def losses(path, logs: dict, title="training losses", max_lines: int = 8, max_points: int = 2000):
    """Loss curves ``{name: (n_runs, iterations)}`` on a log scale, each a running mean over 50 iterations
    drawn at ``max_points`` iterations at most: one line per run for up to ``max_lines`` runs; for more (a
    seed sweep) the median over the runs with the band of their 10-90 % quantiles, which stays readable and
    quick to draw (64 seeds x 41 000 iterations x 5 terms as lines took 10 s). The total (``loss``) is drawn
    last, in black; schedules (entries ending in ``_weight``, e.g. the decaying mapping weight) are not
    losses and go on a linear axis of their own, dashed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    n_runs = max((len(np.atleast_2d(v)) for v in logs.values()), default=0)
    schedules = {k: v for k, v in logs.items() if k.endswith("_weight")}
    terms = sorted((k for k in logs if k not in schedules), key=lambda k: (k == "loss", k))
    for i, name in enumerate(terms):
        color, width = ("k", 1.8) if name == "loss" else (f"C{i}", 1.0)
        label = "total loss" if name == "loss" else name
        _draw_curves(ax, logs[name], max_points, max_lines, n_runs, color, width, label)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (running mean over 50 iterations, log scale)", fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    if schedules:
        right = ax.twinx()
        for j, (name, values) in enumerate(sorted(schedules.items())):
            _draw_curves(right, values, max_points, max_lines, n_runs, f"C{len(terms) + j}", 1.0,
                         f"{name} (schedule, right axis)", ls="--")
        right.set_ylabel("schedule value", fontsize=8)
        right.set_ylim(bottom=0.0)
        more_handles, more_labels = right.get_legend_handles_labels()
        handles, labels = handles + more_handles, labels + more_labels
    ax.legend(handles, labels, fontsize=7, loc="upper right")
    ax.set_title(title + (f" (median of {n_runs} runs, 10-90 % band)" if n_runs > max_lines else ""), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _draw_curves(ax, values, max_points, max_lines, n_runs, color, width, label, ls="-") -> None:
    iteration, curves = _smoothed_curves(np.atleast_2d(np.asarray(values, dtype=np.float64)), max_points)
    if n_runs <= max_lines:
        for j, run in enumerate(curves):
            ax.plot(iteration, run, color=color, alpha=0.9 if j == 0 else 0.35, lw=width, ls=ls,
                    label=label if j == 0 else None, zorder=3 if color == "k" else 2)
    else:
        low, median, high = np.nanquantile(curves, [0.1, 0.5, 0.9], axis=0)
        ax.fill_between(iteration, low, high, color=color, alpha=0.25, lw=0)
        ax.plot(iteration, median, color=color, lw=width, ls=ls, label=label)


def summary(path, xs, ys, velocity, demos, lengths, reproduced, goals, grid, bounds, title: str,
            unit: str = "data units"):
    """One figure for a README or a report: the learned field, the grid's basins and the reproductions side
    by side, each with its legend. ``grid``: ``(starts, ends, nearest_goal, spurious, still_moving, at_edge,
    at_displaced_goal)`` as for :func:`basins`."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16.5, 5.2))
    _field_panel(fig, axes[0], xs, ys, velocity, demos, lengths, goals, unit, density=1.1)
    _style_panel(axes[0], "learned vector field", bounds, unit)
    pct, handles = _basins_panel(axes[1], *grid[:4], goals, *grid[4:])
    _style_panel(axes[1], f"basins of the {len(grid[0])} grid starts ({pct:.2f}% spurious)", bounds, unit,
                 legend=False)
    legend_below(axes[1], handles)
    _reproductions_panel(axes[2], demos, lengths, reproduced, goals)
    _style_panel(axes[2], "demonstrations and reproductions", bounds, unit)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return save_figure(fig, path)


def _smoothed_curves(values: np.ndarray, max_points: int, width: int = 50):
    """``(iteration, curves)``: the running means over ``width`` iterations of ``values (n_runs, iterations)``
    (none for a log no longer than that), at no more than ``max_points`` evenly spaced iterations (1-based,
    each the last of its window)."""
    width = width if values.shape[1] > width else 1  # a short log is drawn as it is
    sums = np.cumsum(np.pad(values, ((0, 0), (1, 0))), axis=1)
    means = (sums[:, width:] - sums[:, :-width]) / width
    at = np.unique(np.linspace(0, means.shape[1] - 1, min(max_points, means.shape[1])).astype(int))
    return at + width, means[:, at]


# --- Continuous case -------------------------------------------------------------------------------


def contour_panel(ax, xs, ys, velocity, contour, bounds, title: str, negatives=None, ends=None, spurious=None,
                  theta=None, legend: bool = False, unit: str | None = None) -> None:
    """Streamlines of the learned field with the goal contour (coloured by its assigned angle ``theta``),
    optional hard negatives (grey dots) and grid end points (black; spurious ones red crosses); ``legend``
    names each; ``unit``: label the axes in it (else a small panel without ticks)."""
    ax.streamplot(xs, ys, velocity[..., 0], velocity[..., 1], color=np.linalg.norm(velocity, axis=-1),
                  cmap="viridis", density=0.9, linewidth=0.6, arrowsize=0.6)
    if negatives is not None:
        ax.plot(negatives[:, 0], negatives[:, 1], ".", color="0.6", ms=1.0, label="hard negatives")
    closed = np.concatenate([contour, contour[:1]])
    if theta is None:
        ax.plot(closed[:, 0], closed[:, 1], "-", color="tab:red", lw=1.5, label="contour")
    else:
        ax.scatter(contour[:, 0], contour[:, 1], c=theta, cmap="hsv", s=3, vmin=-np.pi, vmax=np.pi, zorder=3,
                   label="contour (colour: assigned angle)")
    if ends is not None:
        good = ~spurious if spurious is not None else np.ones(len(ends), bool)
        ax.plot(ends[good, 0], ends[good, 1], ".", color="k", ms=2.5, zorder=4, label="grid ends")
        if spurious is not None and spurious.any():
            ax.plot(ends[spurious, 0], ends[spurious, 1], "x", color="red", ms=4, zorder=5,
                    label=f"spurious ends ({int(spurious.sum())})")
    ax.set_xlim(bounds[0][0], bounds[1][0])
    ax.set_ylim(bounds[0][1], bounds[1][1])
    ax.set_aspect("equal")
    if unit is None:
        ax.set_xticks([])
        ax.set_yticks([])
    else:
        _label_axes(ax, unit)
    ax.set_title(title, fontsize=8)
    if legend:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14 if unit else -0.03), ncol=2, fontsize=7,
                  markerscale=2.0, frameon=False)


def arc_panel(ax, arc_fraction, covered, bins: int = 100, coverage_pct: float | None = None) -> None:
    """Where the grid's ends sit along the contour: a histogram of their positions ``arc_fraction``
    ``(n_ends,)`` (fractions of its length from the first sample, NaN for spurious ends), with the arcs no end
    covers (``covered`` ``(n_points,)`` False, samples uniform in arc length) shaded red."""
    arc = np.asarray(arc_fraction, float)
    arc = arc[np.isfinite(arc)]
    ax.hist(100.0 * arc, bins=bins, range=(0.0, 100.0), color="0.25", label="grid ends")
    bare = ~np.asarray(covered, bool)
    n = bare.size
    # One span per run of uncovered samples: where a run starts and where it stops.
    edges = np.flatnonzero(np.diff(np.r_[0, bare.astype(np.int8), 0]))
    for start, stop in edges.reshape(-1, 2):
        ax.axvspan(100.0 * start / n, 100.0 * stop / n, color="tab:red", alpha=0.25, lw=0)
    if edges.size:
        ax.plot([], [], "s", color="tab:red", alpha=0.4, label="not covered")
    ax.set_xlim(0.0, 100.0)
    ax.set_xlabel("position along the contour (% of its length)")
    ax.set_ylabel("grid ends per bin")
    title = "grid ends along the contour"
    if coverage_pct is not None:
        title += f": {coverage_pct:.1f} % of it covered"
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6)


def contour_figure(path, xs, ys, velocity, contour, theta, negatives, ends, spurious, latent, bounds,
                   title="learned contour field", demos=None, lengths=None, arc_fraction=None, covered=None,
                   unit: str = "data units"):
    """The task-space field (contour, negatives, grid ends, optional demonstrations in white, a legend), the
    encoded contour in the latent plane ``psi(x)[:2]`` coloured by the assigned angle and, given
    ``arc_fraction`` and ``covered`` (see :func:`arc_panel`), the ends along the contour's arc length."""
    plt = _plt()
    arcs = arc_fraction is not None and covered is not None
    fig, axes = plt.subplots(1, 3 if arcs else 2, figsize=(15 if arcs else 10, 4.8))
    a, b = axes[0], axes[1]
    if demos is not None and len(demos):
        _draw_demos(a, demos, lengths, color="white", lw=2.2, zorder=6)
        _draw_demos(a, demos, lengths, color="tab:red", lw=1.0, zorder=7, label="demonstration")
    contour_panel(a, xs, ys, velocity, contour, bounds, title, negatives, ends, spurious, theta, legend=True,
                  unit=unit)
    t = np.linspace(-np.pi, np.pi, 200)
    b.plot(np.cos(t), np.sin(t), "k--", lw=0.8, label="unit circle")
    b.scatter(latent[:, 0], latent[:, 1], c=theta, cmap="hsv", s=4, vmin=-np.pi, vmax=np.pi, label="encoded contour")
    b.set_aspect("equal")
    b.set_xlabel("psi(x)[0]")
    b.set_ylabel("psi(x)[1]")
    b.legend(fontsize=6, loc="upper right")
    b.set_title("contour in the latent plane psi(x)[:2] (colour: assigned angle)", fontsize=8)
    if arcs:
        covered = np.asarray(covered, bool)
        arc_panel(axes[2], arc_fraction, covered, coverage_pct=100.0 * covered.mean())
    fig.tight_layout()
    return save_figure(fig, path)


# --- Poses (R^3 x S^3) -----------------------------------------------------------------------------


def pose_paths(path, demos, lengths, reproductions, start_paths, start_goal, start_converged, goals, angles,
               title="poses", unit: str = "data units"):
    """Three panels: 3-D positions of the demonstrations (solid) and their reproductions (dashed); 3-D
    position paths from random start poses, coloured by the goal they reached (red: not converged); and the
    angle to the reached goal over time for those paths (degrees, log scale).

    ``demos``/``reproductions`` ``(n_demos, T, dim)``; ``start_paths`` ``(n_paths, steps + 1, dim)`` with
    ``start_goal``/``start_converged`` ``(n_paths,)``; ``angles`` ``(n_paths, steps + 1)``; data units.
    """
    plt = _plt()
    colors = _goal_colors(len(goals))
    fig = plt.figure(figsize=(15, 4.8))
    ax1 = fig.add_subplot(1, 3, 1, projection="3d")
    ax2 = fig.add_subplot(1, 3, 2, projection="3d")
    ax3 = fig.add_subplot(1, 3, 3)
    for i, (demo, rep, n) in enumerate(zip(demos, reproductions, lengths)):
        ax1.plot(*demo[:n, :3].T, color="0.4", lw=1.2, label="demonstrations" if i == 0 else None)
        ax1.plot(*rep[:n, :3].T, color="C0", lw=1.0, ls="--", label="reproductions" if i == 0 else None)
    for p, g, ok in zip(start_paths, start_goal, start_converged):
        ax2.plot(*p[:, :3].T, color=colors[g] if ok else "red", lw=0.7, alpha=0.7)
        ax2.scatter(*p[:1, :3].T, color="k", s=4)
    for a, g, ok in zip(angles, start_goal, start_converged):
        ax3.plot(np.maximum(a, 1e-3), color=colors[g] if ok else "red", lw=0.7, alpha=0.6)
    for ax in (ax1, ax2):
        for color, goal in zip(colors, goals):
            ax.scatter(*goal[:3], marker="*", s=200, color=color, edgecolors="k", depthshade=False)
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
        ax.set_zlabel(f"z ({unit})")
    ax1.legend(fontsize=8)
    for g, color in enumerate(colors):
        ax2.plot([], [], color=color, label=f"reached goal {g}")
    ax2.plot([], [], color="red", label="not converged")
    ax2.plot([], [], ".", color="k", ls="none", label="start")
    ax2.plot([], [], "*", color="0.8", mec="k", ms=10, ls="none", label="goal positions")
    ax2.legend(fontsize=7, loc="upper left")
    ax1.set_title(f"{title}: demonstrations")
    ax2.set_title(f"random starts ({np.mean(start_converged) * 100:.1f}% converged)")
    ax3.set_yscale("log")
    ax3.set_xlabel("step")
    ax3.set_ylabel("angle to the reached goal (deg)")
    ax3.set_title("orientation convergence")
    fig.tight_layout()
    return save_figure(fig, path)


def pose_errors(path, position_error, angle_error, position_tolerance, angle_tolerance, title="final errors",
                unit: str = "data units"):
    """Histograms of the final position error (data units) and angle error (degrees) of random starts, with
    the convergence tolerances as vertical lines."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, values, tol, name, tol_unit in (
            (axes[0], position_error, position_tolerance, f"position error ({unit})", unit),
            (axes[1], angle_error, angle_tolerance, "angle error (deg)", "deg")):
        values = np.maximum(np.asarray(values, float), 1e-6)
        bins = np.logspace(np.log10(values.min()), np.log10(max(values.max(), tol * 1.01)), 50)
        ax.hist(values, bins=bins, color="C0")
        ax.axvline(tol, color="red", ls="--", label=f"tolerance {tol:.3g} {tol_unit}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(plt.NullFormatter())  # crowded labels on short log ranges
        ax.set_xlabel(name)
        ax.set_ylabel("random start poses")
        ax.legend(fontsize=8)
    within = (np.asarray(position_error) <= position_tolerance) & (np.asarray(angle_error) <= angle_tolerance)
    fig.suptitle(f"{title}: {100 * np.mean(within):.2f}% within both tolerances")
    fig.tight_layout()
    return save_figure(fig, path)
