"""Where a stacked CONDOR model traps grid starts, and which of two mechanisms holds them there.

Stacked CONDOR (:mod:`mamp_jax.methods.stacked`) applies, at each state, the single-goal model of the nearest
goal. A start can then end away from every goal in two ways:

- **head-on at a boundary**: the end state lies on the bisector between two goals' regions and each of the
  two sub-models there pushes into the other's region, so Euler steps cross the boundary and come back (a
  sliding equilibrium that neither sub-model has on its own);
- **own equilibrium**: the sub-model in charge has a spurious equilibrium of its own inside its region (its
  velocity vanishes there), which the partition cannot cause or cure;
- **workspace edge**: the end lies on the edge of the workspace box and the sub-model in charge points out
  of it, so the saturated step (``Config.saturate``) is clipped to nothing.

Usage (a cell saved by ``table1.py --save-params``; run ``r`` is dataset ``r // seeds``, seed ``seed + r %
seeds``)::

    python experiments/table1.py --goals 3 --seeds 1 --seed 2 --methods stacked_condor --datasets 3: \\
        --iterations 10000 --save-params --out OUT
    python experiments/stacked_traps.py OUT_params/3_stacked_condor [--run 0] [--out PATH]

Evaluates the run's grid exactly as the table does, then for every trapped end state (spurious and not
still moving) measures its distance to the nearest region boundary and the normal velocities of the two
sub-models on either side. Writes ``PATH.json`` (the counts and the table's grid numbers, to check against
the table) and ``PATH.png`` (each sub-model's field over the whole workspace, the combined field, the region
boundaries and the trapped ends).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1 import LAIR, group_runs  # noqa: E402

from mamp_jax import jsonio
from mamp_jax.checkpoint import load_run  # noqa: E402
from mamp_jax.data import denormalize, normalize  # noqa: E402
from mamp_jax.evaluate import evaluate  # noqa: E402
from mamp_jax.methods import build_model  # noqa: E402
from mamp_jax.methods.stacked import single_goal_config  # noqa: E402
from mamp_jax.metrics.threshold import threshold_value  # noqa: E402
from mamp_jax.model import Params, goals_data_units, make_model  # noqa: E402
from mamp_jax.plot import save_figure  # noqa: E402
from mamp_jax.run_metrics import first_run  # noqa: E402

# An end is "at" a boundary when it lies within this many of its own last step lengths of it, or within
# this fraction of the goals' spacing, whichever is larger (a trapped end moves < threshold / 1000 a step).
BOUNDARY_STEPS = 3.0
BOUNDARY_FRACTION = 0.01


def load_cell(params_dir, lair=LAIR):
    """``(config, model, params, runs, meta)`` of a cell saved by ``table1.py --save-params``."""
    params, config, meta = load_run(params_dir)
    if config.method != "stacked_condor":
        raise SystemExit(f"{params_dir}: method {config.method!r}, not stacked_condor")
    _, runs = group_runs(meta["specs"], config, meta["seeds"], Path(lair))
    n_runs = int(np.asarray(runs.demos).shape[0])
    leading = {int(np.shape(a)[0]) for a in jax.tree.leaves(params)}
    if leading != {n_runs}:
        raise SystemExit(f"{params_dir}: params have {sorted(leading)} runs, the cell's data {n_runs}")
    return config, build_model(config, 2), params, runs, meta


def sub_velocities(config, params, points):
    """``(n_goals, n, 2)`` data-unit velocity (one step, kept inside the workspace box) of every sub-model at
    ``points`` ``(n, 2)``."""
    sub = make_model(single_goal_config(config), 2)
    return jax.vmap(lambda net, goal: sub.velocity(Params(net, params.stats._replace(goals=goal[None])), points))(
        params.net, params.stats.goals)


def boundary_geometry(points, goals):
    """For ``points`` ``(n, 2)`` and ``goals`` ``(k, 2)``: the goal in charge, its nearest neighbour across a
    region boundary, the distance to that boundary (the bisector of the two) and the boundary's unit normal
    pointing from the region in charge into the neighbour's."""
    d2 = jnp.sum((points[:, None, :] - goals[None]) ** 2, axis=-1)  # (n, k)
    own = jnp.argmin(d2, axis=-1)
    spacing = jnp.linalg.norm(goals[own][:, None, :] - goals[None], axis=-1)  # (n, k)
    to_bisector = (d2 - jnp.take_along_axis(d2, own[:, None], 1)) / (2.0 * jnp.where(spacing > 0, spacing, 1.0))
    to_bisector = jnp.where(jnp.arange(goals.shape[0])[None] == own[:, None], jnp.inf, to_bisector)
    other = jnp.argmin(to_bisector, axis=-1)
    normal = goals[other] - goals[own]
    normal = normal / jnp.linalg.norm(normal, axis=-1, keepdims=True)
    return own, other, jnp.min(to_bisector, axis=-1), normal


