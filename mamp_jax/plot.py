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


def _goal_colors(n_goals: int):
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n_goals <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n_goals)]


def _draw_demos(ax, demos, lengths, label=None, **kw):
    for i, (demo, n) in enumerate(zip(demos, lengths)):
        ax.plot(demo[:n, 0], demo[:n, 1], label=label if i == 0 else None, **kw)


def _draw_goals(ax, goals):
    for color, g in zip(_goal_colors(len(goals)), goals):
        ax.plot(g[0], g[1], marker="*", ms=16, color=color, mec="k", zorder=5)


def _finish(fig, ax, path, title, bounds=None):
    # Wrapped: a mix's name plus the figures in the title outgrow a 6-inch figure.
    ax.set_title(textwrap.fill(title, 60), fontsize=10)
    ax.set_aspect("equal", adjustable="box")
    if bounds is not None:
        ax.set_xlim(bounds[0][0], bounds[1][0])
        ax.set_ylim(bounds[0][1], bounds[1][1])
    fig.tight_layout()
    return save_figure(fig, path)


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
    fig.savefig(buffer, format="png", dpi=dpi)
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


def demonstrations(path, demos, lengths, goals, bounds=None, title="demonstrations"):
    """Demonstrations ``(n, T, dim)`` with their goals ``(n_goals, dim)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    _draw_demos(ax, demos, lengths, color="k", lw=1.2)
    for demo in demos:
        ax.plot(demo[0, 0], demo[0, 1], "o", color="k", ms=4)
    _draw_goals(ax, goals)
    return _finish(fig, ax, path, title, bounds)


def reproductions(path, demos, lengths, reproduced, goals, bounds=None, title="reproductions"):
    """Demonstrations (grey) and the rollouts of the learned field from the same starts (colour)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    _draw_demos(ax, demos, lengths, color="0.6", lw=2.5, label="demonstration")
    for rep in reproduced:
        ax.plot(rep[:, 0], rep[:, 1], color="tab:blue", lw=1.2)
    ax.plot([], [], color="tab:blue", label="reproduction")
    _draw_goals(ax, goals)
    ax.legend(loc="best", fontsize=8)
    return _finish(fig, ax, path, title, bounds)


def vector_field(path, xs, ys, velocity, demos, lengths, goals, bounds=None, title="learned vector field"):
    """Streamlines of ``velocity`` ``(len(ys), len(xs), 2)`` sampled on the grid ``xs`` x ``ys``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    speed = np.linalg.norm(velocity, axis=-1)
    strm = ax.streamplot(xs, ys, velocity[..., 0], velocity[..., 1], color=speed, cmap="viridis",
                         density=1.4, linewidth=0.8, arrowsize=0.8)
    fig.colorbar(strm.lines, ax=ax, label="speed (data units / step)")
    _draw_demos(ax, demos, lengths, color="tab:red", lw=1.5)
    _draw_goals(ax, goals)
    return _finish(fig, ax, path, title, bounds)


def basins(path, starts, ends, nearest_goal, spurious, goals, bounds=None, title="grid: goal reached",
           still_moving=None, at_edge=None, at_displaced_goal=None):
    """Grid starts coloured by the goal their rollout reached; spurious starts and ends in red, those
    still moving at the end (``still_moving``, late rather than trapped) in orange, those trapped on the
    workspace box's edge (``at_edge``, held there by the saturation) in purple. Starts trapped at a goal's
    displaced equilibrium (``at_displaced_goal``) keep their goal's colour, lighter, and their ends are drawn
    as hollow diamonds: the basin is right, the goal's equilibrium is off."""
    plt = _plt()
    colors = np.array(_goal_colors(len(goals)))
    fig, ax = plt.subplots(figsize=(6, 5))
    ok = ~spurious
    moving = np.zeros_like(spurious) if still_moving is None else still_moving & spurious
    edge = np.zeros_like(spurious) if at_edge is None else np.asarray(at_edge) & spurious & ~moving
    displaced = (np.zeros_like(spurious) if at_displaced_goal is None
                 else np.asarray(at_displaced_goal) & spurious & ~moving & ~edge)
    trapped = spurious & ~moving & ~edge & ~displaced
    size = float(np.clip(12000.0 / max(len(starts), 1), 2.0, 60.0))  # squares that tile the grid
    ax.scatter(starts[ok, 0], starts[ok, 1], c=colors[nearest_goal[ok]], s=size, marker="s", alpha=0.5, lw=0)
    if displaced.any():
        ax.scatter(starts[displaced, 0], starts[displaced, 1], c=colors[nearest_goal[displaced]], s=size, marker="s",
                   alpha=0.2, lw=0)
        ax.scatter(ends[displaced, 0], ends[displaced, 1], facecolors="none", s=60, marker="D", lw=1.5,
                   edgecolors=colors[nearest_goal[displaced]], label="end at a displaced goal equilibrium")
    for mask, color, name in ((trapped, "red", "spurious"), (moving, "orange", "spurious, still moving"),
                              (edge, "purple", "spurious, at the workspace edge")):
        if mask.any():
            ax.scatter(starts[mask, 0], starts[mask, 1], c=color, s=10, marker="x", label=f"{name} start")
            ax.scatter(ends[mask, 0], ends[mask, 1], c=color, s=40, marker="o", edgecolors="k", label=f"{name} end")
    if spurious.any():
        ax.legend(loc="best", fontsize=8)
    ax.scatter(ends[ok, 0], ends[ok, 1], c="k", s=4)
    _draw_goals(ax, goals)
    # Each goal's share of the grid: a goal that no start reaches (the field flows past it) shows 0 % in
    # red, which the spurious count alone never reveals.
    for g, goal in enumerate(np.asarray(goals)):
        share = 100.0 * np.mean(ok & (nearest_goal == g))
        ax.annotate(f"{share:.1f}%", goal[:2], xytext=(6, 8), textcoords="offset points", fontsize=8,
                    color="red" if share < 0.5 else "k", fontweight="bold" if share < 0.5 else "normal")
    pct = 100.0 * spurious.mean()
    late = f", {100.0 * moving.mean():.2f}% still moving" if moving.any() else ""
    late += f", {100.0 * edge.mean():.2f}% at the edge" if edge.any() else ""
    late += f", {100.0 * displaced.mean():.2f}% at displaced goals" if displaced.any() else ""
    return _finish(fig, ax, path, f"{title} ({pct:.2f}% spurious{late})", bounds)


