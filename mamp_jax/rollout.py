"""Fixed-step Euler rollouts of a step function ``x_next = step(x)`` with ``lax`` loops."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

PYTHON = "python"
"""``unroll=PYTHON``: the loop written out in Python, for steps that must not run in a ``lax`` loop body (a
:mod:`~mamp_jax.tape`'s tapped layers); the compiled program is the same as with ``unroll=True``."""


def rollout(step: Callable, x0, n_steps: int, unroll: int | bool | str = 1):
    """Trajectory ``(n_steps + 1, *x0.shape)`` starting with ``x0`` (any leading batch axes); ``unroll`` as
    :func:`jax.lax.scan`'s, or :data:`PYTHON`."""
    if unroll == PYTHON:
        xs = [x0]
        for _ in range(n_steps):
            xs.append(step(xs[-1]))
        return jnp.stack(xs)

    def body(x, _):
        x_next = step(x)
        return x_next, x_next

    _, xs = jax.lax.scan(body, x0, None, length=n_steps, unroll=unroll)
    return jnp.concatenate([x0[None], xs], axis=0)


def final_state(step: Callable, x0, n_steps: int):
    """``step`` applied ``n_steps`` times to ``x0``, keeping only the last state (O(1) memory)."""
    return jax.lax.fori_loop(0, n_steps, lambda _, x: step(x), x0)
