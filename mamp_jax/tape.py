"""Deferred weight gradients: one large matmul per weight instead of one small one per network pass.

Backpropagation through an unrolled rollout computes, for every dense layer and every step, both the
input cotangent ``delta @ W.T`` (on the critical path from the last step back to the first) and the weight
cotangent ``x.T @ delta`` (off it, but on a GPU still one more small kernel in the same stream). At
CONDOR's sizes (batch 250, width 300, 15-step windows) the step is bound by the number of kernels, not
by arithmetic, so :func:`deferred_grad` moves every weight cotangent out of the backward pass:

* each tapped dense layer computes ``x @ stop_gradient(W) + stop_gradient(b) + tap`` and each tapped
  LayerNorm ``n * stop_gradient(scale) + stop_gradient(bias) + tap``, where ``tap`` is a zero array that is
  an input of the differentiated function, and the layer input ``x`` (or the normalised ``n``) is kept;
* ``jax.grad`` with respect to the taps returns the cotangent ``delta`` of every layer's output, per use;
* after the backward pass the weight gradients are ``concat(x).T @ concat(delta)`` (one matmul per weight,
  over all its uses), ``sum(delta)`` for biases, ``sum(n * delta)`` for LayerNorm scales.

The result equals ``jax.grad`` of the same loss (the same sum, reordered). The tape is an explicit
trace-time recorder: :func:`deferred_grad` takes a function that builds the loss from a :class:`Tape`, and
the loss's networks get it as ``nn.Layers(tape=...)``; nothing of it exists in the compiled program. A
tapped layer must not run inside a ``lax`` loop body (its tap would be shared by all iterations; the saved
input would leak the loop's tracer, which JAX reports as an error), so a tapped loss unrolls its rollouts in
Python (``rollout(..., unroll="python")``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from .nn import layer_normalize

NARROW = 4
"""The default ``narrow`` of :class:`Tape`: a tapped dense layer with at most this many inputs or outputs (the
task-space ends of the encoder and decoder: 2 or 3 coordinates) is computed as broadcast products and sums
instead of a matmul."""


class Tape:
    """Trace-time recorder of one tapped loss. ``taps is None``: record shapes only (the
    :func:`jax.eval_shape` pass). ``narrow``: see :data:`NARROW` (0: every layer a matmul)."""

    def __init__(self, taps=None, narrow: int = NARROW):
        self.taps = taps
        self.narrow = narrow
        self.shapes: list[jax.ShapeDtypeStruct] = []
        self.saved: list[jax.Array] = []
        self.records: list[tuple[tuple[str, ...], str]] = []

    def add(self, out, saved, path: tuple[str, ...], kind: str):
        i = len(self.records)
        self.records.append((path, kind))
        if self.taps is None:
            self.shapes.append(jax.ShapeDtypeStruct(out.shape, out.dtype))
            return out
        if i >= len(self.taps) or self.taps[i].shape != out.shape:
            raise RuntimeError(f"tape: the tapped pass differs from the recording pass (use {i}, shape {out.shape})")
        self.saved.append(saved)
        return out + self.taps[i]

    def dense_layer(self, params, x, path: tuple[str, ...], width: int, last: bool = False):
        """``x @ kernel + bias`` of a Flax ``Dense`` parameter dict (``width`` output features), tapped."""
        kernel, bias = jax.lax.stop_gradient((params["kernel"], params["bias"]))
        return self.add(narrow_matmul(x, kernel, self.narrow) + bias, x, path, "dense")

    def norm_layer(self, params, x, path: tuple[str, ...]):
        """Flax ``LayerNorm`` of ``x`` with its parameter dict, the affine part tapped."""
        normalized = layer_normalize(x)
        scale, bias = jax.lax.stop_gradient((params["scale"], params["bias"]))
        return self.add(normalized * scale + bias, normalized, path, "affine")


def narrow_matmul(x, kernel, narrow: int = NARROW):
    """``x @ kernel``; where a side is at most ``narrow`` wide, as a broadcast product and a sum.

    A matmul with 2 contracted or 2 output features is one more GPU kernel (and one more in the backward
    pass) whose latency costs as much as a 300-wide one; written elementwise, XLA fuses it (and its
    transpose) into the neighbouring LayerNorm/GELU kernels. Same sum, in float32.
    """
    if min(kernel.shape) <= narrow:
        return jnp.sum(x[..., :, None] * kernel, axis=-2)
    return x @ kernel


def deferred_grad(tapped_loss: Callable[[Tape], Callable], narrow: int = NARROW) -> Callable:
    """``jax.grad(loss, has_aux=True)`` with the weight gradients of tapped layers taken after the backward
    pass (see the module docstring). ``tapped_loss(tape)`` returns the loss ``(params, *args) -> (scalar,
    aux)`` whose networks record on ``tape`` (``nn.Layers(tape=tape)``); ``params`` is a dict tree whose
    tapped layers are addressed by the ``path`` their network functions pass."""

    def grad(params, *args):
        recorder = Tape(narrow=narrow)
        jax.eval_shape(lambda p: tapped_loss(recorder)(p, *args), params)
        taps = [jnp.zeros(s.shape, s.dtype) for s in recorder.shapes]
        records: list = []

        def tapped(params, taps):
            tape = Tape(taps, narrow)
            value, aux = tapped_loss(tape)(params, *args)
            if len(tape.records) != len(taps):
                raise RuntimeError(f"tape: {len(tape.records)} tapped uses, {len(taps)} recorded")
            records[:] = tape.records
            return value, (aux, tape.saved)

        (g_params, g_taps), (aux, saved) = jax.grad(tapped, argnums=(0, 1), has_aux=True)(params, taps)
        return _add_deferred(g_params, records, saved, g_taps), aux

    return grad


def _add_deferred(grads, records, saved, deltas):
    """``grads`` plus, for every tapped parameter, its gradient over all its uses (one matmul each)."""
    groups: dict[tuple[tuple[str, ...], str], list[int]] = {}
    for i, key in enumerate(records):
        groups.setdefault(key, []).append(i)
    grads = jax.tree.map(lambda g: g, grads)  # a fresh tree of dicts to write into
    for (path, kind), uses in groups.items():
        inputs, delta = _rows([saved[i] for i in uses]), _rows([deltas[i] for i in uses])
        node = _node(grads, path)
        if kind == "dense":
            node["kernel"] = node["kernel"] + inputs.T @ delta
            node["bias"] = node["bias"] + jnp.sum(delta, axis=0)
        else:
            node["scale"] = node["scale"] + jnp.sum(inputs * delta, axis=0)
            node["bias"] = node["bias"] + jnp.sum(delta, axis=0)
    return grads


def _rows(arrays):
    """The arrays' leading axes flattened and concatenated: ``(sum of rows, features)``."""
    return jnp.concatenate([a.reshape(-1, a.shape[-1]) for a in arrays], axis=0)


def _node(tree: Any, path: tuple[str, ...]):
    for name in path:
        tree = tree[name]
    return tree
