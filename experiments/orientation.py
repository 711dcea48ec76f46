"""PUMA with orientation (issue #6): goal selection (a)/(b)/(c) x Euclidean vs spherical distances x with and
without the boundary loss, on position + quaternion (R^3 x S^3) demonstrations with 2 goal poses.

Every configuration trains ``--seeds`` models as one vmapped program and is evaluated from ``eval_starts``
random start poses (uniform in the workspace box, uniform rotations): a start converged when it ends within
``threshold`` mm and ``angle_threshold`` degrees of a goal pose. Datasets: ``two_poses`` (paths from random
starts) and ``two_poses_close`` (each goal's demonstrations start next to the other goal, so the paths to the
two goals pass close to each other: the case selection (c) is for).

Usage::

    python experiments/orientation.py [--preset orientation] [--seeds 5] [--datasets two_poses_close,two_poses]
                                      [--selections task,latent,demo] [--metrics euclidean,spherical]
                                      [--boundary 0,1]

Writes ``experiments/results/orientation.{md,json}`` after every configuration (atomically; an interrupted
run keeps the rows it finished), ``orientation_converged.png`` (converged % per configuration) and
``orientation_paths_<dataset>.png`` (paths of the default configuration, first seed).
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

from mamp_jax import jsonio
from mamp_jax.checkpoint import atomic_write
from mamp_jax.config import PRESETS, parse_overrides, preset
from mamp_jax.device import device_description
from mamp_jax.methods import build_model
from mamp_jax.methods.puma_evaluation import evaluate_pose, summarize_pose
from mamp_jax.plot import _plt, save_figure
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_plots import pose_paths_figure
from mamp_jax.training import fit_method, seed_keys

RESULTS = Path(__file__).with_name("results")
SELECTION_NAMES = {"task": "(a) nearest goal", "latent": "(b) nearest latent goal", "demo": "(c) nearest demo point"}
COLUMNS = ("converged_pct", "reached_own_end_pct", "position_error_median", "angle_error_median_deg", "rmse",
           "dtwd", "frechet", "orientation_rmse_deg", "orientation_dtwd_deg", "orientation_frechet_deg")
HEADERS = ("% converged", "% demo ends reached", "pos. err. (mm, median)", "angle err. (deg, median)", "RMSE (mm)",
           "DTWD (mm)", "FD (mm)", "orient. RMSE (deg)", "orient. DTWD (deg)", "orient. FD (deg)")

# The experiment's size: the `quick` networks, a 10-point window, 1000 iterations; evaluation from 10 000
# random start poses, 1 cm and 5 degrees.
PRESETS.setdefault("orientation", PRESETS["quick"].replace(window=10, iterations=1000, batch_size=128, chunk=250,
                                                           select_every=0, threshold=10.0, angle_threshold=5.0,
                                                           grid_steps=600, eval_starts=10_000))


def run_config(dataset: str, selection: str, metric: str, boundary: bool, args, overrides: dict):
    config = preset(args.preset, "multi_puma").replace(space="R3xS3", goal_selection=selection,
                                                       distance_metric=metric,
                                                       boundary_weight=args.boundary_weight if boundary else 0.0,
                                                       **overrides)
    if args.iterations:
        config = config.replace(iterations=args.iterations)
    prepared = prepare_spec(f"poses:{dataset}", config)
    desc = f"{dataset} {selection} {metric} boundary={int(boundary)}"
    result = fit_method(config, prepared.dataset, seed_keys(args.seed, args.seeds), desc=desc)
    model = build_model(config, prepared.dataset.dim)
    start = time.perf_counter()
    evaluation = evaluate_pose(model, result.params, prepared.demos, prepared.lengths, config)
    metrics = summarize_pose(evaluation)
    metrics["train_seconds"] = result.seconds
    metrics["eval_seconds"] = time.perf_counter() - start
    return config, model, prepared, result, evaluation, metrics


def markdown(table: dict) -> str:
    s = table["summary"]
    lines = [
        "# PUMA with orientation: goal selection x distance x boundary loss (R^3 x S^3, 2 goal poses)", "",
        f"Preset `{s['preset']}` ({s['iterations']} iterations), {s['seeds']} seeds per row (one vmapped "
        f"program), trained on {s['device']}. {s['eval_starts']} random start poses per seed (uniform in the "
        f"workspace box, uniform rotations), {s['steps']} steps; converged = within {s['threshold']} mm and "
        f"{s['angle_threshold']} degrees of a goal pose. Mean ± std over seeds; errors of the ends to their "
        f"nearest goal, reproductions against the demonstrations. Overrides: {s['overrides'] or 'none'}. "
        f"{s['date']}.", ""]
    for dataset, rows in table["rows"].items():
        lines += [f"## `{dataset}`", "", "| selection | distance | boundary | " + " | ".join(HEADERS) + " | train s |",
                  "|---|---|---|" + "---:|" * (len(HEADERS) + 1)]
        for row in rows:
            cells = [f"{row[c]['mean']:.2f} ± {row[c]['std']:.2f}" if c in row else "-" for c in COLUMNS]
            lines.append(f"| {SELECTION_NAMES[row['selection']]} | {row['metric']} | "
                         f"{'yes' if row['boundary'] else 'no'} | " + " | ".join(cells) +
                         f" | {row['train_seconds']:.0f} |")
        lines.append("")
    return "\n".join(lines)


def converged_figure(path, table: dict):
    plt = _plt()
    datasets = list(table["rows"])
    fig, axes = plt.subplots(1, len(datasets), figsize=(6 * len(datasets), 4.2), squeeze=False)
    for ax, dataset in zip(axes[0], datasets):
        rows = table["rows"][dataset]
        labels = [f"{r['selection'][0]}/{r['metric'][:3]}/{'B' if r['boundary'] else '-'}" for r in rows]
        means = [r["converged_pct"]["mean"] for r in rows]
        stds = [r["converged_pct"]["std"] for r in rows]
        colors = [{"task": "C3", "latent": "C1", "demo": "C2"}[r["selection"]] for r in rows]
        ax.bar(range(len(rows)), means, yerr=stds, color=colors, capsize=3)
        ax.axhline(99.0, color="k", ls="--", lw=0.8, label="99 %")
        ax.set_xticks(range(len(rows)), labels, rotation=60, fontsize=8)
        ax.set_ylabel("% of random start poses converged")
        ax.set_ylim(0, 102)
        ax.set_title(f"{dataset} (t/l/d = selection a/b/c; euc/sph; B = boundary loss)", fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="orientation")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--datasets", default="two_poses_close,two_poses")
    ap.add_argument("--selections", default="task,latent,demo")
    ap.add_argument("--metrics", default="euclidean,spherical")
    ap.add_argument("--boundary", default="0,1", help="boundary loss off (0) and/or on (1)")
    ap.add_argument("--boundary-weight", type=float, default=1.0)
    ap.add_argument("--out", default=str(RESULTS / "orientation"), help="output path without extension")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    args = ap.parse_args()
    overrides = parse_overrides(args.set)
    out = Path(args.out)
    base = preset(args.preset, "multi_puma").replace(**overrides)
    table = {"summary": {"device": device_description(), "preset": args.preset, "seeds": args.seeds,
                         "iterations": args.iterations or base.iterations, "eval_starts": base.eval_starts,
                         "steps": base.grid_steps, "threshold": base.threshold,
                         "angle_threshold": base.angle_threshold, "overrides": args.set,
                         "date": time.strftime("%Y-%m-%d")},
             "rows": {}}
    for dataset in args.datasets.split(","):
        table["rows"][dataset] = []
        grid = itertools.product(args.selections.split(","), args.metrics.split(","),
                                 [bool(int(b)) for b in args.boundary.split(",")])
        drawn = False
        for selection, metric, boundary in grid:
            config, model, prepared, result, evaluation, metrics = run_config(dataset, selection, metric, boundary,
                                                                                args, overrides)
            row = {"selection": selection, "metric": metric, "boundary": boundary, **metrics}
            table["rows"][dataset].append(row)
            print(f"{dataset} {selection} {metric} boundary={int(boundary)}: " +
                  ", ".join(f"{c} {metrics[c]['mean']:.3g}" for c in COLUMNS[:4]), flush=True)
            jsonio.write(out.with_suffix(".json"), table, indent=2)
            atomic_write(out.with_suffix(".md"), markdown(table))
            if selection == "demo" and not drawn:  # the default selection's paths, first seed
                pose_paths_figure(out.parent / f"{out.name}_paths_{dataset}.png", model, result.params, prepared,
                                  evaluation)
                drawn = True
    converged_figure(out.parent / f"{out.name}_converged.png", table)
    print(markdown(table))


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
