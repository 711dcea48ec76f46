"""How far each reduced-precision training setting moves one training gradient from float32's, on any backend.

Usage: ``python benchmarks/gradient_error.py [--method condor] [--size condor] [--data lasa:Sshape]
[--after 0,2000] [--variants tf32_matmuls,bf16_layers,fp16_layers,...]``.

For each ``--after N`` the model is first trained ``N`` iterations at float32 (0: at initialisation; later the
loss and its cotangents are smaller, where float16's narrow range bites), then the gradient of one training
loss (same key, same batch) is taken in float32 and in each variant; the row is the relative error
``|g - g_float32| / |g_float32|`` over all parameters. The variants: ``tf32_matmuls`` / ``bf16_matmuls``
(every matmul operand rounded to TF32 / bfloat16, float32 accumulation: :mod:`mamp_jax.emulate`, what a
GPU's matrix units do at ``matmul_precision`` ``default`` / ``bfloat16``); ``bf16_layers``, ``bf16_hidden``,
``fp16_layers``, ``fp16_hidden`` (``Config.activation_dtype``; float16 with ``Config.loss_scale``, fixed
here); ``fp16_unscaled`` (float16 layers without a loss scale); ``bf16_stored`` (``Config.remat="bfloat16"``).
On a CPU this is the accuracy side of the GPU's precision options without a GPU: XLA's CPU backend computes
bfloat16 and float16 layers in those dtypes too. Prints JSON rows, appends them to ``results.jsonl`` and a
table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from _common import append_table, benchmark_dataset, int_list, report, settings_suffix
from train_sweep import DEFAULT_DATA, GOAL_SETS

from mamp_jax import nn
from mamp_jax.config import parse_overrides, preset
from mamp_jax.emulate import round_dot_operands
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.training import make_trainer

VARIANTS = ("tf32_matmuls", "bf16_matmuls", "bf16_layers", "bf16_hidden", "fp16_layers", "fp16_hidden",
            "fp16_unscaled", "bf16_stored")
_LAYERS = {"bf16_layers": (jnp.bfloat16, None), "bf16_hidden": (jnp.bfloat16, jnp.float32),
           "fp16_layers": (jnp.float16, None), "fp16_hidden": (jnp.float16, jnp.float32),
           "fp16_unscaled": (jnp.float16, None)}


def gradient(config, data, net, variant: str | None):
    """The float32 gradient of one training loss of ``config`` at ``net`` under ``variant`` (None: float32)."""
    layers, last = _LAYERS.get(variant, (None, None))
    method = make_method(config.replace(remat="bfloat16") if variant == "bf16_stored" else config,
                         data.demos.shape[-1], nn.Layers(layers, last))
    stats = stats_from_dataset(data)
    scale = config.loss_scale if variant in ("fp16_layers", "fp16_hidden") else 1.0

    def loss(net):
        return method.loss(net, stats, jax.random.key(1), data, 0)[0] * scale

    grad = jax.grad(loss)
    if variant in ("tf32_matmuls", "bf16_matmuls"):
        grad = round_dot_operands(grad, "tensorfloat32" if variant == "tf32_matmuls" else jnp.bfloat16)
    return jax.tree.map(lambda g: g / scale, jax.jit(grad)(net))


def relative_error(grad, reference) -> float:
    flat = lambda t: jnp.concatenate([x.ravel() for x in jax.tree.leaves(t)])  # noqa: E731
    a, b = flat(grad), flat(reference)
    return float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b)) if bool(jnp.all(jnp.isfinite(a))) else float("nan")


def trained_net(config, data, iterations: int):
    """The float32 network after ``iterations`` training steps (seed 0), as training has it."""
    trainer = make_trainer(config.replace(activation_dtype="float32", remat="off"), data.demos.shape[-1])
    state = trainer.init(jax.random.key(0), data)
    if iterations:
        state, _ = jax.jit(lambda s: trainer.run(s, data, iterations))(state)
    return state.net


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="condor")
    ap.add_argument("--size", default="condor")
    ap.add_argument("--data", default=None, help="dataset spec (default: LASA Sshape for condor, two_goals else)")
    ap.add_argument("--after", type=int_list, default=[0], help="float32 training iterations before the gradient")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"--variants: unknown {', '.join(unknown)} (valid: {', '.join(VARIANTS)})")

    config = preset(args.size, args.method).replace(select_every=0, **parse_overrides(args.set))
    spec = args.data or DEFAULT_DATA.get(args.method, GOAL_SETS[2])
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, spec).dataset)
    rows = []
    for after in args.after:
        net = trained_net(config, data, after)
        reference = gradient(config, data, net, None)
        row = {"method": args.method, "size": args.size, "data": spec, "after_iterations": after,
               "loss_scale": config.loss_scale, "overrides": args.set,
               **{v: relative_error(gradient(config, data, net, v), reference) for v in variants}}
        report("gradient_error", row)
        rows.append(row)
    append_table(f"Gradient error of the precision options (`gradient_error.py`, `{args.method}` at size "
                 f"`{args.size}`, {spec}{settings_suffix(args.set)})", rows, ["after_iterations", *variants],
                 note="|g - g_float32| / |g_float32| of one training gradient (same key and batch), after "
                      "after_iterations float32 training steps; float16 layers with a fixed loss scale of "
                      f"{config.loss_scale:g} (fp16_unscaled: none).")


if __name__ == "__main__":
    main()
