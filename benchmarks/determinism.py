"""Run-to-run determinism: the same config and seed trained twice in one process, compared.

Usage: ``python benchmarks/determinism.py [--preset quick] [--method multi_condor] [--iterations 2000]``.
Prints the largest absolute difference of any parameter and of each metric between the two runs
(0 on CPU, where XLA's kernels are deterministic; on a GPU the reductions may differ in order, which is
what this measures) and appends the row to ``results.jsonl``.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np
from _common import report

from mamp_jax.config import preset
from mamp_jax.evaluate import evaluate, summarize
from mamp_jax.methods import build_model
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import run_threshold
from mamp_jax.training import fit_method, seed_keys

METRICS = ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--data", default="synthetic:two_goals")
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args()

    config = preset(args.preset, args.method).replace(iterations=args.iterations)
    prepared = prepare_spec(args.data, config)
    model = build_model(config, prepared.dataset.dim)
    runs = []
    for _ in range(2):
        result = fit_method(config, prepared.dataset, seed_keys(0, args.seeds), desc="determinism")
        ev = evaluate(model, result.params, prepared.demos, prepared.lengths, grid=config.grid,
                      grid_steps=config.grid_steps, threshold=run_threshold(config, prepared),
                      grid_batch=config.grid_batch)
        runs.append((jax.device_get(result.params), summarize(ev)))
    (pa, ma), (pb, mb) = runs
    param_diff = max(float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))
                     for a, b in zip(jax.tree.leaves(pa.net), jax.tree.leaves(pb.net)))
    scale = max(float(np.max(np.abs(np.asarray(a)))) for a in jax.tree.leaves(pa.net))
    metric_diff = {k: max(abs(x - y) for x, y in zip(ma[k]["per_seed"], mb[k]["per_seed"])) for k in METRICS}
    report("determinism", {"preset": args.preset, "method": args.method, "data": args.data,
                           "iterations": args.iterations, "seeds": args.seeds,
                           "max_abs_param_diff": param_diff, "max_abs_param": scale,
                           "bit_identical": param_diff == 0.0, "max_abs_metric_diff": metric_diff})


if __name__ == "__main__":
    main()
