"""Metrics of the continuous case: Chamfer distances between point sets, in bounded memory."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def nearest_points(a, b, batch: int = 1024):
    """``(distance (n_a,), index (n_a,))``: for each point of ``a`` ``(n_a, dim)`` its nearest point of ``b``
    ``(n_b, dim)``.

    Computed in ``lax.map`` batches of ``batch`` points of ``a``, so memory is ``batch x n_b``, never
    ``n_a x n_b`` (a 10^4-start grid against a 10^3-point contour is fine either way; 10^6 starts are not).
    """
    a, b = jnp.asarray(a), jnp.asarray(b)

    def one(p):
        d2 = jnp.sum((b - p) ** 2, axis=-1)
        i = jnp.argmin(d2)
        return jnp.sqrt(d2[i]), i

    return jax.lax.map(one, a, batch_size=min(batch, a.shape[0]))


def nearest_distances(a, b, batch: int = 1024):
    """``(n_a,)`` distance from each point of ``a`` to its nearest point of ``b`` (see :func:`nearest_points`)."""
    return nearest_points(a, b, batch)[0]


def chamfer_squared(a, b, batch: int = 1024):
    """The thesis' symmetric Chamfer distance ``mean_a min_b |a - b|^2 + mean_b min_a |a - b|^2``
    (section 4.1.2; squared data units)."""
    return jnp.mean(nearest_distances(a, b, batch) ** 2) + jnp.mean(nearest_distances(b, a, batch) ** 2)


def chamfer_mean(a, b, batch: int = 1024):
    """``(mean_a min_b |a - b| + mean_b min_a |a - b|) / 2``: the Chamfer distance in data units."""
    return 0.5 * (jnp.mean(nearest_distances(a, b, batch)) + jnp.mean(nearest_distances(b, a, batch)))


__all__ = ["chamfer_mean", "chamfer_squared", "nearest_distances", "nearest_points"]
