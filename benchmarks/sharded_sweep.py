"""A seed sweep sharded over the devices of one machine: wall time against one device, scaling efficiency,
and how far the sharded result is from the one-device run.

Usage::

    python benchmarks/sharded_sweep.py [--method multi_condor] [--size condor] [--seeds 64]
        [--devices 1,2,4,8,all] [--iterations 1000] [--chunk 250] [--data SPEC] [--set KEY=VALUE ...]

The same ``--seeds`` models train (one vmapped program, ``--iterations`` in ``--chunk``-iteration calls)
first on one device, then with the seed axis split over ``D`` devices for each ``D`` of ``--devices`` (a
``NamedSharding`` over a one-axis mesh, as ``mamp train --devices D`` does; ``D`` must
divide the seeds). The chunk is compiled once per setting (timed apart) and the fastest chunk is timed.
Per ``D``: seconds per chunk, speed-up ``t_1 / t_D``, efficiency ``speed-up / D``, and the largest absolute
and relative difference of the parameters and of the loss logs from the one-device run. On a CPU,
``JAX_NUM_CPU_DEVICES=N`` simulates N devices; they share the cores, so the times there show the sharding's
overhead, not a speed-up. Prints JSON rows, appends them to ``results.jsonl`` and a table (with the device
count) to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import append_table, benchmark_dataset, report
from jax.sharding import Mesh
from train_sweep import DEFAULT_DATA, GOAL_SETS

from mamp_jax.config import parse_overrides, preset
from mamp_jax.training import RUN_AXIS, make_trainer, run_sharding, runs_per_device, seed_keys, shard_runs


def device_counts(text: str, available: int, seeds: int) -> list[int]:
    """``"1,2,all"`` -> ``[1, 2, available]``, in order, without repeats; a count above ``available``, or one
    that does not divide ``seeds``, is an error naming it."""
    counts = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        n = available if item == "all" else int(item)
        if not 1 <= n <= available:
            raise SystemExit(f"--devices {item}: this machine has {available} device(s)")
        if seeds % n:
            raise SystemExit(f"--devices {item}: {seeds} seeds do not split evenly over {n} devices")
        if n not in counts:
            counts.append(n)
    return counts


def train(config, data, keys, devices, n_chunks: int):
    """``(compile_seconds, seconds_per_chunk, net, logs)`` of the seeds ``keys`` trained for ``n_chunks``
    chunks, with the seed axis split over the first ``devices`` devices (``None``: one device, no mesh).

    The chunk is compiled once (timed apart) and every chunk is timed; the fastest is reported, since a
    shared machine only ever adds time."""
    trainer = make_trainer(config, data.demos.shape[-1], runs=runs_per_device(len(keys), devices or 1))
    data, keys = jax.tree.map(jnp.asarray, data), jnp.asarray(keys)
    if devices is not None:
        # A mesh even of one device, so that D = 1 runs the sharded program (run_mesh(1) is no mesh at all).
        mesh = Mesh(np.array(jax.devices()[:devices]), (RUN_AXIS,))
        keys, data = shard_runs(mesh, keys, data)  # keys split over the mesh, the data on every device
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)),
                    out_shardings=None if devices is None else run_sharding(mesh, 1))(keys, data)
    run = jax.vmap(lambda s, d: trainer.run(s, d, config.chunk), in_axes=(0, None))
    start = time.perf_counter()
    compiled = jax.jit(run).lower(state, data).compile()
    compile_seconds = time.perf_counter() - start
    times, logs = [], []
    for _ in range(n_chunks):
        start = time.perf_counter()
        state, chunk_logs = jax.block_until_ready(compiled(state, data))
        times.append(time.perf_counter() - start)
        logs.append(jax.tree.map(np.asarray, chunk_logs))
    logs = {k: np.concatenate([log[k] for log in logs], axis=1) for k in logs[0]}
    return compile_seconds, min(times), jax.tree.map(np.asarray, state.net), logs


def differences(net_a, logs_a, net_b, logs_b) -> dict:
    """Largest absolute and relative differences between two runs' parameters and loss logs."""
    pa, pb = (np.concatenate([np.ravel(x) for x in jax.tree.leaves(net)]) for net in (net_a, net_b))
    scale = float(np.max(np.abs(pa))) or 1.0
    logs = max(float(np.max(np.abs(logs_a[k] - logs_b[k]) / np.maximum(np.abs(logs_a[k]), 1e-12)))
               for k in logs_a)
    return {"max_param_difference": float(np.max(np.abs(pa - pb))),
            "max_param_difference_relative": float(np.max(np.abs(pa - pb))) / scale,
            "max_loss_difference_relative": logs}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--size", default="condor", help="preset whose sizes (batch, window, latent) train")
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--devices", default="all", help="device counts to shard over, e.g. 1,2,4,all")
    ap.add_argument("--iterations", type=int, default=1000, help="per model; a multiple of --chunk")
    ap.add_argument("--chunk", type=int, default=250)
    ap.add_argument("--data", default=None, help="dataset spec (default: LASA Sshape for condor, two_goals else)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.seeds < 1 or args.chunk < 1 or args.iterations < args.chunk or args.iterations % args.chunk:
        raise SystemExit(f"--seeds {args.seeds}, --iterations {args.iterations}, --chunk {args.chunk}: need "
                         "positive values and iterations a multiple of chunk")
    counts = device_counts(args.devices, len(jax.devices()), args.seeds)

    from tqdm.auto import tqdm

    config = preset(args.size, args.method).replace(iterations=args.iterations, chunk=args.chunk, select_every=0,
                                                    **parse_overrides(args.set))
    spec = args.data or DEFAULT_DATA.get(args.method, GOAL_SETS[2])
    data = benchmark_dataset(config, spec).dataset
    keys = seed_keys(0, args.seeds)
    settings = [None] + counts
    n_chunks = args.iterations // args.chunk
    rows = []
    for devices in tqdm(settings, desc="sharded sweep", unit="setting"):
        compile_s, seconds, net, logs = train(config, data, keys, devices, n_chunks)
        if devices is None:
            base_net, base_logs, base_seconds = net, logs, seconds
            continue
        speedup = base_seconds / seconds
        row = {"method": args.method, "size": args.size, "data": spec, "seeds": args.seeds,
               "iterations": args.iterations, "devices": devices, "device_kind": jax.devices()[0].device_kind,
               "chunk": args.chunk, "one_device_seconds_per_chunk": round(base_seconds, 4),
               "seconds_per_chunk": round(seconds, 4), "compile_seconds": round(compile_s, 2),
               "speedup": round(speedup, 3), "efficiency": round(speedup / devices, 3),
               "model_iterations_per_second": round(args.seeds * args.chunk / seconds, 1),
               **differences(base_net, base_logs, net, logs)}
        report("sharded_sweep", row)
        rows.append(row)
    append_table(f"Sharded seed sweep (`sharded_sweep.py`, `{args.method}` at size `{args.size}`, {args.seeds} "
                 f"seeds, {spec}, {len(jax.devices())} device(s))", rows,
                 ["devices", "one_device_seconds_per_chunk", "seconds_per_chunk", "speedup", "efficiency",
                  "compile_seconds", "model_iterations_per_second", "max_param_difference_relative",
                  "max_loss_difference_relative"],
                 note=f"{args.chunk}-iteration chunks, the fastest of {n_chunks} timed; speedup = one-device "
                      "seconds / sharded seconds, efficiency = speedup / devices; differences after "
                      f"{args.iterations} iterations against the one-device run (relative: to the largest "
                      "parameter, to each loss value).")


if __name__ == "__main__":
    main()
