"""Similarity metrics between curves: RMSE, DTW, discrete Fréchet and Chamfer distances.

All functions are pure, work under :func:`jax.jit` and :func:`jax.vmap`, and use static shapes.
Variable-length (edge-padded) curves are supported through optional ``len_*`` arguments that
mask the padded points, so batches of demonstrations with different lengths stay vmappable.

DTW and Fréchet share one dynamic program, evaluated as an anti-diagonal wavefront: cells
``(i, j)`` with the same ``k = i + j`` depend only on the diagonals ``k - 1`` and ``k - 2``,
so each diagonal is computed as one vectorised step of a :func:`jax.lax.scan` over the
``Ta + Tb - 1`` diagonals (``O(Ta + Tb)`` sequential steps of ``O(Ta * dim)`` work each).
Point costs are Euclidean norms of explicit differences (no ``|a|^2 + |b|^2 - 2 a.b`` or
prefix-sum tricks), so float32 results match float64 references to about ``1e-6`` relative.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

Array = jax.Array
ArrayLike = jax.typing.ArrayLike

__all__ = [
    "rmse",
    "dtw",
    "frechet",
    "chamfer",
    "rmse_batch",
    "dtw_batch",
    "frechet_batch",
    "curve_metrics",
]


def _float_dtype(*xs: Array) -> jnp.dtype:
    """Floating dtype the metrics are computed in (at least float32)."""
    return jnp.result_type(*(x.dtype for x in xs), jnp.float32)


def _safe_norm(x: Array) -> Array:
    """Euclidean norm over the last axis with a finite gradient at ``x = 0``.

    Parameters
    ----------
    x : Array, shape ``(..., dim)``

    Returns
    -------
    Array, shape ``(...)``
    """
    sq = jnp.sum(jnp.square(x), axis=-1)
    nonzero = sq > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)


def _shift_down(x: Array, fill: Array) -> Array:
    """``y[0] = fill``, ``y[i] = x[i - 1]``: moves a diagonal one row down.

    Parameters
    ----------
    x : Array, shape ``(n,)``
    fill : Array, shape ``()``

    Returns
    -------
    Array, shape ``(n,)``
    """
    return jnp.concatenate([fill[None].astype(x.dtype), x[:-1]])


def _resolve_length(length: ArrayLike | None, size: int) -> Array:
    """Number of valid points as an int32 scalar clipped to ``[1, size]``."""
    if length is None:
        return jnp.asarray(size, jnp.int32)
    return jnp.clip(jnp.asarray(length, jnp.int32), 1, size)


def _wavefront_dp(
    a: ArrayLike,
    b: ArrayLike,
    combine: Callable[[Array, Array], Array],
    len_a: ArrayLike | None = None,
    len_b: ArrayLike | None = None,
) -> Array:
    """Alignment dynamic program shared by DTW and the discrete Fréchet distance.

    Computes ``D[i, j] = combine(c[i, j], min(D[i-1, j], D[i, j-1], D[i-1, j-1]))`` with
    ``c[i, j] = ||a[i] - b[j]||`` and ``D[0, 0] = c[0, 0]``, and returns
    ``D[len_a - 1, len_b - 1]``. Cells outside the grid or beyond the valid lengths are
    ``+inf``. The diagonal ``k = i + j`` is stored indexed by the row ``i`` (shape ``(Ta,)``);
    its predecessors are ``D[i-1, j]`` = previous diagonal shifted one row down,
    ``D[i, j-1]`` = previous diagonal and ``D[i-1, j-1]`` = the diagonal before, shifted.

    Parameters
    ----------
    a : ArrayLike, shape ``(Ta, dim)``
    b : ArrayLike, shape ``(Tb, dim)``
    combine : callable ``(cost, best_predecessor) -> value``, elementwise on ``(Ta,)``
        ``jnp.add`` gives DTW, ``jnp.maximum`` the discrete Fréchet distance. It must map a
        predecessor of ``0`` to the cost itself (for the start cell) and ``+inf`` to ``+inf``.
    len_a, len_b : ArrayLike or None, shape ``()``, int
        Number of leading valid points of ``a`` / ``b`` (default: all).

    Returns
    -------
    Array, shape ``()``
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    dtype = _float_dtype(a, b)
    a = a.astype(dtype)
    b = b.astype(dtype)
    ta, tb = a.shape[0], b.shape[0]
    la = _resolve_length(len_a, ta)
    lb = _resolve_length(len_b, tb)
    rows = jnp.arange(ta)
    inf = jnp.array(jnp.inf, dtype)
    last_diag = la + lb - 2

    def step(carry, k):
        prev, prev2, result = carry  # diagonals k-1 and k-2, shape (ta,)
        cols = k - rows
        valid = (cols >= 0) & (cols < lb) & (rows < la)
        cost = _safe_norm(a - b[jnp.clip(cols, 0, tb - 1)])
        up = _shift_down(prev, inf)
        left = prev
        # Virtual cell (-1, -1) = 0 seeds the start cell (0, 0) on the first diagonal.
        diag = _shift_down(prev2, jnp.where(k == 0, jnp.zeros((), dtype), inf))
        best = jnp.minimum(jnp.minimum(up, left), diag)
        cur = jnp.where(valid, combine(cost, best), inf)
        result = jnp.where(k == last_diag, cur[la - 1], result)
        return (cur, prev, result), None

    init = (jnp.full((ta,), inf), jnp.full((ta,), inf), inf)
    (_, _, result), _ = jax.lax.scan(step, init, jnp.arange(ta + tb - 1))
    return result


