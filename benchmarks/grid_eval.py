"""Spurious-attractor grid throughput: start states x Euler steps per second, each grid one batch.

Usage: ``python benchmarks/grid_eval.py [--preset condor] [--grid 100] [--steps 2000] [--batch N]``;
lists sweep the sizes, e.g. ``--grid 10,32,100,316,1000 --steps 100,500`` (10^2 ... 10^6 starts; every
pair is compiled once, its compile time reported apart). ``--batch`` bounds memory: ``lax.map`` over
vmapped batches of that many starts (default: the config's ``grid_batch``, 16 384; 0 = all at once).
The speed does not depend on the weights, so an untrained model of the preset's size is used. Prints JSON
rows, appends them to ``results.jsonl`` and, for sweeps, a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse

import jax
from _common import append_table, benchmark_dataset, compile_and_time, int_list, report

from mamp_jax.config import preset
from mamp_jax.metrics.grid import end_states, grid_points
from mamp_jax.model import make_model, stats_from_dataset

REFERENCE_START_STEPS_PER_S = 263 * 2000 / 1.6  # PyTorch CONDOR on one H100 (issue #2)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="condor")
    ap.add_argument("--grid", type=int_list, default=[100], help="points per axis (a list sweeps)")
    ap.add_argument("--steps", type=int_list, default=[2000], help="Euler steps (a list sweeps)")
    ap.add_argument("--batch", type=int, default=None, help="lax.map batch size (0: all starts at once)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default="lasa:Sshape")
    args = ap.parse_args()

    config = preset(args.preset)
    batch = config.grid_batch if args.batch is None else (args.batch or None)
    data = benchmark_dataset(config, args.data).dataset
    model = make_model(config, data.demos.shape[-1])
    params = model.init(jax.random.key(0), stats_from_dataset(data))
    rows = []
    for n in args.grid:
        starts = grid_points(n, model.dim)
        for steps in args.steps:
            fn = lambda p, x, k=steps: end_states(lambda z: model.step_normalized(p, z), x, k, batch)  # noqa: E731
            compile_s, seconds = compile_and_time(fn, params, starts, repeats=args.repeats)
            rate = starts.shape[0] * steps / seconds
            row = {"preset": args.preset, "latent_dim": config.latent_dim, "hidden": config.hidden,
                   "grid_points": int(starts.shape[0]), "steps": steps, "batch": batch or int(starts.shape[0]),
                   "compile_seconds": round(compile_s, 2), "seconds": round(seconds, 4),
                   "start_steps_per_second": round(rate),
                   "speedup_vs_reference_h100": round(rate / REFERENCE_START_STEPS_PER_S, 1)}
            report("grid_eval", row)
            rows.append(row)
    if len(rows) > 1:
        append_table(f"Grid throughput against grid size and steps (`grid_eval.py`, preset `{args.preset}`)",
                     rows, ["grid_points", "steps", "batch", "compile_seconds", "seconds",
                            "start_steps_per_second", "speedup_vs_reference_h100"],
                     note="One compiled program per (grid, steps); lax.map over vmapped batches.")


if __name__ == "__main__":
    main()
