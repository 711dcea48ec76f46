"""The thesis' Table 2: orientation-mapping losses of the continuous case, on the star; and its figures.

Every variant trains ``--seeds`` models as one vmapped program on the same contour. Reported (mean ±
std over seeds): the latent orientation error (mean wrapped angle per contour point, radians, and its
sum over the contour points, the thesis' convention), the Chamfer distance between the contour and
the grid end points (the thesis' squared form in px^2, the plain form as a fraction of the shape's
size, after ``--grid-steps`` and at convergence), how much of the contour the ends cover and the
longest arc they leave bare, the drift along the contour, and % spurious (grid ends farther than
``--threshold`` px from the contour). A row with the learned (not anchored) step shows what anchoring
the contour changes. ``--shapes`` adds a table of the default variant on several contours (spurious
threshold ``--shape-threshold-pct`` % of each contour's size).

Usage::

    python experiments/table2.py [--preset contour] [--seeds 5] [--shape image:builtin/star]
                                 [--shapes image:builtin/star,shape:ellipse,image:builtin/lshape]
                                 [--figures shapes,negatives,dynamics]

Writes ``experiments/results/table2.{md,json}`` and ``table2_variants.png`` (one field per variant);
with ``--figures``: ``table2_shapes.png`` (the best variant on shapes from simple to complex),
``table2_negatives.png`` (the ablation without hard negatives, with and without the orientation loss,
like the thesis' Fig. 30) and ``table2_dynamics.png`` (remaining latent components to 0 or to the mean
latent goal, Fig. 29).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

from mamp_jax import jsonio
from mamp_jax.checkpoint import atomic_write
from mamp_jax.config import PRESETS, parse_overrides, preset
from mamp_jax.data.contour import contour_data_units
from mamp_jax.device import device_description
from mamp_jax.methods import build_model
from mamp_jax.methods.continuous_evaluation import evaluate_contour, summarize_contour
from mamp_jax.plot import _plt, contour_panel, save_figure
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import first_run
from mamp_jax.run_plots import field_on_grid
from mamp_jax.training import fit, seed_keys

RESULTS = Path(__file__).with_name("results")
VARIANTS = ["none", "contrastive_theta", "contrastive_z", "mse_theta", "mse_z"]
LABELS = {"none": "without orientation mapping", "contrastive_theta": "contrastive on theta",
          "contrastive_z": "contrastive on z(theta)", "mse_theta": "MSE on theta", "mse_z": "MSE on z(theta)",
          "mse_z_symmetric_norm": "MSE on z(theta), eq. 13 norm (negatives off the circle either way)",
          "mse_z_learned_step": "MSE on z(theta), learned step (contour not anchored)"}
SHAPES = ["shape:circle", "image:builtin/heart", "image:builtin/star", "image:builtin/hand"]
METRICS = ("orientation_error", "orientation_error_sum", "chamfer", "chamfer_mean", "chamfer_fraction",
           "chamfer_converged_fraction", "coverage_pct", "largest_gap", "tangential_drift", "spurious_pct",
           "still_moving_pct", "converged_unstable_pct", "goal_distance", "latent_radius")
# The contour preset: CONDOR's networks; every variant and seed of the table has to fit the GPU budget.
PRESETS.setdefault("contour", PRESETS["condor"].replace(iterations=10_000, select_every=1000, threshold=5.0,
                                                        grid_steps=500))


def contour_size(prepared) -> float:
    """The contour's bounding-box diagonal (data units)."""
    return float(np.linalg.norm(np.ptp(contour_data_units(prepared.contour), axis=0)))


def train_variant(spec: str, config, n_seeds: int, seed: int, desc: str, threshold_pct: float | None = None):
    """Trains ``n_seeds`` models of ``config`` on contour ``spec`` and evaluates them; the spurious threshold
    is ``config.threshold``, or ``threshold_pct`` % of the contour's size when given."""
    prepared = prepare_spec(spec, config)
    if threshold_pct is not None:
        config = config.replace(threshold=threshold_pct / 100.0 * contour_size(prepared))
    result = fit(config, prepared.dataset, seed_keys(seed, n_seeds), desc=desc)
    model = build_model(config, 2)
    start = time.perf_counter()
    ev = jax.block_until_ready(evaluate_contour(model, result.params, prepared.contour.theta, grid=config.grid,
                                                grid_steps=config.grid_steps, threshold=config.threshold,
                                                grid_batch=config.grid_batch))
    return prepared, model, result, ev, time.perf_counter() - start