def rmse(a: ArrayLike, b: ArrayLike, length: ArrayLike | None = None) -> Array:
    """Root-mean-square per-point Euclidean error between two time-aligned curves.

    ``sqrt(mean_t ||a_t - b_t||^2)``, which equals
    ``sqrt(dim * similaritymeasures.mse(a, b))``.

    Parameters
    ----------
    a, b : ArrayLike, shape ``(T, dim)``
    length : ArrayLike or None, shape ``()``, int
        Only the first ``length`` points enter the mean (default: all ``T``).

    Returns
    -------
    Array, shape ``()``
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    dtype = _float_dtype(a, b)
    err2 = jnp.sum(jnp.square(a.astype(dtype) - b.astype(dtype)), axis=-1)
    if length is None:
        return jnp.sqrt(jnp.mean(err2))
    n = _resolve_length(length, err2.shape[0])
    mask = jnp.arange(err2.shape[0]) < n
    return jnp.sqrt(jnp.sum(jnp.where(mask, err2, 0.0)) / n.astype(dtype))


def dtw(
    a: ArrayLike,
    b: ArrayLike,
    len_a: ArrayLike | None = None,
    len_b: ArrayLike | None = None,
) -> Array:
    """Dynamic time warping distance with Euclidean point cost.

    ``D[i, j] = c[i, j] + min(D[i-1, j], D[i, j-1], D[i-1, j-1])``, result
    ``D[len_a - 1, len_b - 1]``; equals ``similaritymeasures.dtw(a, b)[0]``.

    Parameters
    ----------
    a : ArrayLike, shape ``(Ta, dim)``
    b : ArrayLike, shape ``(Tb, dim)``
    len_a, len_b : ArrayLike or None, shape ``()``, int
        Number of leading valid points of each curve; the rest (e.g. edge padding) is ignored.

    Returns
    -------
    Array, shape ``()``
    """
    return _wavefront_dp(a, b, jnp.add, len_a, len_b)


def frechet(
    a: ArrayLike,
    b: ArrayLike,
    len_a: ArrayLike | None = None,
    len_b: ArrayLike | None = None,
) -> Array:
    """Discrete Fréchet distance with Euclidean point cost.

    ``F[i, j] = max(c[i, j], min(F[i-1, j], F[i, j-1], F[i-1, j-1]))``, result
    ``F[len_a - 1, len_b - 1]``; equals ``similaritymeasures.frechet_dist(a, b)``.

    Parameters
    ----------
    a : ArrayLike, shape ``(Ta, dim)``
    b : ArrayLike, shape ``(Tb, dim)``
    len_a, len_b : ArrayLike or None, shape ``()``, int
        Number of leading valid points of each curve; the rest (e.g. edge padding) is ignored.

    Returns
    -------
    Array, shape ``()``
    """
    return _wavefront_dp(a, b, jnp.maximum, len_a, len_b)


def chamfer(a: ArrayLike, b: ArrayLike) -> Array:
    """Symmetric Chamfer distance between two point sets.

    ``0.5 * (mean_i min_j ||a_i - b_j|| + mean_j min_i ||a_i - b_j||)``.

    Parameters
    ----------
    a : ArrayLike, shape ``(Na, dim)``
    b : ArrayLike, shape ``(Nb, dim)``

    Returns
    -------
    Array, shape ``()``
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    dtype = _float_dtype(a, b)
    d = _safe_norm(a.astype(dtype)[:, None, :] - b.astype(dtype)[None, :, :])  # (Na, Nb)
    return 0.5 * (jnp.mean(jnp.min(d, axis=1)) + jnp.mean(jnp.min(d, axis=0)))


