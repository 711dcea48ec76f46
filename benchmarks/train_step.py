"""Training speed of a preset: iterations per second of the jitted ``lax.scan`` training chunk.

Usage: ``python benchmarks/train_step.py [--preset condor] [--method condor] [--data lasa:Sshape] [--chunk 500]
[--seeds 1] [--narrow 0|1]`` (e.g. ``--method continuous --data image:builtin/star`` for a contour).
Prints JSON (device, iterations/s, projected time for the preset's iterations) and appends it to
``benchmarks/results.jsonl``; the curated table lives in ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
from _common import benchmark_dataset, report, timed

from mamp_jax import tape
from mamp_jax.config import parse_overrides, preset
from mamp_jax.training import make_trainer, seed_keys, uses_deferred_grads, uses_lean_norm_gelu


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="condor")
    ap.add_argument("--chunk", type=int, default=500, help="iterations per timed jitted call")
    ap.add_argument("--seeds", type=int, default=1, help="models trained at once (vmapped)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default="lasa:Sshape")
    ap.add_argument("--method", default=None, help="a method's settings on top of the preset (e.g. continuous)")
    ap.add_argument("--unroll", type=int, choices=(0, 1), default=None, help="override config.unroll")
    ap.add_argument("--shared", type=int, choices=(0, 1), default=None, help="override config.shared_rollout")
    ap.add_argument("--narrow", type=int, choices=(0, 1), default=1,
                    help="0: 2-4-wide tapped layers as matmuls (the tape's narrow=0), to measure that form")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    args = ap.parse_args()
    narrow = tape.NARROW if args.narrow else 0

    # Time the training iterations alone: checkpoint selection (every 1000 iterations) is off here.
    config = preset(args.preset, args.method).replace(select_every=0, **parse_overrides(args.set))
    if args.unroll is not None:
        config = config.replace(unroll=bool(args.unroll))
    if args.shared is not None:
        config = config.replace(shared_rollout=bool(args.shared))
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, args.data).dataset)
    trainer = make_trainer(config, data.goals.shape[-1], runs=args.seeds, narrow=narrow)
    if args.seeds == 1:  # the single-model program, as `mamp train` runs it
        state = jax.jit(trainer.init)(jax.random.key(0), data)
        run = jax.jit(lambda s, d: trainer.run(s, d, args.chunk))
    else:
        state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(seed_keys(0, args.seeds), data)
        run = jax.jit(jax.vmap(lambda s, d: trainer.run(s, d, args.chunk), in_axes=(0, None)))

    start = time.perf_counter()
    jax.block_until_ready(run(state, data))
    compile_and_first = time.perf_counter() - start
    seconds = timed(run, state, data, repeats=args.repeats)
    its = args.chunk / seconds
    report("train_step", {
        "preset": args.preset, "method": config.method, "data": args.data, "batch_size": config.batch_size,
        "window": config.window,
        "latent_dim": config.latent_dim, "hidden": config.hidden, "seeds": args.seeds, "chunk": args.chunk,
        "unroll": config.unroll, "shared_rollout": config.shared_rollout,
        "deferred_weight_grads": uses_deferred_grads(config, args.seeds),
        "lean_norm_gelu": uses_lean_norm_gelu(config, args.seeds), "flat_optimizer": config.flat_optimizer,
        "narrow_dense": narrow, "matmul_precision": config.matmul_precision,
        "activation_dtype": config.activation_dtype,
        "overrides": args.set,
        "iterations_per_second": round(its, 2),
        "model_iterations_per_second": round(its * args.seeds, 2),
        "projected_seconds_for_preset": round(config.iterations / its, 1),
        "preset_iterations": config.iterations,
        "first_call_seconds_incl_compile": round(compile_and_first, 2),
    })


if __name__ == "__main__":
    main()