def analyse(config, model, params, runs, run: int, meta: dict) -> tuple[dict, dict]:
    """The counts of one run and the arrays the figure draws."""
    p = first_run(params, run)
    data = first_run(runs, run)
    demos = denormalize(data.demos, data.x_min, data.x_max)
    threshold = threshold_value(config, data.x_min, data.x_max)
    ev = evaluate(model, p, demos, data.lengths, grid=config.grid, grid_steps=config.grid_steps,
                  threshold=threshold, grid_batch=config.grid_batch, run_axes=0)
    g = ev.grid
    trapped = np.asarray(g.spurious & ~g.still_moving)
    ends = jnp.asarray(np.asarray(g.ends)[trapped])
    goals = goals_data_units(p.stats)
    own, other, distance, normal = boundary_geometry(ends, goals)
    velocities = sub_velocities(config, p, ends)  # (k, n, 2)
    idx = jnp.arange(ends.shape[0])
    v_own = velocities[own, idx]
    v_other = velocities[other, idx]
    into_other = jnp.sum(v_own * normal, axis=-1)  # > 0: the model in charge pushes across the boundary
    into_own = -jnp.sum(v_other * normal, axis=-1)  # > 0: the neighbour pushes back
    combined = model.velocity(p, ends)
    spacings = np.linalg.norm(np.asarray(goals)[:, None] - np.asarray(goals)[None], axis=-1)
    gap = float(spacings[~np.eye(len(spacings), dtype=bool)].min())
    near = np.asarray(distance <= jnp.maximum(BOUNDARY_STEPS * jnp.linalg.norm(v_own, axis=-1),
                                              BOUNDARY_FRACTION * gap))
    # Held at the workspace box: on its edge, with the model in charge pushing out (the step is clipped).
    z = normalize(ends, p.stats.x_min, p.stats.x_max)
    raw = model.velocity_normalized(p, z)  # the model in charge's velocity before the clip
    at_edge = np.asarray(jnp.any((jnp.abs(z) >= 1.0 - 1e-4) & (raw * jnp.sign(z) > 0), axis=-1))
    head_on = ~at_edge & near & np.asarray((into_other > 0) & (into_own > 0))
    speed_own = np.asarray(jnp.linalg.norm(v_own, axis=-1))
    own_equilibrium = ~at_edge & ~head_on & (speed_own <= threshold / 1000.0)
    n_grid = int(np.asarray(g.spurious).size)
    n_trapped = int(trapped.sum())
    # Trapped ends closer than the threshold are one trap: its place, region, kind and how many starts it holds.
    points = []
    if n_trapped:
        cells, first, counts = np.unique(np.round(np.asarray(ends) / threshold), axis=0, return_index=True,
                                         return_counts=True)
        kind = np.select([at_edge, head_on, own_equilibrium], ["workspace edge", "head-on", "own equilibrium"],
                         "other")
        for i in np.argsort(-counts):
            j = first[i]
            points.append({"point": np.asarray(ends[j]).round(2).tolist(), "starts": int(counts[i]),
                           "goal_in_charge": int(own[j]), "kind": str(kind[j])})
    pairs = {}
    for a, b in zip(np.asarray(own)[head_on], np.asarray(other)[head_on]):
        key = f"{min(a, b)}-{max(a, b)}"
        pairs[key] = pairs.get(key, 0) + 1
    report = {
        "params": meta.get("params_dir"), "run": run, "dataset": meta["datasets"][run // meta["seeds"]],
        "seed": meta["seed"] + run % meta["seeds"], "grid": config.grid, "grid_steps": config.grid_steps,
        "threshold": threshold,
        "spurious_pct": float(g.spurious_pct), "still_moving_pct": float(g.still_moving_pct),
        "trapped": n_trapped, "trapped_pct": 100.0 * n_trapped / n_grid,
        "trapped_at_boundary": int(near.sum()), "trapped_head_on": int(head_on.sum()),
        "head_on_by_goal_pair": pairs,
        "trapped_at_workspace_edge": int(at_edge.sum()),
        # The evaluation's own edge count (metrics.json's spurious_edge_pct): trapped ends on the box's edge,
        # whichever way the field points there; at least the count above.
        "grid_at_edge": int(np.asarray(g.at_edge).sum()),
        "trapped_own_equilibrium": int(own_equilibrium.sum()),
        "trapped_other": int(n_trapped - head_on.sum() - at_edge.sum() - own_equilibrium.sum()),
        "distinct_trap_points": len(points),
        "trap_points": points[:5],
        "median_boundary_distance": float(np.median(np.asarray(distance))) if n_trapped else None,
        "median_speed_in_charge": float(np.median(speed_own)) if n_trapped else None,
        "median_speed_combined": float(np.median(np.asarray(jnp.linalg.norm(combined, axis=-1))))
        if n_trapped else None,
        "goals": np.asarray(goals).tolist(),
    }
    arrays = {"p": p, "demos": np.asarray(demos), "lengths": np.asarray(data.lengths), "ends": np.asarray(ends),
              "head_on": head_on, "at_edge": at_edge, "starts": np.asarray(g.starts)[trapped],
              "goals": np.asarray(goals),
              "bounds": (np.asarray(data.x_min), np.asarray(data.x_max))}
    return report, arrays


def figure(config, model, arrays, report, path: Path, n: int = 40):
    lo, hi = arrays["bounds"]
    xs, ys = np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n)
    X, Y = np.meshgrid(xs, ys)
    points = jnp.asarray(np.stack([X.ravel(), Y.ravel()], -1), jnp.float32)
    p, goals = arrays["p"], arrays["goals"]
    subs = np.asarray(sub_velocities(config, p, points))
    combined = np.asarray(model.velocity(p, points))
    fine = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 300), np.linspace(lo[1], hi[1], 300)), -1)
    region = np.argmin(np.sum((fine[..., None, :] - goals) ** 2, axis=-1), axis=-1)
    k = len(goals)
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    fig, axes = plt.subplots(1, k + 1, figsize=(4.2 * (k + 1), 4.2 * aspect + 1.2), constrained_layout=True)
    colors = plt.cm.tab10(np.arange(k))
    panels = [(f"sub-model of goal {i}", subs[i]) for i in range(k)] + [("combined (nearest goal)", combined)]
    for ax, (title, v) in zip(axes, panels):
        ax.streamplot(xs, ys, v[:, 0].reshape(n, n), v[:, 1].reshape(n, n), color="0.55", density=1.0,
                      linewidth=0.6, arrowsize=0.7)
        ax.contour(fine[..., 0], fine[..., 1], region, levels=np.arange(k) + 0.5, colors="k", linewidths=0.8,
                   linestyles="--")
        for d, length in zip(arrays["demos"], arrays["lengths"]):
            if length > 0:
                ax.plot(d[:length, 0], d[:length, 1], lw=0.8, color="tab:blue", alpha=0.6)
        ends, head_on, edge = arrays["ends"], arrays["head_on"], arrays["at_edge"]
        rest = ~head_on & ~edge
        if ax is axes[-1]:  # the starts each trap holds, on the combined field
            starts = arrays["starts"]
            ax.scatter(starts[:, 0], starts[:, 1], s=3, c="purple", alpha=0.25, lw=0, label="starts trapped")
        ax.scatter(ends[head_on, 0], ends[head_on, 1], s=14, c="red", marker="x", label="trapped, head-on")
        ax.scatter(ends[edge, 0], ends[edge, 1], s=40, c="purple", marker="s", label="trapped, workspace edge",
                   clip_on=False, zorder=6)
        ax.scatter(ends[rest, 0], ends[rest, 1], s=14, c="orange", marker="+", label="trapped, other")
        ax.scatter(goals[:, 0], goals[:, 1], s=60, c=colors, edgecolors="k", zorder=5)
        ax.set_title(title, fontsize=10)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
    axes[-1].legend(loc="lower left", fontsize=7, framealpha=0.9)
    fig.suptitle(f"stacked CONDOR, {report['dataset']}, seed {report['seed']}: {report['trapped_pct']:.2f} % of "
                 f"the grid trapped at {report['distinct_trap_points']} point(s): {report['trapped_head_on']} starts "
                 f"head-on at a region boundary, {report['trapped_at_workspace_edge']} at the workspace edge, "
                 f"{report['trapped_own_equilibrium']} at a sub-model's own equilibrium (dashed: the nearest-goal "
                 "regions)", fontsize=9)
    save_figure(fig, path.with_suffix(".png"), dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("params_dir", help="a cell folder written by table1.py --save-params")
    ap.add_argument("--run", type=int, default=0, help="run index in the cell (dataset-major)")
    ap.add_argument("--lair", default=str(LAIR))
    ap.add_argument("--out", default=None, help="output path without extension (default: PARAMS_DIR/traps_runR)")
    args = ap.parse_args(argv)
    config, model, params, runs, meta = load_cell(args.params_dir, args.lair)
    n_runs = int(np.asarray(runs.demos).shape[0])
    if not 0 <= args.run < n_runs:
        raise SystemExit(f"--run {args.run}: the cell has runs 0..{n_runs - 1}")
    meta["params_dir"] = str(args.params_dir)
    report, arrays = analyse(config, model, params, runs, args.run, meta)
    out = Path(args.out) if args.out else Path(args.params_dir) / f"traps_run{args.run}"
    figure(config, model, arrays, report, out)
    jsonio.write(out.with_suffix(".json"), report, indent=2)
    print(jsonio.dumps({k: v for k, v in report.items() if k != "goals"}, indent=2))
    return report


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