def panel(ax, prepared, model, params, ev, title: str, legend: bool = False):
    """The field of the first run with the grid's ends where they stop."""
    p = first_run(params)
    ev = jax.device_get(first_run(ev))
    s = p.stats
    bounds = (np.asarray(s.x_min), np.asarray(s.x_max))
    xs, ys, vel = field_on_grid(model, p, bounds, n=40)
    from mamp_jax.data.types import denormalize

    contour_panel(ax, xs, ys, vel, np.asarray(denormalize(s.goals, s.x_min, s.x_max)), bounds, title,
                  ends=np.asarray(ev.converged_ends), spurious=np.asarray(ev.converged_spurious),
                  theta=np.asarray(prepared.contour.theta), legend=legend)


def figure(path: Path, panels: list, ncols: int | None = None):
    plt = _plt()
    ncols = ncols or len(panels)
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.3 * ncols, 3.4 * nrows), squeeze=False)
    for i, (ax, args) in enumerate(zip(axes.flat, panels)):
        panel(ax, *args, legend=i == 0)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def fmt(cell: dict, digits: int = 2) -> str:
    return f"{cell['mean']:.{digits}f} ± {cell['std']:.{digits}f}"


def permille(cell: dict) -> str:
    return fmt({"mean": 1000 * cell["mean"], "std": 1000 * cell["std"]}, 3)


COLUMNS = ("| {first} | orientation error (rad) | orientation error (sum) | Chamfer (sq.) | Chamfer ‰ of size | "
           "Chamfer ‰ of size, converged | coverage % | largest gap % | drift along | % spurious | "
           "% spurious, converged | at a saddle % | still moving % | latent radius | train s |")


def row_cells(row: dict) -> str:
    return (f"{fmt(row['orientation_error'], 3)} | {fmt(row['orientation_error_sum'], 1)} | {fmt(row['chamfer'])} | "
            f"{permille(row['chamfer_fraction'])} | {permille(row['chamfer_converged_fraction'])} | "
            f"{fmt(row['coverage_pct'], 1)} | {100 * row['largest_gap']['mean']:.1f} | "
            f"{fmt(row['tangential_drift'], 4)} | {fmt(row['spurious_pct'])} | {fmt(row['converged_spurious_pct'])} | "
            f"{fmt(row['converged_unstable_pct'])} | {fmt(row['still_moving_pct'], 1)} | "
            f"{fmt(row['latent_radius'], 3)} | {row['train_seconds']:.0f} |")


