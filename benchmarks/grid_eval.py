"""Spurious-attractor grid throughput: grid starts x Euler steps per second, as one batch.

Usage: ``python benchmarks/grid_eval.py [--preset condor] [--grid 100] [--steps 2000]``.
The speed does not depend on the weights, so an untrained model of the preset's size is used.
"""

from __future__ import annotations

import argparse

import jax
from _common import benchmark_dataset, report, timed

from mamp_jax.config import preset
from mamp_jax.metrics.grid import end_states, grid_points
from mamp_jax.model import make_model, stats_from_dataset

REFERENCE_START_STEPS_PER_S = 263 * 2000 / 1.6  # PyTorch CONDOR on one H100 (issue #2)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="condor")
    ap.add_argument("--grid", type=int, default=100, help="points per axis")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=None, help="lax.map batch size (default: all at once)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default="lasa:Sshape")
    args = ap.parse_args()

    config = preset(args.preset)
    data = benchmark_dataset(config, args.data).dataset
    model = make_model(config, data.demos.shape[-1])
    params = model.init(jax.random.key(0), stats_from_dataset(data))
    starts = grid_points(args.grid, model.dim)

    fn = jax.jit(lambda p, x: end_states(lambda z: model.step_normalized(p, z), x, args.steps, args.batch))
    seconds = timed(fn, params, starts, repeats=args.repeats)
    rate = starts.shape[0] * args.steps / seconds
    report("grid_eval", {
        "preset": args.preset, "latent_dim": config.latent_dim, "hidden": config.hidden,
        "grid_points": int(starts.shape[0]), "steps": args.steps, "seconds": round(seconds, 4),
        "start_steps_per_second": round(rate),
        "speedup_vs_reference_h100": round(rate / REFERENCE_START_STEPS_PER_S, 1),
    })


if __name__ == "__main__":
    main()
