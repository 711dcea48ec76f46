"""CONDOR on all 30 LASA shapes, trained together as one vmapped program (one model per shape).

Every LASA shape has 7 demonstrations of 1000 points, so the preprocessed datasets stack into one
batch and ``jax.vmap`` trains all the models at once, like seeds.

Usage::

    python experiments/lasa_condor.py [--preset condor] [--iterations N] [--shapes A,B,...]

Writes ``experiments/results/lasa_condor.{md,json}`` (RMSE, DTWD, FD in mm, % spurious on a
100 x 100 grid after 2000 steps with a 2 mm threshold, mean goal distance) and the figure
``experiments/results/lasa_condor.png`` (learned field and spurious grid starts of every shape).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

from mamp_jax import jsonio
from mamp_jax.checkpoint import atomic_write, save_params
from mamp_jax.config import parse_overrides, preset
from mamp_jax.data import LASA_NAMES
from mamp_jax.device import device_description
from mamp_jax.evaluate import evaluate
from mamp_jax.model import goals_data_units, make_model
from mamp_jax.plot import save_figure
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import first_run
from mamp_jax.run_plots import field_on_grid
from mamp_jax.training import fit, seed_keys

RESULTS = Path(__file__).with_name("results")


def stack(trees):
    return jax.tree.map(lambda *xs: np.stack(xs), *trees)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="condor")
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--shapes", default="all", help="comma-separated LASA names, or 'all'")
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--grid-steps", type=int, default=2000)
    ap.add_argument("--threshold", type=float, default=2.0, help="spurious threshold in mm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=1, help="models per shape (seeds), all trained in the same call")
    ap.add_argument("--out", default=str(RESULTS / "lasa_condor"), help="output path without extension")
    ap.add_argument("--save-params", action="store_true", help="also write the stacked params (.msgpack)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="combine the tables of runs over disjoint --shapes subsets into one (no training)")
    args = ap.parse_args()
    if args.merge:
        return merge(args.merge, Path(args.out))

    config = preset(args.preset).replace(grid=args.grid, grid_steps=args.grid_steps, threshold=args.threshold,
                                         **parse_overrides(args.set))
    if args.iterations:
        config = config.replace(iterations=args.iterations)
    names = list(LASA_NAMES) if args.shapes == "all" else args.shapes.split(",")
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: must be >= 1")
    prepared = [prepare_spec(f"lasa:{n}", config) for n in names]
    # Run i trains shape i // seeds: the shapes' datasets repeated once per seed, stacked on one run axis.
    per_run = [p for p in prepared for _ in range(args.seeds)]
    data = stack([p.dataset for p in per_run])
    demos = np.stack([p.demos for p in per_run])
    lengths = np.stack([p.lengths for p in per_run])

    n_runs = len(per_run)
    result = fit(config, data, seed_keys(args.seed, n_runs), data_axis=0, desc=f"CONDOR x{n_runs} LASA")
    model = make_model(config, 2)
    start = time.perf_counter()
    ev = jax.block_until_ready(evaluate(model, result.params, demos, lengths, grid=config.grid,
                                        grid_steps=config.grid_steps, threshold=config.threshold,
                                        grid_batch=config.grid_batch, run_axes=1, demos_batched=True))
    eval_seconds = time.perf_counter() - start

    rows = []
    for i, name in enumerate(names):
        runs = slice(i * args.seeds, (i + 1) * args.seeds)  # this shape's seeds; the row is their mean
        rows.append({
            "shape": name, "selected_iteration": int(np.median(result.selected_step[runs])),
            "rmse": float(np.mean(ev.rmse[runs])), "dtwd": float(np.mean(ev.dtw[runs])),
            "frechet": float(np.mean(ev.frechet[runs])),
            "spurious_pct": float(np.mean(ev.grid.spurious_pct[runs])),
            "goal_distance": float(np.mean(ev.grid.mean_goal_distance[runs])),
            "runs_with_spurious": int(np.sum(np.asarray(ev.grid.spurious_pct[runs]) > 0)),
        })
    summary = summarize_rows(rows, {
        "device": device_description(), "preset": args.preset, "iterations": config.iterations,
        "seeds_per_shape": args.seeds, "models": n_runs,
        "models_per_hour": n_runs * 3600 / (result.seconds + eval_seconds),
        "train_seconds": result.seconds, "eval_seconds": eval_seconds, "grid": config.grid,
        "select_every": config.select_every, "overrides": args.set,
        **({} if result.skipped_steps is None else {"skipped_steps": int(np.sum(result.skipped_steps)),
                                                    "max_skipped_steps_per_model": int(np.max(result.skipped_steps))}),
        "grid_steps": config.grid_steps, "threshold_mm": config.threshold,
        "date": time.strftime("%Y-%m-%d"),
    })
    out = Path(args.out)
    jsonio.write(out.with_suffix(".json"), {"summary": summary, "shapes": rows}, indent=2)
    atomic_write(out.with_suffix(".md"), markdown(rows, summary))
    figure(out.with_suffix(".png"), names, model, result.params, prepared, ev, stride=args.seeds)
    if args.save_params:
        save_params(out.with_suffix(".msgpack"), result.params)
    print(markdown(rows, summary))


def summarize_rows(rows, base: dict) -> dict:
    """Summary of table ``rows``: means over shapes and the count of shapes with no spurious start."""
    return {**base, "shapes": len(rows), "shapes_with_zero_spurious": sum(r["spurious_pct"] == 0.0 for r in rows),
            **{k: float(np.mean([jsonio.number(r[k]) for r in rows]))
               for k in ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")}}


def merge(paths, out: Path):
    """Writes one table from several runs over disjoint shape subsets (same preset and settings)."""
    parts = [jsonio.loads(Path(p).read_text()) for p in paths]
    rows = [r for part in parts for r in part["shapes"]]
    names = [r["shape"] for r in rows]
    if len(set(names)) != len(names):
        repeated = sorted({n for n in names if names.count(n) > 1})
        raise SystemExit(f"--merge: shapes appear in more than one file: {repeated}")
    rows.sort(key=lambda r: LASA_NAMES.index(r["shape"]) if r["shape"] in LASA_NAMES else len(LASA_NAMES))
    base = dict(parts[0]["summary"])
    base["train_seconds"] = sum(p["summary"]["train_seconds"] for p in parts)
    base["eval_seconds"] = sum(p["summary"]["eval_seconds"] for p in parts)
    base["calls"] = len(parts)
    base["date"] = ", ".join(sorted({p["summary"]["date"] for p in parts}))
    summary = summarize_rows(rows, base)
    jsonio.write(out.with_suffix(".json"), {"summary": summary, "shapes": rows, "merged_from": paths},
                                                      indent=2)
    atomic_write(out.with_suffix(".md"), markdown(rows, summary))
    print(markdown(rows, summary))


def markdown(rows, summary) -> str:
    calls = summary.get("calls", 1)
    together = "all shapes together" if calls == 1 else f"in {calls} runs, the shapes of each run together"
    k = summary.get("seeds_per_shape", 1)
    seeds = "one model" if k == 1 else f"{k} seeds (models)"
    rate = f": **{summary['models_per_hour']:.0f} models per hour**" if "models_per_hour" in summary else ""
    lines = [
        "# CONDOR on LASA (all shapes, one vmapped training)",
        "",
        f"Preset `{summary['preset']}`, {summary['iterations']} iterations, {seeds} per shape "
        f"({summary.get('models', summary['shapes'])} models), trained in "
        f"{summary['train_seconds']:.0f} s on {summary['device']} ({together}); evaluation "
        f"{summary['eval_seconds']:.1f} s{rate}. Reproductions from the 7 demo starts; grid of "
        f"{summary['grid']}x{summary['grid']} starts, {summary['grid_steps']} Euler steps, spurious if "
        f"farther than {summary['threshold_mm']} mm from the goal. Distances in mm. Checkpoint selection every "
        f"{summary['select_every']} iterations (0: last iterate); overrides: {summary['overrides'] or 'none'}."
        + (f" float16 loss scale: {summary['skipped_steps']} steps skipped for an overflow in all (at most "
           f"{summary['max_skipped_steps_per_model']} in one model)." if "skipped_steps" in summary else ""),
        "",
        "| shape | RMSE | DTWD | FD | % spurious | goal dist. | selected it. |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['shape']} | {r['rmse']:.2f} | {r['dtwd']:.1f} | {r['frechet']:.2f} | "
                     f"{r['spurious_pct']:.2f} | {r['goal_distance']:.3f} | {r['selected_iteration']} |")
    lines.append(f"| **mean** | {summary['rmse']:.2f} | {summary['dtwd']:.1f} | {summary['frechet']:.2f} | "
                 f"{summary['spurious_pct']:.2f} | {summary['goal_distance']:.3f} | |")
    lines += ["", f"Shapes with 0 % spurious: **{summary['shapes_with_zero_spurious']} / {summary['shapes']}**.",
              f"Date: {summary['date']}.", ""]
    return "\n".join(lines)


def figure(path, names, model, params, prepared, ev, stride: int = 1):
    """Each shape's first seed (run ``i * stride``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 6
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.8 * rows), squeeze=False)
    for i, name in enumerate(names):
        ax = axes[i // cols, i % cols]
        run = i * stride
        p = first_run(params, run)
        bounds = (np.asarray(p.stats.x_min), np.asarray(p.stats.x_max))
        xs, ys, vel = field_on_grid(model, p, bounds, n=40)
        ax.streamplot(xs, ys, vel[..., 0], vel[..., 1], color="0.6", density=0.8, linewidth=0.5, arrowsize=0.5)
        demos, lengths = prepared[i].demos, prepared[i].lengths
        for d, n in zip(demos, lengths):
            ax.plot(d[:n, 0], d[:n, 1], "k", lw=0.8)
        reps = np.asarray(ev.reproductions[run])
        for r in reps:
            ax.plot(r[:, 0], r[:, 1], "tab:blue", lw=0.8)
        spurious = np.asarray(ev.grid.spurious[run])
        starts = np.asarray(ev.grid.starts[run])
        if spurious.any():
            ax.scatter(starts[spurious, 0], starts[spurious, 1], c="red", s=4)
        g = np.asarray(goals_data_units(p.stats))
        ax.plot(g[:, 0], g[:, 1], "*", color="gold", mec="k", ms=10)
        ax.set_title(f"{name} ({float(ev.grid.spurious_pct[run]):.1f}% sp.)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlim(bounds[0][0], bounds[1][0])
        ax.set_ylim(bounds[0][1], bounds[1][1])
    for j in range(len(names), rows * cols):
        axes[j // cols, j % cols].axis("off")
    fig.suptitle("CONDOR (JAX) on LASA: field (grey), demos (black), reproductions (blue), spurious starts (red)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
