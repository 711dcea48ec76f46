"""Whole ``mamp train`` calls: S seeds in one call against one seed, everything counted.

Usage: ``python benchmarks/whole_call.py [--method multi_condor] [--preset condor] [--seeds 1,64]
[--iterations N] [--data SPEC] [--set KEY=VALUE ...] [--keep DIR] [--compile-cache off|on]``.

Issue #8's 64-seed target read literally: "64 seeds in one call cost <= 3x the wall time of one seed". For
each S this runs one ``mamp train`` process (a fresh interpreter, so start-up, data, compile, training with
checkpoint selection, evaluation, files and figures all count) and reports its wall time and its phases
from ``metrics.json`` (``train_seconds``, of it ``first_chunk_seconds``: compile and the first chunk;
``eval_seconds``, ``write_seconds``; ``other_seconds`` is the rest: start-up, JAX's initialisation, data,
summaries, of it ``latent_check_seconds``). ``cost_vs_one_seed`` = the S-seed call's wall time / the
one-seed call's; ``models_per_hour`` = S x 3600 / wall time. ``seed_scaling.py``'s ``cost_vs_one_seed`` is
the training steps' alone. Each call compiles afresh (``--compile-cache off``, the default: what a first
call costs); ``on`` lets the calls use ``mamp``'s persistent compilation cache as a user's would
(:mod:`mamp_jax.compile_cache`). The runs' folders go to a temporary folder (``--keep DIR`` keeps them,
with their figures). Prints JSON rows, appends them to ``results.jsonl`` and a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import append_table, int_list, report, settings_suffix


def whole_call(args, seeds: int, out: Path) -> dict:
    """One ``mamp train`` process of ``seeds`` seeds writing to ``out``: its wall time and phases."""
    command = [sys.executable, "-m", "mamp_jax.cli", "train", "--method", args.method, "--preset", args.preset,
               "--seeds", str(seeds), "--no-progress", "--out", str(out)]
    command += (["--data", args.data] if args.data else []) + (
        ["--iterations", str(args.iterations)] if args.iterations else [])
    command += ["--set", *args.set] if args.set else []
    env = dict(os.environ)
    if args.compile_cache == "off":  # a cold call: neither mamp's cache nor one of the user's
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        env["MAMP_JAX_COMPILATION_CACHE"] = "off"
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1], env=env)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"mamp train --seeds {seeds} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    run = json.loads((out / "metrics.json").read_text())["run"]
    phases = {k: round(run[k], 2) for k in ("train_seconds", "eval_seconds", "write_seconds")}
    return {"wall_seconds": round(wall, 2), **phases, "other_seconds": round(wall - sum(phases.values()), 2),
            "job_seconds": round(run["job_seconds"], 2),
            # Inside train_seconds / other_seconds: compile + the first chunk; the latent-attractor check.
            **{k: round(run[k], 2) for k in ("first_chunk_seconds", "latent_check_seconds")},
            "iterations": run["iterations"], "data": run["data"],
            "iterations_per_second": round(run["iterations_per_second"], 2)}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--preset", default="condor")
    ap.add_argument("--seeds", type=int_list, default=[1, 64])
    ap.add_argument("--iterations", type=int, default=None, help="default: the preset's")
    ap.add_argument("--data", default=None, help="dataset spec (default: mamp train's for the method)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--keep", type=Path, default=None, help="keep the run folders here (default: deleted)")
    ap.add_argument("--compile-cache", choices=("off", "on"), default="off",
                    help="off: every call compiles afresh; on: mamp's persistent compilation cache")
    args = ap.parse_args()
    if 1 not in args.seeds:
        ap.error(f"--seeds {args.seeds}: must include 1, the call the others are compared with")

    from tqdm.auto import tqdm

    root = Path(tempfile.mkdtemp(prefix="whole_call_")) if args.keep is None else args.keep
    rows, one_seed = [], None
    try:
        for seeds in tqdm(sorted(args.seeds), desc="whole calls", unit="call"):
            figures = whole_call(args, seeds, root / f"seeds{seeds}")
            one_seed = one_seed or figures["wall_seconds"]
            row = {"method": args.method, "preset": args.preset, "seeds": seeds, "overrides": args.set,
                   "compile_cache": args.compile_cache, **figures,
                   "cost_vs_one_seed": round(figures["wall_seconds"] / one_seed, 2),
                   "models_per_hour": round(seeds * 3600 / figures["wall_seconds"], 1)}
            report("whole_call", row)
            rows.append(row)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    append_table(f"Whole calls (`whole_call.py`, `mamp train --method {args.method} --preset {args.preset}`, "
                 f"{rows[0]['data']}{settings_suffix(args.set)})", rows,
                 ["seeds", "iterations", "wall_seconds", "train_seconds", "first_chunk_seconds", "eval_seconds",
                  "write_seconds", "other_seconds", "latent_check_seconds", "cost_vs_one_seed", "models_per_hour"],
                 note="One `mamp train` process per row, timed from its start to its last figure; train_seconds "
                      "includes compile (first_chunk_seconds: compile and the first chunk) and checkpoint selection; "
                      "other_seconds = the rest (start-up, JAX's initialisation, data, summaries, the latent "
                      "check); cost_vs_one_seed = wall time / the 1-seed call's.")


if __name__ == "__main__":
    main()
