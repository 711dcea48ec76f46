"""Dynamic loss scaling for float16 layers (``Config.activation_dtype="float16"``).

float16 keeps 11 significant bits (bfloat16: 8), as many as the TF32 matrix units' inputs, but its range
stops at 6e-5 (normal) and 6e-8 (subnormal), below which the backward pass's cotangents of a loss near 1e-5
vanish. The loss is therefore multiplied by a power of two before the backward pass and the gradient divided
by it after (exact in binary), the standard remedy: the scale halves after a gradient with an overflow (that
step is skipped: parameters and optimizer state unchanged) and doubles after ``period`` good steps in a row.

Measured at the ``condor`` size after 2 000 float32 iterations (``benchmarks/gradient_error.py``, against
float32): float16 layers move CONDOR's gradient by 60 % and Multi-Condor's by 3.8 % (TF32 matmuls: 40 % and
2.1 %; bfloat16 layers: 119 % and 50 %), and by 83 % and 67 % without the scale.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["LossScale", "init", "scaled", "unscale", "update"]


class LossScale(NamedTuple):
    scale: jax.Array  # float32 power of two
    good_steps: jax.Array  # int32: finite gradients in a row since the last change
    skipped: jax.Array  # int32: steps skipped for a non-finite gradient, in all


def init(initial: float) -> LossScale:
    zero = jnp.zeros((), jnp.int32)
    return LossScale(jnp.asarray(initial, jnp.float32), zero, zero)


def scaled(loss_fn: Callable) -> Callable:
    """``(net, scale, *args) -> (scale * loss, aux)`` for ``loss_fn(net, *args) -> (loss, aux)``: differentiate
    it in ``net``, then :func:`unscale` the gradient."""

    def fn(net, scale, *args):
        loss, aux = loss_fn(net, *args)
        return loss * scale.astype(loss.dtype), aux

    return fn


def unscale(grads, scale: jax.Array):
    """``(grads / scale, finite)``: the gradient of the unscaled loss, and whether all of it is finite."""
    grads = jax.tree.map(lambda g: g / scale.astype(g.dtype), grads)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)]))
    return grads, finite


def update(state: LossScale, finite: jax.Array, period: int) -> LossScale:
    """The scale after a step whose gradient was ``finite`` (or not)."""
    grow = finite & (state.good_steps + 1 >= period)
    scale = jnp.where(finite, jnp.where(grow, state.scale * 2.0, state.scale), state.scale * 0.5)
    good = jnp.where(finite & ~grow, state.good_steps + 1, 0)
    return LossScale(jnp.maximum(scale, 1.0), good.astype(jnp.int32), state.skipped + (~finite).astype(jnp.int32))