def losses(path, logs: dict, title="training losses", max_lines: int = 8, max_points: int = 2000):
    """Loss curves ``{name: (n_runs, iterations)}`` on a log scale, each a running mean over 50 iterations
    drawn at ``max_points`` iterations at most: one line per run for up to ``max_lines`` runs; for more (a
    seed sweep) the median over the runs with the band of their 10-90 % quantiles, which stays readable and
    quick to draw (64 seeds x 41 000 iterations x 5 terms as lines took 10 s)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    n_runs = max((len(np.atleast_2d(v)) for v in logs.values()), default=0)
    for i, (name, values) in enumerate(sorted(logs.items())):
        iteration, curves = _smoothed_curves(np.atleast_2d(np.asarray(values, dtype=np.float64)), max_points)
        if n_runs <= max_lines:
            for j, run in enumerate(curves):
                ax.plot(iteration, run, color=f"C{i}", alpha=0.9 if j == 0 else 0.35, lw=1,
                        label=name if j == 0 else None)
        else:
            low, median, high = np.nanquantile(curves, [0.1, 0.5, 0.9], axis=0)
            ax.fill_between(iteration, low, high, color=f"C{i}", alpha=0.25, lw=0)
            ax.plot(iteration, median, color=f"C{i}", lw=1, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.legend(fontsize=7)
    ax.set_title(title + (f" (median of {n_runs} runs, 10-90 % band)" if n_runs > max_lines else ""))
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
                  theta=None, legend: bool = False) -> None:
    """Streamlines of the learned field with the goal contour (coloured by its assigned angle ``theta``),
    optional hard negatives (grey dots) and grid end points (black; spurious ones red crosses); ``legend``
    names each."""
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
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)
    if legend:
        ax.legend(loc="upper right", fontsize=6, markerscale=2.0, framealpha=0.85)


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
                   title="learned contour field", demos=None, lengths=None, arc_fraction=None, covered=None):
    """The task-space field (contour, negatives, grid ends, optional demonstrations in white, a legend), the
    encoded contour in the latent plane ``psi(x)[:2]`` coloured by the assigned angle and, given
    ``arc_fraction`` and ``covered`` (see :func:`arc_panel`), the ends along the contour's arc length."""
    plt = _plt()
    arcs = arc_fraction is not None and covered is not None
    fig, axes = plt.subplots(1, 3 if arcs else 2, figsize=(15 if arcs else 10, 4.8))
    a, b = axes[0], axes[1]
    contour_panel(a, xs, ys, velocity, contour, bounds, title, negatives, ends, spurious, theta, legend=True)
    if demos is not None and len(demos):
        _draw_demos(a, demos, lengths, color="white", lw=2.2, zorder=6)
        _draw_demos(a, demos, lengths, color="tab:red", lw=1.0, zorder=7)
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
               title="poses"):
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
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
    ax1.legend(fontsize=8)
    ax1.set_title(f"{title}: demonstrations")
    ax2.set_title(f"random starts ({np.mean(start_converged) * 100:.1f}% converged)")
    ax3.set_yscale("log")
    ax3.set_xlabel("step")
    ax3.set_ylabel("angle to the reached goal (deg)")
    ax3.set_title("orientation convergence")
    fig.tight_layout()
    return save_figure(fig, path)


def pose_errors(path, position_error, angle_error, position_tolerance, angle_tolerance, title="final errors"):
    """Histograms of the final position error (data units) and angle error (degrees) of random starts, with
    the convergence tolerances as vertical lines."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, values, tol, name in ((axes[0], position_error, position_tolerance, "position error"),
                                  (axes[1], angle_error, angle_tolerance, "angle error (deg)")):
        values = np.maximum(np.asarray(values, float), 1e-6)
        bins = np.logspace(np.log10(values.min()), np.log10(max(values.max(), tol * 1.01)), 50)
        ax.hist(values, bins=bins, color="C0")
        ax.axvline(tol, color="red", ls="--", label=f"tolerance {tol:g}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(plt.NullFormatter())  # crowded labels on short log ranges
        ax.set_xlabel(name)
        ax.legend(fontsize=8)
    within = (np.asarray(position_error) <= position_tolerance) & (np.asarray(angle_error) <= angle_tolerance)
    fig.suptitle(f"{title}: {100 * np.mean(within):.2f}% within both tolerances")
    fig.tight_layout()
    return save_figure(fig, path)
