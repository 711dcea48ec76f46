"""What reduced-precision training matmuls cost in accuracy: the same runs (method, data, preset, seeds) at
several ``Config.matmul_precision`` settings, their metrics side by side.

On a GPU compare ``default`` (TF32 on an H100), ``float32`` and ``bfloat16``; on a CPU, whose backend
ignores the precision request, ``bfloat16_emulated`` rounds every training matmul's operands to bfloat16 as
the GPU's bf16 matrix units do (:mod:`mamp_jax.emulate`), so the accuracy side of issue #8's bf16 headline
can be measured without a GPU (its speed cannot: emulation is slower). ``bf16_layers`` trains with
``Config.activation_dtype="bfloat16"`` (bfloat16 layers, real on a CPU too), ``bf16_layers:F`` the same for
the first share ``F`` of the iterations and float32 after (``activation_dtype_until=F``); ``bf16_hidden``
(and ``bf16_hidden:F``) with ``"bfloat16_hidden"``, every network's last layer at float32; ``fp16_layers``
and ``fp16_hidden`` the same in float16 (with its dynamic loss scale). ``bf16_stored``
trains with ``Config.remat="bfloat16"``: float32 layers whose activations are stored in bfloat16 for the
backward pass (the loss exact, the gradient rounded).

Usage::

    python experiments/precision_accuracy.py --precisions default,bfloat16_emulated --seeds 3 \\
        --method multi_condor --data synthetic:two_goals --preset quick --out experiments/results/precision_cpu

Each precision trains ``--seeds`` models in one call (``mamp train``'s run folders, with their plots, kept
under ``RUNS/NAME/PRECISION/``, ``RUNS`` from ``--runs``, default ``runs/precision``, ``NAME`` the name of
``--out``). Writes ``OUT.json`` (per-seed values), ``OUT.md`` (means and standard deviations, and the
largest per-seed change against the first precision) and ``OUT.png`` (per-seed RMSE, % spurious and goal
distance for each precision).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from mamp_jax import jsonio
from mamp_jax.checkpoint import atomic_write
from mamp_jax.config import MATMUL_ALGORITHMS, parse_overrides, preset
from mamp_jax.plot import save_figure

# --precisions entries for Config.activation_dtype (each also as NAME:F, bf16 for the first share F).
LAYER_VARIANTS = {"bf16_layers": "bfloat16", "bf16_hidden": "bfloat16_hidden", "fp16_layers": "float16",
                  "fp16_hidden": "float16_hidden"}
# --precisions entries for other config fields (no NAME:F form).
OTHER_VARIANTS = {"bf16_stored": {"remat": "bfloat16"}}
METRICS = ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance", "own_goal_pct")
PLOTTED = ("rmse", "spurious_pct", "goal_distance")


def variant_overrides(name: str) -> dict:
    """The config fields of a ``--precisions`` entry: a matmul precision, or a :data:`LAYER_VARIANTS` name
    (``NAME`` or ``NAME:F``)."""
    if name in MATMUL_ALGORITHMS:
        return {"matmul_precision": name}
    if name in OTHER_VARIANTS:
        return dict(OTHER_VARIANTS[name])
    head, _, until = name.partition(":")
    if head not in LAYER_VARIANTS:
        raise ValueError(name)
    return {"activation_dtype": LAYER_VARIANTS[head], **({"activation_dtype_until": float(until)} if until else {})}


def _valid(name: str) -> bool:
    try:
        fields = variant_overrides(name)
    except ValueError:
        return False
    return 0.0 <= fields.get("activation_dtype_until", 1.0) <= 1.0


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--precisions", default="default,bfloat16_emulated",
                    help=f"comma-separated, the first is the reference (valid: {', '.join(MATMUL_ALGORITHMS)}, "
                         f"{', '.join(LAYER_VARIANTS)}, and those as NAME:F with F in [0, 1], "
                         f"{', '.join(OTHER_VARIANTS)})")
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--data", default="synthetic:two_goals")
    ap.add_argument("--goals", type=int, default=None)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    ap.add_argument("--out", default="experiments/results/precision_accuracy")
    ap.add_argument("--runs", default="runs/precision", help="where the run folders go")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    args.precisions = [p for p in args.precisions.split(",") if p]
    unknown = [p for p in args.precisions if not _valid(p)]
    if unknown or len(args.precisions) < 2:
        ap.error(f"--precisions {','.join(args.precisions)}: need two or more of {', '.join(MATMUL_ALGORITHMS)}, "
                 f"{', '.join(LAYER_VARIANTS)}, or those as NAME:F, or {', '.join(OTHER_VARIANTS)}")
    if args.seeds < 1:
        ap.error(f"--seeds {args.seeds}: must be >= 1")
    return args


def base_config(args):
    overrides = parse_overrides(args.set)
    for key in ("matmul_precision", "activation_dtype", "activation_dtype_until", "remat"):
        if key in overrides:
            raise SystemExit(f"--set {key}: the precisions come from --precisions")
    if args.goals is not None:
        overrides["n_goals"] = args.goals
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    return preset(args.preset, args.method).replace(**overrides)


def markdown(table: dict) -> str:
    s = table["summary"]
    ref = s["precisions"][0]
    lines = [f"# Training matmul precision against accuracy: `{s['method']}` on `{s['data']}`", "",
             f"Preset `{s['preset']}`, {s['iterations']} iterations, {s['seeds']} seeds per precision (one vmapped "
             f"call each), trained on {s['device']}, {s['date']}. Grid {s['grid']}x{s['grid']}, {s['grid_steps']} "
             f"steps, threshold {s['threshold']}. Means ± std over seeds; 'max |change|': the largest per-seed "
             f"difference from `{ref}` (same seed, same data). `bfloat16_emulated`: every training matmul's "
             "operands rounded to bfloat16, float32 accumulation (`mamp_jax.emulate`), as on a GPU's bf16 "
             "matrix units; `bf16_layers`: bfloat16 layers (`activation_dtype`), `bf16_layers:F` for the first "
             "share F of the iterations, float32 after; `bf16_hidden`: the same with every network's last layer "
             "at float32; `fp16_layers`, `fp16_hidden`: the same in float16, with a dynamic loss scale; "
             "`bf16_stored`: float32 layers, activations stored in bfloat16 for the backward pass "
             "(`remat=bfloat16`); evaluation runs in float32 for every row.", "",
             "| precision | " + " | ".join(METRICS) + " | train s |", "|---|" + "---:|" * (len(METRICS) + 1)]
    for p, row in table["rows"].items():
        cells = [f"{np.mean(row[k]):.3f} ± {np.std(row[k]):.3f}" for k in METRICS]
        lines.append(f"| `{p}` | " + " | ".join(cells) + f" | {row['train_seconds']:.0f} |")
    lines += ["", f"Largest per-seed change against `{ref}`:", "", "| precision | " + " | ".join(METRICS) + " |",
              "|---|" + "---:|" * len(METRICS)]
    for p in s["precisions"][1:]:
        lines.append(f"| `{p}` | " + " | ".join(f"{table['max_change'][p][k]:.3f}" for k in METRICS) + " |")
    return "\n".join(lines + [""])


def figure(path: Path, table: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    precisions = list(table["rows"])
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4.2 * len(PLOTTED), 3.4))
    for ax, key in zip(axes, PLOTTED):
        for i, p in enumerate(precisions):
            values = table["rows"][p][key]
            ax.scatter(np.full(len(values), i) + np.linspace(-0.12, 0.12, len(values)), values, s=30, zorder=3)
            ax.hlines(np.mean(values), i - 0.25, i + 0.25, color="k", lw=1.5)
        ax.set_xticks(range(len(precisions)), precisions, rotation=15)
        ax.set_title(key)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{table['summary']['method']} on {table['summary']['data']}: per-seed values (bar: mean)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def main(argv=None) -> dict:
    args = parse_args(argv)
    from mamp_jax.device import device_description
    from mamp_jax.pipeline import train_job

    config = base_config(args)
    out = Path(args.out)
    table = {"summary": {"method": args.method, "data": args.data, "preset": args.preset,
                         "iterations": config.iterations, "seeds": args.seeds, "precisions": args.precisions,
                         "grid": config.grid, "grid_steps": config.grid_steps,
                         "threshold": config.threshold or f"{config.threshold_pct:g} % of the workspace diagonal",
                         "device": device_description(), "python": platform.python_version(),
                         "date": time.strftime("%Y-%m-%d")}, "rows": {}, "max_change": {}}
    for precision in args.precisions:
        run_dir = Path(args.runs) / out.name / precision.replace(":", "_until")
        metrics = train_job(config.replace(**variant_overrides(precision)), args.data, run_dir, n_seeds=args.seeds,
                            progress=not args.no_progress)
        row = {k: list(metrics[k]["per_seed"]) for k in METRICS}
        row.update(train_seconds=metrics["run"]["train_seconds"], run_dir=str(run_dir))
        table["rows"][precision] = row
        print(f"{precision}: " + ", ".join(f"{k} {np.mean(row[k]):.3f}" for k in METRICS), flush=True)
    ref = table["rows"][args.precisions[0]]
    for p in args.precisions[1:]:
        table["max_change"][p] = {k: float(np.max(np.abs(np.subtract(table["rows"][p][k], ref[k]))))
                                  for k in METRICS}
    jsonio.write(out.with_suffix(".json"), table, indent=2)
    atomic_write(out.with_suffix(".md"), markdown(table))
    figure(out.with_suffix(".png"), table)
    return table


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
