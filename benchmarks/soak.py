"""Long-run soak: 10^5 training iterations, then a 10^6-point spurious grid, in bounded memory.

Usage: ``python benchmarks/soak.py [--preset tiny] [--iterations 100000] [--grid 1000] [--steps 500]``.
Prints the peak resident memory of the process after each phase (and its growth over the run) and
appends the row to ``results.jsonl``. Training is the chunked ``lax.scan`` loop of ``mamp_jax.training.fit``
(host memory grows only by the loss logs, 4 bytes per term and iteration); the grid runs as ``lax.map``
batches of ``grid_batch`` starts, so device memory is bounded by the batch, not by the grid.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import jax
import numpy as np
from _common import report

from mamp_jax.config import preset
from mamp_jax.evaluate import evaluate
from mamp_jax.methods import build_model
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import run_threshold
from mamp_jax.training import fit_method, seed_keys


def peak_mib() -> float:
    """Peak resident memory of this process so far (ru_maxrss: KiB on Linux, bytes on macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 2**10


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--data", default="synthetic:two_goals")
    ap.add_argument("--iterations", type=int, default=100_000)
    ap.add_argument("--chunk", type=int, default=5_000)
    ap.add_argument("--grid", type=int, default=1000, help="points per axis (1000 -> 10^6 starts)")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--grid-batch", type=int, default=16_384)
    args = ap.parse_args()

    config = preset(args.preset, args.method).replace(iterations=args.iterations, chunk=args.chunk,
                                                      grid_batch=args.grid_batch)
    prepared = prepare_spec(args.data, config)
    model = build_model(config, prepared.dataset.dim)
    start_mib = peak_mib()
    t0 = time.perf_counter()
    result = fit_method(config, prepared.dataset, seed_keys(0, 1), desc=f"soak {args.iterations} it")
    train_s = time.perf_counter() - t0
    train_mib = peak_mib()
    finite_losses = bool(all(np.isfinite(v).all() for v in result.logs.values()))

    t0 = time.perf_counter()
    ev = jax.block_until_ready(evaluate(model, result.params, prepared.demos, prepared.lengths, grid=args.grid,
                                        grid_steps=args.steps, threshold=run_threshold(config, prepared),
                                        grid_batch=args.grid_batch, run_axes=1))
    grid_s = time.perf_counter() - t0
    end_mib = peak_mib()
    report("soak", {
        "preset": args.preset, "method": args.method, "data": args.data, "iterations": args.iterations,
        "grid_points": args.grid ** prepared.dataset.dim, "grid_steps": args.steps, "grid_batch": args.grid_batch,
        "train_seconds": round(train_s, 1), "grid_seconds": round(grid_s, 1), "finite_losses": finite_losses,
        "spurious_pct": float(np.asarray(ev.grid.spurious_pct)[0]),
        "peak_rss_mib_start": round(start_mib), "peak_rss_mib_after_training": round(train_mib),
        "peak_rss_mib_after_grid": round(end_mib), "device_memory_peak_mib": _device_peak_mib(),
    })


def _device_peak_mib():
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else round(peak / 2**20)


if __name__ == "__main__":
    main()
