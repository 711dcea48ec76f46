"""Reduced-precision matmuls emulated on any backend: every ``dot_general`` of a function sees its float32
operands rounded to bfloat16 and accumulates in float32.

That is what ``jax.default_matmul_precision("BF16_BF16_F32")`` asks of a GPU's matrix units (a product of two
bfloat16 values is exact in float32, so only the summation order can differ); the CPU backend ignores that
request and keeps float32. :func:`round_dot_operands` lets the accuracy of bfloat16 training
(``Config.matmul_precision="bfloat16_emulated"``) be measured on a CPU; it is slower, not faster.

It rewrites the function's jaxpr, so it also reaches the matmuls of a backward pass traced inside the
function (``jax.grad`` within), and of ``scan`` / ``while`` / ``cond`` bodies. Custom derivative rules met
inside are inlined (their primal computation is evaluated; differentiate outside the rewritten function
only where no such rule matters). A primitive carrying a sub-computation it does not know is an error, so no
matmul is silently left in float32.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax.extend import core as jcore

__all__ = ["round_dot_operands", "round_to_tf32"]

# Primitives whose sub-computation is evaluated in place (calls, and custom-derivative wrappers whose
# rule is no longer needed once the derivative has been traced).
_INLINED = {"pjit": "jaxpr", "jit": "jaxpr", "closed_call": "call_jaxpr", "core_call": "call_jaxpr",
            "checkpoint": "jaxpr", "remat": "jaxpr", "custom_jvp_call": "call_jaxpr",
            "custom_vjp_call": "call_jaxpr", "custom_vjp_call_jaxpr": "fun_jaxpr"}


def round_dot_operands(fun: Callable, dtype=jnp.bfloat16) -> Callable:
    """``fun`` with the float32 operands of every matmul rounded to ``dtype`` (results stay float32).
    ``dtype="tensorfloat32"``: to TF32 (float32's exponent, 10 stored mantissa bits, round to nearest even), what
    an NVIDIA GPU's default matmul precision does to its operands since Ampere."""

    def wrapped(*args):
        closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(*args)
        flat = jax.tree.leaves(args)
        out = _eval(closed.jaxpr, closed.consts, flat, dtype)
        return jax.tree.unflatten(jax.tree.structure(out_shape), out)

    return wrapped


def _round(x, dtype):
    if not (hasattr(x, "dtype") and x.dtype == jnp.float32):
        return x
    if isinstance(dtype, str) and dtype == "tensorfloat32":
        return round_to_tf32(x)
    return x.astype(dtype).astype(jnp.float32)


def round_to_tf32(x: jax.Array) -> jax.Array:
    """float32 ``x`` rounded to TF32's 10 stored mantissa bits (to nearest, ties to even; the exponent kept)."""
    bits = jax.lax.bitcast_convert_type(x, jnp.uint32)
    dropped = 13  # of float32's 23 stored mantissa bits
    bits = bits + jnp.uint32((1 << (dropped - 1)) - 1) + ((bits >> dropped) & jnp.uint32(1))
    rounded = jax.lax.bitcast_convert_type(bits & jnp.uint32(~((1 << dropped) - 1) & 0xFFFFFFFF), jnp.float32)
    return jnp.where(jnp.isfinite(x), rounded, x)  # infinities and NaNs as they are


def _rewrite_closed(closed: jcore.ClosedJaxpr, dtype) -> jcore.ClosedJaxpr:
    """The same computation as a new closed jaxpr, its matmuls rounded."""
    avals = [jax.ShapeDtypeStruct(v.aval.shape, v.aval.dtype) for v in closed.jaxpr.invars]
    return jax.make_jaxpr(lambda *a: _eval(closed.jaxpr, closed.consts, a, dtype))(*avals)


def _eval(jaxpr: jcore.Jaxpr, consts, args, dtype) -> list:
    env: dict[Any, Any] = {}

    def read(v):
        return v.val if isinstance(v, jcore.Literal) else env[v]

    for v, x in zip(jaxpr.constvars, consts):
        env[v] = x
    for v, x in zip(jaxpr.invars, args):
        env[v] = x
    for eqn in jaxpr.eqns:
        invals = [read(v) for v in eqn.invars]
        name = eqn.primitive.name
        params = dict(eqn.params)
        if name == "dot_general":
            outvals = eqn.primitive.bind(*[_round(x, dtype) for x in invals], **params)
        elif name in _INLINED and _INLINED[name] in params:
            sub = params[_INLINED[name]]
            if isinstance(sub, jcore.ClosedJaxpr):
                outvals = _eval(sub.jaxpr, sub.consts, invals, dtype)
            else:
                outvals = _eval(sub, [], invals, dtype)
        elif name == "scan":
            params["jaxpr"] = _rewrite_closed(params["jaxpr"], dtype)
            outvals = eqn.primitive.bind(*invals, **params)
        elif name == "while":
            params["cond_jaxpr"] = _rewrite_closed(params["cond_jaxpr"], dtype)
            params["body_jaxpr"] = _rewrite_closed(params["body_jaxpr"], dtype)
            outvals = eqn.primitive.bind(*invals, **params)
        elif name == "cond":
            params["branches"] = tuple(_rewrite_closed(b, dtype) for b in params["branches"])
            outvals = eqn.primitive.bind(*invals, **params)
        elif any(True for _ in jcore.jaxprs_in_params(params)):
            raise NotImplementedError(f"round_dot_operands: primitive {name!r} carries a sub-computation this "
                                      f"rewrite does not know; its matmuls would stay in float32")
        else:
            outvals = eqn.primitive.bind(*invals, **params)
        if not eqn.primitive.multiple_results:
            outvals = [outvals]
        for v, x in zip(eqn.outvars, outvals):
            if not isinstance(v, jcore.DropVar):
                env[v] = x
    return [read(v) for v in jaxpr.outvars]
