"""Time to accuracy: wall time to train one model per dataset, and the accuracy it reaches, on this machine.

Usage::

    python benchmarks/time_to_accuracy.py [--preset quick] [--method condor] [--data lasa:Angle,lasa:Sine]
        [--seeds 1] [--grid 100] [--steps 2000] [--threshold 2.0] [--set KEY=VALUE ...]

Each dataset is trained by ``mamp train``'s job (:func:`mamp_jax.pipeline.train_job`) into a temporary folder,
one after the other in this process (the compiled programs are reused where shapes repeat). For each it
reports the training wall time (compilation included: ``train_seconds``), the evaluation's time apart, the
RMSE and the % of spurious starts on a ``grid``-per-axis grid of ``steps`` steps at ``threshold`` data units
(absolute; LASA's units are mm). The summary gives the mean RMSE, how many datasets have 0 % spurious, the
mean and largest training time, and models per hour end to end (training + evaluation). ``--data lasa:all``
names the 30 LASA shapes. ``--fresh`` trains each dataset in a new process without JAX's persistent compilation
cache, so that each training time includes its compilation (in one process, datasets of the same shapes
reuse the first one's programs).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import report

from mamp_jax import jsonio
from mamp_jax.config import parse_overrides, preset
from mamp_jax.data import LASA_NAMES
from mamp_jax.pipeline import train_job


def datasets(spec: str) -> list[str]:
    if spec == "lasa:all":
        return [f"lasa:{name}" for name in LASA_NAMES]
    return [s for s in spec.split(",") if s]


def train_row(config, spec: str, out: Path, seeds: int) -> dict:
    """Trains and evaluates ``spec`` in this process (programs compiled earlier in it are reused)."""
    start = time.perf_counter()
    metrics = train_job(config, spec, out, n_seeds=seeds, progress=False)
    run = metrics["run"]
    return {"data": spec, "train_seconds": round(run["train_seconds"], 1),
            "eval_seconds": round(run["eval_seconds"], 1), "job_seconds": round(time.perf_counter() - start, 1),
            "rmse": metrics["rmse"]["mean"], "spurious_pct": metrics["spurious_pct"]["mean"],
            "goal_distance": metrics["goal_distance"]["mean"], "goals_stable": metrics["goals_stable"]}


def fresh_row(spec: str) -> dict:
    """:func:`train_row` of ``spec`` in a child process started with this call's arguments (the appended
    ``--data`` replaces this call's, and ``--row-only`` makes the child train in itself)."""
    # Without JAX's persistent cache, which would load the programs an earlier child compiled.
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    child = subprocess.run([sys.executable, __file__, *sys.argv[1:], "--data", spec, "--row-only"], check=True,
                           stdout=subprocess.PIPE, text=True, env=env)
    return jsonio.loads(child.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--method", default="condor")
    ap.add_argument("--data", default="lasa:Angle,lasa:Sine,lasa:CShape")
    ap.add_argument("--goals", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--threshold", type=float, default=2.0, help="data units, absolute")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    ap.add_argument("--fresh", action="store_true",
                    help="train each dataset in a new process, so every train_seconds includes compilation")
    ap.add_argument("--row-only", action="store_true", help=argparse.SUPPRESS)  # one --fresh child's row
    args = ap.parse_args()

    overrides = {"grid": args.grid, "grid_steps": args.steps, "threshold": args.threshold, **parse_overrides(args.set)}
    if args.goals is not None:
        overrides["n_goals"] = args.goals
    config = preset(args.preset, args.method).replace(**overrides)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, spec in enumerate(datasets(args.data)):
            fresh = args.fresh and not args.row_only
            rows.append(fresh_row(spec) if fresh else train_row(config, spec, Path(tmp) / f"run{i}", args.seeds))
            r = rows[-1]
            print(f"{spec}: trained in {r['train_seconds']} s, evaluated in {r['eval_seconds']} s, "
                  f"RMSE {r['rmse']:.3g}, {r['spurious_pct']:.3g} % spurious", file=sys.stderr, flush=True)
    if args.row_only:
        print(jsonio.dumps(rows[0]))
        return
    train = np.array([r["train_seconds"] for r in rows])
    job = np.array([r["job_seconds"] for r in rows])
    report("time_to_accuracy", {
        "preset": args.preset, "method": args.method, "overrides": args.set, "seeds": args.seeds,
        "grid": args.grid, "grid_steps": args.steps, "threshold": args.threshold, "datasets": len(rows),
        "mean_rmse": float(np.mean([r["rmse"] for r in rows])),
        "spurious_free": int(sum(r["spurious_pct"] == 0.0 for r in rows)),
        "mean_train_seconds": float(train.mean()), "max_train_seconds": float(train.max()),
        "models_per_hour_end_to_end": float(3600.0 * args.seeds * len(rows) / job.sum()),
        "rows": rows,
    })


if __name__ == "__main__":
    main()
