"""Work of one training iteration, from XLA's cost analysis: FLOPs per model-iteration, and what a measured
speed means in FLOP/s.

Usage: ``python benchmarks/step_cost.py [--method multi_condor] [--size condor] [--seeds 1,64]
[--rates gpu:NVIDIA_H100] [--set KEY=VALUE ...]``.

For each seed count: the FLOPs and bytes that XLA's cost analysis counts for one vmapped training iteration
(``Trainer.run`` over one iteration, the program that ``seed_scaling.py`` times) divided by the seeds. The
FLOPs are the backend's count of the same arithmetic (matmuls as ``2 m n k``), so a CPU gives the GPU's
figure too; the bytes depend on the backend's fusion and are only a guide. ``residual_bytes_per_model``:
what the backward pass of one model's loss keeps from its forward pass (the residuals of ``jax.vjp``, before
XLA; any backend), the stored activations that ``Config.remat`` trades for recomputation; the forward pass
writes them and the backward pass reads them back. ``temp_bytes``: the compiled program's scratch memory
(XLA's memory analysis, all seeds together; backend-dependent), the peak device memory beyond the inputs.
``--rates DEVICE`` also reads the newest ``seed_scaling`` row of ``results.jsonl`` for each seed count on a
device whose description contains ``DEVICE`` (spaces as ``_``) and prints the FLOP/s it implies. Prints JSON
rows, appends them to ``results.jsonl`` and a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
from _common import append_table, benchmark_dataset, int_list, report, settings_suffix
from train_sweep import DEFAULT_DATA, GOAL_SETS

from mamp_jax.config import parse_overrides, preset
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.training import make_trainer, seed_keys, training_layers


def step_cost(config, spec: str, seeds: int) -> dict:
    """FLOPs and bytes accessed per model-iteration of ``config``'s training step, ``seeds`` models vmapped."""
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, spec).dataset)
    trainer = make_trainer(config, data.demos.shape[-1], runs=seeds)
    state = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), seed_keys(0, seeds), data)
    run = jax.vmap(lambda s, d: trainer.run(s, d, 1), in_axes=(0, None))
    compiled = jax.jit(run).lower(state, data).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost  # older JAX: one dict per program
    memory = compiled.memory_analysis()  # None on backends that do not report it
    return {"flops_per_model_iteration": cost["flops"] / seeds,
            "bytes_per_model_iteration": cost.get("bytes accessed", float("nan")) / seeds,
            "temp_bytes": getattr(memory, "temp_size_in_bytes", None)}


def residual_bytes(config, spec: str) -> int:
    """Bytes of the residuals that ``jax.vjp`` of one model's loss keeps for its backward pass (traced only)."""
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, spec).dataset)
    # The networks at the training step's layers (dtype and layer options).
    method = make_method(config, data.demos.shape[-1], training_layers(config))
    stats = stats_from_dataset(data)
    net = jax.eval_shape(lambda k: method.model.init(k, stats).net, jax.random.key(0))

    def backward(net):  # the vjp closure is a pytree whose leaves are the residuals
        return jax.vjp(lambda n: method.loss(n, stats, jax.random.key(1), data, 0)[0], net)[1]

    return sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(jax.eval_shape(backward, net)))


RESULTS = Path(__file__).with_name("results.jsonl")


def newest_rate(device: str, method: str, seeds: int, results: Path = RESULTS) -> dict | None:
    """The newest float32 ``seed_scaling`` row of ``method`` at ``seeds`` on a device matching ``device``."""
    rows = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    match = [r for r in rows if r.get("benchmark") == "seed_scaling" and r.get("method") == method
             and r.get("seeds") == seeds and device.replace("_", " ") in r.get("device", "")
             and r.get("activation_dtype", "float32") == "float32"]
    return match[-1] if match else None


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--size", default="condor")
    ap.add_argument("--seeds", type=int_list, default=[1, 64])
    ap.add_argument("--data", default=None, help="dataset spec (default: LASA Sshape for condor, two_goals else)")
    ap.add_argument("--rates", default=None, metavar="DEVICE",
                    help="also convert the newest float32 seed_scaling rows of this device to FLOP/s")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    config = preset(args.size, args.method).replace(select_every=0, **parse_overrides(args.set))
    spec = args.data or DEFAULT_DATA.get(args.method, GOAL_SETS[2])
    rows, residuals = [], residual_bytes(config, spec)
    for seeds in args.seeds:
        row = {"method": args.method, "size": args.size, "data": spec, "seeds": seeds,
               "remat": config.remat, "activation_dtype": config.activation_dtype, "overrides": args.set,
               **step_cost(config, spec, seeds), "residual_bytes_per_model": residuals}
        if args.rates and (rate := newest_rate(args.rates, args.method, seeds)):
            speed = rate["model_iterations_per_second"]
            row.update(rate_device=rate["device"], rate_commit=rate["commit"], model_iterations_per_second=speed,
                       achieved_tflops=round(row["flops_per_model_iteration"] * speed / 1e12, 2))
        report("step_cost", row)
        rows.append(row)
    append_table(f"Work per training iteration (`step_cost.py`, `{args.method}` at size `{args.size}`, {spec}"
                 f"{settings_suffix(args.set)})",
                 rows, ["seeds", "flops_per_model_iteration", "bytes_per_model_iteration",
                        "residual_bytes_per_model", "temp_bytes", "model_iterations_per_second", "achieved_tflops"],
                 note="XLA's cost analysis of one vmapped training iteration, per model; residual_bytes_per_model = "
                      "what one model's backward pass keeps from its forward pass (jax.vjp's residuals, before "
                      "XLA); temp_bytes = the compiled program's scratch memory for all seeds (XLA's memory "
                      "analysis; backend-dependent); achieved_tflops = FLOPs "
                      "x the newest float32 seed_scaling speed of the device given by --rates.")


if __name__ == "__main__":
    main()
