"""Training speed against the work per iteration: batch size, window length, latent dimension, goals.

Usage::

    python benchmarks/train_sweep.py [--methods condor,multi_condor] [--size condor] [--chunk 100]
        [--batch 50,100,250,500,1000] [--window 5,10,15,30] [--latent 16,64,300,600] [--goals 2,3,5,8]
        [--set KEY=VALUE ...]

One axis moves at a time from the size preset (CONDOR's: batch 250, window 15, latent 300); ``--goals``
applies to the multi-goal methods only, on the synthetic sets with that many goals. Every point is compiled
once (its compile time reported apart) and timed over jitted ``--chunk``-iteration ``lax.scan`` calls.
Prints one JSON row per point, appends them to ``results.jsonl`` and a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from _common import append_table, benchmark_dataset, compile_and_time, int_list, report, settings_suffix

from mamp_jax.config import is_multi_goal, parse_overrides, preset
from mamp_jax.training import chunk_program, make_trainer, seed_keys, uses_deferred_grads, uses_lean_norm_gelu

GOAL_SETS = {2: "synthetic:two_goals", 3: "synthetic:three_goals", 5: "synthetic:five_goals",
             8: "synthetic:eight_goals"}
DEFAULT_DATA = {"condor": "lasa:Sshape"}  # multi-goal methods: GOAL_SETS[2]


def measure(config, spec: str, chunk: int, seeds: int, repeats: int) -> dict:
    """Compile seconds, iterations/s and model-iterations/s of ``config`` on ``spec``."""
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, spec).dataset)
    trainer = make_trainer(config, data.demos.shape[-1], runs=seeds)
    if seeds == 1:
        state = jax.jit(trainer.init)(jax.random.key(0), data)
        run = lambda s, d: trainer.run(s, d, chunk)  # noqa: E731
    else:
        state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(seed_keys(0, seeds), data)
        run = chunk_program(trainer, chunk, groups=config.run_groups)
    compile_s, seconds = compile_and_time(run, state, data, repeats=repeats)
    its = chunk / seconds
    return {"compile_seconds": round(compile_s, 2), "seconds_per_chunk": round(seconds, 4),
            "iterations_per_second": round(its, 2), "model_iterations_per_second": round(its * seeds, 2),
            "deferred_weight_grads": uses_deferred_grads(config, seeds),
            "lean_norm_gelu": uses_lean_norm_gelu(config, seeds)}


def points(args, method: str):
    """``(axis, value, config, spec)`` for every sweep point of ``method``."""
    base = preset(args.size, method).replace(select_every=0, **parse_overrides(args.set))
    spec = DEFAULT_DATA.get(method, GOAL_SETS[2])
    for axis, field, values in (("batch", "batch_size", args.batch), ("window", "window", args.window),
                                ("latent", "latent_dim", args.latent)):
        for value in values:
            yield axis, value, base.replace(**{field: value}), spec
    if is_multi_goal(method):
        for n_goals in args.goals:
            yield "goals", n_goals, base.replace(n_goals=n_goals), GOAL_SETS[n_goals]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="condor,multi_condor")
    ap.add_argument("--size", default="condor", help="size preset the axes start from")
    ap.add_argument("--chunk", type=int, default=100, help="iterations per timed jitted call")
    ap.add_argument("--seeds", type=int, default=1, help="models trained at once (vmapped)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--batch", type=int_list, default=[50, 100, 250, 500, 1000])
    ap.add_argument("--window", type=int_list, default=[5, 10, 15, 30])
    ap.add_argument("--latent", type=int_list, default=[16, 64, 300, 600])
    ap.add_argument("--goals", type=int_list, default=[2, 3, 5, 8])
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for every point")
    args = ap.parse_args()
    if unknown := set(args.goals) - set(GOAL_SETS):
        ap.error(f"--goals {sorted(unknown)}: synthetic sets exist for {sorted(GOAL_SETS)} goals")

    from tqdm.auto import tqdm

    todo = [(m, *p) for m in args.methods.split(",") for p in points(args, m)]
    rows = []
    for method, axis, value, config, spec in tqdm(todo, desc="train sweep", unit="point"):
        row = {"method": method, "size": args.size, "axis": axis, "value": value, "batch_size": config.batch_size,
               "window": config.window, "latent_dim": config.latent_dim, "n_goals": config.n_goals, "data": spec,
               "seeds": args.seeds, "chunk": args.chunk, "matmul_precision": config.matmul_precision,
               "activation_dtype": config.activation_dtype, "remat": config.remat, "overrides": args.set,
               **measure(config, spec, args.chunk, args.seeds, args.repeats)}
        report("train_sweep", row)
        rows.append(row)
    append_table(f"Training speed against batch, window, latent dimension and goals (`train_sweep.py`, size "
                 f"`{args.size}`, {args.seeds} model(s) per call"
                 f"{settings_suffix(args.set)})", rows,
                 ["method", "axis", "value", "compile_seconds", "iterations_per_second",
                  "model_iterations_per_second"],
                 note=f"One axis moves at a time from batch 250, window 15, latent 300, 2 goals; {args.chunk}-"
                      "iteration chunks, compile time apart.")


if __name__ == "__main__":
    main()
