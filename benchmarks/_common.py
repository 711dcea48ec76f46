"""Shared helpers for the benchmark scripts: the benchmark dataset, timing, and RESULTS.md rows."""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax

RESULTS = Path(__file__).with_name("RESULTS.md")


def benchmark_dataset(config, spec: str = "lasa:Sshape"):
    """The preprocessed dataset the benchmarks train on (LASA Sshape: 7 demos x 1000 points)."""
    from mamp_jax.pipeline import prepare_spec

    return prepare_spec(spec, config)


def timed(fn, *args, repeats: int = 3):
    """Best wall time of ``fn(*args)`` over ``repeats`` runs (after one warm-up), blocking on results."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


def report(name: str, figures: dict) -> None:
    """Prints ``figures`` as JSON and appends it to ``benchmarks/results.jsonl``."""
    import os

    from mamp_jax.pipeline import device_description

    row = {"benchmark": name, "device": device_description(), "jax": jax.__version__,
           "date": time.strftime("%Y-%m-%d"), "xla_flags": os.environ.get("XLA_FLAGS", ""), **figures}
    print(json.dumps(row, indent=2))
    if os.environ.get("MAMP_BENCH_NO_RECORD"):  # tests run the scripts without adding rows
        return
    with open(Path(__file__).with_name("results.jsonl"), "a") as f:
        f.write(json.dumps(row) + "\n")