def _batch_lengths(length: ArrayLike | None, n: int, size: int) -> Array:
    """Per-pair lengths, shape ``(n,)``; ``None`` means all ``size`` points."""
    if length is None:
        return jnp.full((n,), size, jnp.int32)
    return jnp.broadcast_to(jnp.asarray(length, jnp.int32), (n,))


def _over_pairs(metric, a, b, len_a, len_b) -> Array:
    """``metric(a_i, b_i, len_a_i, len_b_i)`` vmapped over the leading axis of ``a``/``b``."""
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    n = a.shape[0]
    return jax.vmap(metric)(a, b, _batch_lengths(len_a, n, a.shape[1]), _batch_lengths(len_b, n, b.shape[1]))


def rmse_batch(a: ArrayLike, b: ArrayLike, lengths: ArrayLike | None = None) -> Array:
    """:func:`rmse` over a batch of curve pairs.

    Parameters
    ----------
    a, b : ArrayLike, shape ``(n, T, dim)``
    lengths : ArrayLike or None, shape ``(n,)``, int
        Valid leading points of each pair (default: all).

    Returns
    -------
    Array, shape ``(n,)``
    """
    a = jnp.asarray(a)
    n, t = a.shape[:2]
    return jax.vmap(rmse)(a, b, _batch_lengths(lengths, n, t))


def dtw_batch(
    a: ArrayLike,
    b: ArrayLike,
    len_a: ArrayLike | None = None,
    len_b: ArrayLike | None = None,
) -> Array:
    """:func:`dtw` over a batch of curve pairs.

    Parameters
    ----------
    a : ArrayLike, shape ``(n, Ta, dim)``
    b : ArrayLike, shape ``(n, Tb, dim)``
    len_a, len_b : ArrayLike or None, shape ``(n,)``, int
        Valid leading points of each curve (default: all).

    Returns
    -------
    Array, shape ``(n,)``
    """
    return _over_pairs(dtw, a, b, len_a, len_b)


def frechet_batch(
    a: ArrayLike,
    b: ArrayLike,
    len_a: ArrayLike | None = None,
    len_b: ArrayLike | None = None,
) -> Array:
    """:func:`frechet` over a batch of curve pairs; shapes and lengths as in :func:`dtw_batch`."""
    return _over_pairs(frechet, a, b, len_a, len_b)


def curve_metrics(
    reproductions: ArrayLike,
    demos: ArrayLike,
    lengths: ArrayLike | None = None,
) -> dict[str, Array]:
    """RMSE, DTW and Fréchet distance between each reproduction and its demonstration.

    The reproductions are assumed time-aligned with the demonstrations (same start, same
    number of steps), so ``lengths`` truncates both curves of a pair: RMSE averages over the
    first ``lengths[i]`` points and DTW / Fréchet ignore the points beyond them.

    Parameters
    ----------
    reproductions : ArrayLike, shape ``(n, T, dim)``
    demos : ArrayLike, shape ``(n, T, dim)``
        Demonstrations, edge-padded beyond their lengths.
    lengths : ArrayLike or None, shape ``(n,)``, int
        Number of real points of each demonstration (default: all ``T``).

    Returns
    -------
    dict with keys ``"rmse"``, ``"dtw"``, ``"frechet"``, each an Array of shape ``(n,)``.
    """
    reproductions = jnp.asarray(reproductions)
    demos = jnp.asarray(demos)
    n, t = demos.shape[:2]
    lens = _batch_lengths(lengths, n, t)
    return {
        "rmse": rmse_batch(reproductions, demos, lens),
        "dtw": dtw_batch(reproductions, demos, lens, lens),
        "frechet": frechet_batch(reproductions, demos, lens, lens),
    }
