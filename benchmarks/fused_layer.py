"""Is one hand-written kernel per hidden layer faster than XLA's two? A probe for issue #8's 64-seed target.

Usage: ``python benchmarks/fused_layer.py [--seeds 1,32,64] [--rows 250] [--width 300] [--layers 14]
[--blocks 32x32,64x32x8]``.

The networks' hidden layer is Dense -> LayerNorm -> GELU. XLA compiles it to two kernels (the GEMM, then
one fusion of bias, normalisation, GELU and padding), and the kernel profiles of the 64-seed ``multi_condor`` step
(RESULTS.md, "Kernel profiles") find it bound by its kernels' memory traffic, not by launches. This script
times a chain of ``--layers`` dependent layers (the same weights applied again and again, as an Euler rollout
applies its networks), ``--seeds`` models vmapped, float16 activations with float32 accumulation and
statistics, three ways: XLA on the model's own shapes, XLA on the padded shapes the kernel needs (Triton
blocks are powers of two: ``width`` 300 -> 512), and the Pallas kernel below, which does the layer in one
kernel (GEMM over K-blocks into a float32 accumulator, then bias, LayerNorm over the valid columns, GELU),
and the same for a training step's forward and backward pass (the backward as two kernels: one per block of
rows that recomputes the layer and gives ``dx``, one for the weight gradient). If the kernels are not
clearly faster than XLA's at 32-64 seeds, putting them into the networks is not worth it.
On a CPU the kernel runs in Pallas' interpreter (a correctness check, not a timing). Prints JSON rows and
appends them to ``results.jsonl`` and a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import functools
import traceback

import jax
import jax.numpy as jnp
import numpy as np
from _common import append_table, compile_and_time, int_list, report
from jax.experimental import pallas as pl

EPSILON = 1e-6  # Flax LayerNorm's


def _gelu(y):
    return jax.nn.gelu(y, approximate=True)  # Flax's nn.gelu default


def _normalized(h, n_valid: int):
    """``(valid, normalized, rstd)`` of float32 pre-activations ``h (..., N)`` over their ``n_valid`` real
    columns (the rest is padding: left out of the statistics, 0 in ``normalized``)."""
    valid = jax.lax.broadcasted_iota(jnp.int32, (1, h.shape[-1]), 1) < n_valid
    h = jnp.where(valid, h, 0.0)
    centred = jnp.where(valid, h - jnp.sum(h, axis=-1, keepdims=True) / n_valid, 0.0)
    rstd = jax.lax.rsqrt(jnp.sum(centred * centred, axis=-1, keepdims=True) / n_valid + EPSILON)
    return valid, centred * rstd, rstd


def _activated(valid, normalized, gamma, beta, dtype):
    """GELU of the scaled and shifted normalized pre-activations, 0 in the padding, as ``dtype``."""
    y = normalized * gamma.astype(jnp.float32) + beta.astype(jnp.float32)
    return jnp.where(valid, _gelu(y), 0.0).astype(dtype)


def reference_layer(x, w, b, gamma, beta, n_valid: int | None = None):
    """``gelu(layernorm(x @ w + b))`` for each seed: ``x (S, R, K)``, ``w (S, K, N)``, the rest ``(S, 1, N)``;
    the GEMM accumulates and the statistics are taken in float32; the result has ``x``'s dtype. With
    ``n_valid``, the columns from ``n_valid`` on are padding: left out of the statistics and set to 0."""
    h = jnp.einsum("srk,skn->srn", x, w, preferred_element_type=jnp.float32) + b.astype(jnp.float32)
    valid, normalized, _ = _normalized(h, h.shape[-1] if n_valid is None else n_valid)
    return _activated(valid, normalized, gamma, beta, x.dtype)


def _gemm(x_ref, w_ref, b_ref, block_k: int):
    """``x @ w + b`` of the kernel's blocks, accumulated in float32 over blocks of ``block_k`` of K."""
    rows, k_total = x_ref.shape

    def accumulate(i, acc):
        start = pl.multiple_of(i * block_k, block_k)
        return acc + jnp.dot(x_ref[:, pl.ds(start, block_k)], w_ref[pl.ds(start, block_k), :],
                             preferred_element_type=jnp.float32)

    acc = jax.lax.fori_loop(0, k_total // block_k, accumulate, jnp.zeros((rows, w_ref.shape[-1]), jnp.float32))
    return acc + b_ref[...].astype(jnp.float32)


def _layer_kernel(x_ref, w_ref, b_ref, g_ref, beta_ref, o_ref, *, n_valid: int, block_k: int):
    valid, normalized, _ = _normalized(_gemm(x_ref, w_ref, b_ref, block_k), n_valid)
    o_ref[...] = _activated(valid, normalized, g_ref[...], beta_ref[...], o_ref.dtype)


def _backward_rows_kernel(x_ref, w_ref, b_ref, g_ref, beta_ref, dy_ref, dx_ref, dh_ref, dg_ref, dbeta_ref, *,
                          n_valid: int, block_k: int):
    """For one block of rows: the pre-activations again (GEMM, LayerNorm), then the cotangents through GELU
    and LayerNorm (``dh``), ``dx = dh @ w^T``, and this block's sums for the LayerNorm scale and offset."""
    valid, normalized, rstd = _normalized(_gemm(x_ref, w_ref, b_ref, block_k), n_valid)
    gamma = g_ref[...].astype(jnp.float32)
    _, gelu_vjp = jax.vjp(_gelu, normalized * gamma + beta_ref[...].astype(jnp.float32))
    dz = jnp.where(valid, gelu_vjp(dy_ref[...].astype(jnp.float32))[0], 0.0)
    dg_ref[...] = jnp.sum(dz * normalized, axis=0, keepdims=True)
    dbeta_ref[...] = jnp.sum(dz, axis=0, keepdims=True)
    dn = dz * gamma
    dh = rstd * (dn - jnp.sum(dn, axis=-1, keepdims=True) / n_valid
                 - normalized * jnp.sum(dn * normalized, axis=-1, keepdims=True) / n_valid)
    dh = jnp.where(valid, dh, 0.0).astype(dh_ref.dtype)
    dh_ref[...] = dh

    def store_dx(i, carry):
        start = pl.multiple_of(i * block_k, block_k)
        w_block = w_ref[pl.ds(start, block_k), :]  # (block_k, N): dh @ w_block^T
        dx_ref[:, pl.ds(start, block_k)] = jax.lax.dot_general(
            dh, w_block, (((1,), (1,)), ((), ())), preferred_element_type=jnp.float32).astype(dx_ref.dtype)
        return carry

    jax.lax.fori_loop(0, x_ref.shape[-1] // block_k, store_dx, 0)


def _weight_grad_kernel(x_ref, dh_ref, dw_ref, *, block_rows: int):
    """``dw = x^T @ dh`` for one block of K, summed over all rows in blocks of ``block_rows``."""
    rows, block_k = x_ref.shape

    def accumulate(i, acc):
        start = pl.multiple_of(i * block_rows, block_rows)
        return acc + jax.lax.dot_general(x_ref[pl.ds(start, block_rows), :], dh_ref[pl.ds(start, block_rows), :],
                                         (((0,), (0,)), ((), ())), preferred_element_type=jnp.float32)

    acc = jax.lax.fori_loop(0, rows // block_rows, accumulate, jnp.zeros((block_k, dh_ref.shape[-1]), jnp.float32))
    dw_ref[...] = acc.astype(dw_ref.dtype)


def _call_options(interpret):
    """``pallas_call``'s keywords: ``interpret`` is ``True`` (Pallas' interpreter), ``False`` (Triton's
    defaults) or a number of warps per program (Triton)."""
    if interpret is True or interpret is False:
        return {"interpret": interpret}
    from jax.experimental.pallas import triton as plgpu

    return {"compiler_params": plgpu.CompilerParams(num_warps=int(interpret))}


def _check_blocks(x, w, block_rows: int, block_k: int):
    seeds, rows, k_total = x.shape
    width = w.shape[-1]
    if rows % block_rows or k_total % block_k or w.shape[:2] != (seeds, k_total) or width & (width - 1):
        raise ValueError(f"fused_layer: x {x.shape} and w {w.shape} do not fit blocks of {block_rows} rows and "
                         f"{block_k} columns with a power-of-two width")


def _vector_spec(width: int):
    return pl.BlockSpec((None, 1, width), lambda s, r: (s, 0, 0))


def _forward(n_valid, block_rows, block_k, interpret, x, w, b, gamma, beta):
    seeds, rows, k_total = x.shape
    width = w.shape[-1]
    return pl.pallas_call(
        functools.partial(_layer_kernel, n_valid=n_valid, block_k=block_k),
        out_shape=jax.ShapeDtypeStruct((seeds, rows, width), x.dtype),
        grid=(seeds, rows // block_rows),
        in_specs=[pl.BlockSpec((None, block_rows, k_total), lambda s, r: (s, r, 0)),
                  pl.BlockSpec((None, k_total, width), lambda s, r: (s, 0, 0))] + [_vector_spec(width)] * 3,
        out_specs=pl.BlockSpec((None, block_rows, width), lambda s, r: (s, r, 0)),
        **_call_options(interpret),
    )(x, w, b, gamma, beta)


def _backward(n_valid, block_rows, block_k, interpret, residuals, dy):
    x, w, b, gamma, beta = residuals
    seeds, rows, k_total = x.shape
    width = w.shape[-1]
    row_blocks = rows // block_rows
    rows_spec = lambda cols: pl.BlockSpec((None, block_rows, cols), lambda s, r: (s, r, 0))  # noqa: E731
    partial_spec = pl.BlockSpec((None, None, 1, width), lambda s, r: (s, r, 0, 0))
    partial_shape = jax.ShapeDtypeStruct((seeds, row_blocks, 1, width), jnp.float32)
    dx, dh, dg, dbeta = pl.pallas_call(
        functools.partial(_backward_rows_kernel, n_valid=n_valid, block_k=block_k),
        out_shape=(jax.ShapeDtypeStruct(x.shape, x.dtype), jax.ShapeDtypeStruct((seeds, rows, width), x.dtype),
                   partial_shape, partial_shape),
        grid=(seeds, row_blocks),
        in_specs=[rows_spec(k_total), pl.BlockSpec((None, k_total, width), lambda s, r: (s, 0, 0))]
        + [_vector_spec(width)] * 3 + [rows_spec(width)],
        out_specs=(rows_spec(k_total), rows_spec(width), partial_spec, partial_spec),
        **_call_options(interpret),
    )(x, w, b, gamma, beta, dy)
    dw = pl.pallas_call(
        functools.partial(_weight_grad_kernel, block_rows=block_rows),
        out_shape=jax.ShapeDtypeStruct(w.shape, w.dtype),
        grid=(seeds, k_total // block_k),
        in_specs=[pl.BlockSpec((None, rows, block_k), lambda s, k: (s, 0, k)),
                  pl.BlockSpec((None, rows, width), lambda s, k: (s, 0, 0))],
        out_specs=pl.BlockSpec((None, block_k, width), lambda s, k: (s, k, 0)),
        **_call_options(interpret),
    )(x, dh)
    db = jnp.sum(dh.astype(jnp.float32), axis=1, keepdims=True)
    return (dx, dw, db.astype(b.dtype), jnp.sum(dg, axis=1).astype(gamma.dtype),
            jnp.sum(dbeta, axis=1).astype(beta.dtype))


_fused = jax.custom_vjp(_forward, nondiff_argnums=(0, 1, 2, 3))
_fused.defvjp(lambda *args: (_forward(*args), args[4:]), _backward)


def fused_layer(x, w, b, gamma, beta, *, n_valid: int, block_rows: int = 32, block_k: int = 32,
                interpret: bool | int = False):
    """:func:`reference_layer` on padded shapes as Pallas kernels: ``x (S, R, K)`` with ``R`` a multiple of
    ``block_rows`` and ``K`` of ``block_k``, ``w (S, K, N)``, ``b, gamma, beta (S, 1, N)``; ``N`` a power of
    two holding the ``n_valid`` real columns. Forward: one kernel (one program per seed and block of rows).
    Backward (``jax.custom_vjp``): one kernel per block of rows that recomputes the layer and gives ``dx``,
    the pre-activation cotangent and the LayerNorm parameters' partial sums, and one for ``dw``. ``interpret``:
    ``True`` for Pallas' interpreter, or on a GPU the number of warps per program (``False``: Triton's 4)."""
    _check_blocks(x, w, block_rows, block_k)
    return _fused(n_valid, block_rows, block_k, interpret, x, w, b, gamma, beta)


def next_power_of_two(n: int) -> int:
    return 1 << (n - 1).bit_length()


def layer_inputs(key, seeds: int, rows: int, width: int, dtype=jnp.float16):
    """Random inputs of one square layer: ``x (S, rows, width)``, ``w (S, width, width)`` at PyTorch's Linear
    scale, bias, and LayerNorm scale and offset near 1 and 0 ``(S, 1, width)``."""
    kx, kw, kb, kg, kbeta = jax.random.split(key, 5)
    bound = width**-0.5
    x = jax.random.normal(kx, (seeds, rows, width)).astype(dtype)
    w = jax.random.uniform(kw, (seeds, width, width), minval=-bound, maxval=bound).astype(dtype)
    b = jax.random.uniform(kb, (seeds, 1, width), minval=-bound, maxval=bound).astype(dtype)
    gamma = (1.0 + 0.1 * jax.random.normal(kg, (seeds, 1, width))).astype(dtype)
    beta = (0.1 * jax.random.normal(kbeta, (seeds, 1, width))).astype(dtype)
    return x, w, b, gamma, beta


def pad_inputs(inputs, rows: int, width: int):
    """The inputs zero-padded to ``rows`` rows and ``width`` columns (and ``w`` to ``width`` rows)."""
    x, w, b, gamma, beta = inputs
    pad = lambda a, r, c: jnp.pad(a, ((0, 0), (0, r - a.shape[1]), (0, c - a.shape[2])))
    return (pad(x, rows, width), pad(w, width, width), pad(b, 1, width), pad(gamma, 1, width),
            pad(beta, 1, width))


def chain(layer, layers: int):
    """``layers`` applications of ``layer`` to its own output, the weights fixed: a dependent chain."""

    def run(x, w, b, gamma, beta):
        return jax.lax.fori_loop(0, layers, lambda _, h: layer(h, w, b, gamma, beta), x)

    return jax.jit(run)


def chain_gradient(layer, layers: int):
    """The gradient of the chain's summed output with respect to its input and weights (a training step's
    forward and backward pass through ``layers`` dependent layers)."""
    run = chain(layer, layers)
    return jax.jit(jax.grad(lambda *inputs: jnp.sum(run(*inputs).astype(jnp.float32)), argnums=(0, 1, 2, 3, 4)))


def block_configs(text: str):
    """``"32x32,64x32x8"`` -> ``[(32, 32, False), (64, 32, 8)]``: rows x K per block [x warps per program]."""
    configs = []
    for item in text.split(","):
        parts = [int(v) for v in item.lower().split("x")]
        if len(parts) not in (2, 3) or min(parts) < 1:
            raise argparse.ArgumentTypeError(f"--blocks {item!r}: want ROWSxK or ROWSxKxWARPS")
        configs.append((parts[0], parts[1], parts[2] if len(parts) == 3 else False))
    return configs


def _timed(row, name, layer, given, layers, repeats):
    """Forward and train timings of one variant into ``row``; a kernel that does not compile (Triton's
    lowering) is reported as ``{name}_failure`` and the other variants still run."""
    try:
        compile_s, run_s = compile_and_time(chain(layer, layers), *given, repeats=repeats)
        _, train_s = compile_and_time(chain_gradient(layer, layers), *given, repeats=repeats)
    except Exception as error:  # noqa: BLE001 - the probe reports what failed and goes on
        traceback.print_exc()  # the whole message to stderr; its first line in the row
        row[f"{name}_failure"] = f"{type(error).__name__}: {str(error).strip().splitlines()[0][:300]}"
        return False
    row[f"{name}_us_per_layer"] = round(run_s / layers * 1e6, 2)
    row[f"{name}_compile_s"] = round(compile_s, 2)
    row[f"{name}_train_us_per_layer"] = round(train_s / layers * 1e6, 2)
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int_list, default=[1, 32, 64])
    ap.add_argument("--rows", type=int, default=250, help="states per layer call (the condor batch is 250)")
    ap.add_argument("--width", type=int, default=300, help="hidden width (the condor preset's 300)")
    ap.add_argument("--layers", type=int, default=14, help="dependent layers in one timed call")
    ap.add_argument("--blocks", type=block_configs, default=block_configs("32x32"),
                    help="kernel blocks to try, ROWSxK[xWARPS] comma-separated; the fastest is reported")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    interpreted = jax.default_backend() == "cpu"
    width = next_power_of_two(args.width)
    step = int(np.lcm.reduce([r for r, _, _ in args.blocks]))
    rows = -(-args.rows // step) * step
    kernels = {f"pallas_{r}x{k}" + (f"x{warps}" if warps else ""):
               functools.partial(fused_layer, n_valid=args.width, block_rows=r, block_k=k,
                                 interpret=True if interpreted else warps)
               for r, k, warps in args.blocks}
    table = []
    for seeds in args.seeds:
        inputs = layer_inputs(jax.random.key(seeds), seeds, args.rows, args.width)
        padded = pad_inputs(inputs, rows, width)
        row = {"seeds": seeds, "rows": args.rows, "width": args.width, "padded_rows": rows, "padded_width": width,
               "layers": args.layers, "interpreted": interpreted}
        _timed(row, "xla", reference_layer, inputs, args.layers, args.repeats)
        _timed(row, "xla_padded", functools.partial(reference_layer, n_valid=args.width), padded, args.layers,
               args.repeats)
        ran = [name for name, kernel in kernels.items()
               if _timed(row, name, kernel, padded, args.layers, args.repeats)]
        if ran and "xla_us_per_layer" in row:
            for kind in ("", "train_"):
                best = min(ran, key=lambda name: row[f"{name}_{kind}us_per_layer"])
                row[f"pallas_{kind}best"] = best
                row[f"pallas_{kind}us_per_layer"] = row[f"{best}_{kind}us_per_layer"]
                row[f"pallas_{kind}speedup"] = round(row[f"xla_{kind}us_per_layer"] / row[f"pallas_{kind}us_per_layer"],
                                                     3)
            # One layer, not the chain: float16 rounding compounds over a chain of random layers.
            want = np.asarray(reference_layer(*inputs), np.float32)
            got = np.asarray(kernels[row["pallas_best"]](*padded), np.float32)[:, :args.rows, :args.width]
            row["pallas_max_error"] = float(np.max(np.abs(got - want)))
        report("fused_layer", row)
        table.append(row)
    append_table("One hidden layer as Pallas kernels (`fused_layer.py`, float16)", table,
                 ["seeds", "rows", "width", "layers", "xla_us_per_layer", "xla_padded_us_per_layer",
                  "pallas_best", "pallas_us_per_layer", "pallas_speedup", "xla_train_us_per_layer",
                  "pallas_train_best", "pallas_train_us_per_layer", "pallas_train_speedup", "pallas_max_error",
                  "interpreted"],
                 note="us per layer in a chain of dependent layers (jit, best of the repeats; train: forward "
                      "and backward, the gradient of the summed output); the kernels on shapes padded to powers "
                      "of two, the fastest of the block configurations tried (pallas_best: rows x K [x warps]); "
                      "pallas_max_error: one layer against XLA's, float16. interpreted: Pallas' interpreter "
                      "(CPU), not a timing.")


if __name__ == "__main__":
    main()