def markdown(table: dict) -> str:
    s = table["summary"]
    lines = ["# Table 2: orientation-mapping losses (continuous case)", "",
             f"Contour `{s['shape']}` ({s['contour_points']} points, size {s['contour_size']:.0f} data units: the "
             f"bounding-box diagonal), preset `{s['preset']}` ({s['iterations']} iterations), {s['seeds']} seeds, "
             f"trained on {s['device']}. Grid {s['grid']}x{s['grid']} over the workspace, {s['grid_steps']} Euler "
             f"steps; spurious = grid end farther than {s['threshold']} data units from the contour. Orientation "
             "error: wrapped |atan2(psi(x)[1], psi(x)[0]) - theta| per contour point, mean (rad) and sum over the "
             "points (the thesis' convention). Chamfer: the thesis' squared form (data units^2, ends to the contour's "
             "samples) and the plain form (ends to the contour's polyline) in ‰ of the size, after "
             f"{s['grid_steps']} steps and at convergence (each end rolled on until it moves "
             f"less than threshold / 1000 per step, at most {s['converge_steps']} steps; 'still moving': ends that "
             "had not stopped by then). Coverage: the share of the contour within "
             f"{100 * s['coverage_fraction']:g} % of its size of a converged end; largest gap: the longest arc no end "
             "covers, % of the contour's length; '% spurious, converged': ends farther than the threshold from the "
             "contour once they stop, of which 'at a saddle': stopped where the step map repels along some "
             "direction (a saddle or source, which the ends leave only slowly); drift along: the step's speed along "
             "the contour at its segments' middles over the grid starts' mean speed. Norm loss: signed (outside "
             "negatives beyond the circle, inside ones within) unless the row says eq. 13; the contour anchored "
             "(every point an equilibrium of the step) unless the row says learned step. "
             f"Overrides: {s['overrides'] or 'none'}. {s['date']}.",
             "", COLUMNS.format(first="orientation loss"), "|---" + "|---:" * 14 + "|"]
    for variant, row in table["rows"].items():
        lines.append(f"| {LABELS.get(variant, variant)} | {row_cells(row)}")
    if table.get("shapes"):
        lines += ["", f"## Shapes: MSE on z(theta), spurious threshold {s['shape_threshold_pct']:g} % of each "
                  "contour's size", "", COLUMNS.format(first="contour (size, threshold)"), "|---" + "|---:" * 14 + "|"]
        for spec, row in table["shapes"].items():
            lines.append(f"| `{spec}` ({row['contour_size']:.0f}, {row['threshold']:.2f}) | {row_cells(row)}")
    lines.append("")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="contour")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shape", default="image:builtin/star")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--threshold", type=float, default=5.0, help="spurious threshold, data units (px for images)")
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--grid-steps", type=int, default=500)
    ap.add_argument("--no-symmetric-row", action="store_true",
                    help="skip the row of the best variant with the thesis' symmetric norm (eq. 13)")
    ap.add_argument("--no-learned-row", action="store_true",
                    help="skip the row of the best variant with the learned (not anchored) step")
    ap.add_argument("--shapes", default="", help="contours for the shapes table (comma-separated specs)")
    ap.add_argument("--shape-threshold-pct", type=float, default=1.0,
                    help="the shapes table's spurious threshold, %% of each contour's size")
    ap.add_argument("--figures", default="", help="extra figures: shapes, negatives, dynamics (comma-separated)")
    ap.add_argument("--out", default=str(RESULTS / "table2"), help="output path without extension")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    args = ap.parse_args()
    overrides = parse_overrides(args.set)
    if args.iterations:
        overrides["iterations"] = args.iterations
    base = preset(args.preset, "continuous").replace(threshold=args.threshold, grid=args.grid,
                                                     grid_steps=args.grid_steps, **overrides)
    out = Path(args.out)
    table = {"summary": {"device": device_description(), "preset": args.preset, "iterations": base.iterations,
                         "seeds": args.seeds, "shape": args.shape, "grid": base.grid, "grid_steps": base.grid_steps,
                         "threshold": base.threshold, "contour_points": base.contour_points, "overrides": args.set,
                         "converge_steps": base.converge_steps, "coverage_fraction": base.coverage_fraction,
                         "shape_threshold_pct": args.shape_threshold_pct,
                         "date": time.strftime("%Y-%m-%d")}, "rows": {}}
    panels = []
    for variant in [v for v in args.variants.split(",") if v]:
        config = base.replace(orientation_loss=variant)
        prepared, model, result, ev, eval_s = train_variant(args.shape, config, args.seeds, args.seed,
                                                            f"{variant} x{args.seeds}")
        row = summarize_contour(ev)
        table["summary"]["contour_size"] = row.pop("contour_size")
        row.update(train_seconds=result.seconds, eval_seconds=eval_s)
        table["rows"][variant] = row
        panels.append((prepared, model, result.params, ev, LABELS[variant]))
        print(f"{variant}: " + ", ".join(f"{k} {row[k]['mean']:.4g}" for k in METRICS), flush=True)
        jsonio.write(out.with_suffix(".json"), table, indent=2)
    extra = []
    if not args.no_symmetric_row:  # the thesis' eq. 13 (negatives off the circle either way), best variant
        extra.append(("mse_z_symmetric_norm", base.replace(orientation_loss="mse_z", norm_sides="symmetric")))
    if not args.no_learned_row:  # the step as decoded: the contour is no set of equilibria by construction
        extra.append(("mse_z_learned_step", base.replace(orientation_loss="mse_z", goal_equilibria="learned")))
    for name, config in extra:
        prepared, model, result, ev, eval_s = train_variant(args.shape, config, args.seeds, args.seed,
                                                            f"{name} x{args.seeds}")
        row = summarize_contour(ev)
        row.pop("contour_size")
        row.update(train_seconds=result.seconds, eval_seconds=eval_s)
        table["rows"][name] = row
        panels.append((prepared, model, result.params, ev, LABELS[name]))
        print(f"{name}: " + ", ".join(f"{k} {row[k]['mean']:.4g}" for k in METRICS), flush=True)
        jsonio.write(out.with_suffix(".json"), table, indent=2)
    best = base.replace(orientation_loss="mse_z")
    for spec in [v for v in args.shapes.split(",") if v]:
        prepared, model, result, ev, eval_s = train_variant(spec, best, args.seeds, args.seed, f"{spec} x{args.seeds}",
                                                            threshold_pct=args.shape_threshold_pct)
        row = summarize_contour(ev)
        row.update(train_seconds=result.seconds, eval_seconds=eval_s,
                   threshold=args.shape_threshold_pct / 100.0 * contour_size(prepared))
        table.setdefault("shapes", {})[spec] = row
        print(f"{spec}: " + ", ".join(f"{k} {row[k]['mean']:.4g}" for k in METRICS), flush=True)
        jsonio.write(out.with_suffix(".json"), table, indent=2)
    atomic_write(out.with_suffix(".md"), markdown(table))
    figure(out.with_name(out.name + "_variants.png"), panels, ncols=3)
    figures = {f for f in args.figures.split(",") if f}
    if "shapes" in figures:
        runs = []
        for spec in SHAPES:
            prepared, model, result, ev, _ = train_variant(spec, best, 1, args.seed, spec)
            runs.append((prepared, model, result.params, ev, _titled(prepared.name, ev, table, "shapes")))
        figure(out.with_name(out.name + "_shapes.png"), runs)
    if "negatives" in figures:
        runs = []
        for label, config in [("no hard negatives, no orientation loss",
                               best.replace(hard_negatives=False, orientation_loss="none")),
                              ("no hard negatives, MSE on z(theta)", best.replace(hard_negatives=False)),
                              ("hard negatives, MSE on z(theta)", best)]:
            prepared, model, result, ev, _ = train_variant(args.shape, config, 1, args.seed, label)
            runs.append((prepared, model, result.params, ev, _titled(label, ev, table, "negatives")))
        figure(out.with_name(out.name + "_negatives.png"), runs)
    if "dynamics" in figures:
        runs = []
        for label, config in [("rest to 0: only the contour attracts", best),
                              ("rest to the mean latent goal", best.replace(latent_dynamics="circle_mean"))]:
            prepared, model, result, ev, _ = train_variant(args.shape, config, 1, args.seed, label)
            runs.append((prepared, model, result.params, ev, _titled(label, ev, table, "dynamics")))
        figure(out.with_name(out.name + "_dynamics.png"), runs)
    jsonio.write(out.with_suffix(".json"), table, indent=2)
    print(markdown(table))


def _titled(label: str, ev, table: dict, group: str) -> str:
    """``label`` with the run's % spurious, coverage and Chamfer fraction at convergence; also recorded in the
    table's JSON."""
    row = {k: v["mean"] for k, v in summarize_contour(ev).items() if isinstance(v, dict)}
    table.setdefault("figures", {}).setdefault(group, {})[label] = row
    return (f"{label}\n{row['spurious_pct']:.1f} % spurious, {row['coverage_pct']:.0f} % covered, "
            f"Chamfer/size {row['chamfer_converged_fraction']:.3f}")


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
