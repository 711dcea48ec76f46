"""Metrics of the continuous case: Chamfer distances between point sets in bounded memory, and how the grid's
ends spread along the contour (coverage, the largest uncovered arc, the entropy of the ends' arc positions)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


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


def largest_gap(covered) -> float:
    """The longest run of uncovered samples of a closed contour, as a fraction of its length.

    ``covered`` ``(n_points,)`` marks the samples (uniform in arc length, the contour closing from the last
    to the first) that some end lies near: 0 when every sample is covered, 1 when none is.
    """
    covered = np.asarray(covered, bool).reshape(-1)
    n = covered.size
    at = np.flatnonzero(covered)
    if at.size == 0:
        return 1.0
    runs = np.diff(np.r_[at, at[0] + n]) - 1  # uncovered samples between consecutive covered ones, wrapping
    return float(runs.max() / n)


def arc_entropy(arc_fraction, bins: int = 50) -> float:
    """Normalised entropy of where the ends sit along the contour: ``arc_fraction`` ``(n_ends,)`` in ``[0, 1)``
    (the fraction of the contour's length from its first sample), put into ``bins`` equal arcs; 1 when the
    ends spread evenly, ``log k / log bins`` when they sit on ``k`` points, NaN without ends."""
    arc_fraction = np.asarray(arc_fraction, np.float64).reshape(-1)
    arc_fraction = arc_fraction[np.isfinite(arc_fraction)]
    if arc_fraction.size == 0:
        return float("nan")
    counts = np.bincount(np.minimum((np.mod(arc_fraction, 1.0) * bins).astype(int), bins - 1), minlength=bins)
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log(p)).sum() / np.log(bins))


__all__ = ["arc_entropy", "chamfer_mean", "chamfer_squared", "largest_gap", "nearest_distances", "nearest_points"]
