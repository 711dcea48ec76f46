"""The nearest point of a closed polyline (a sampled contour) to states, and what lies along it.

Used by the anchored contour step (:mod:`mamp_jax.model`) and the contour metrics: pure functions of
``points`` ``(n_points, dim)``, the contour's samples in order (the last joined back to the first).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Projection(NamedTuple):
    """Where states land when dropped perpendicularly onto a closed polyline (leading axes as the states).

    Attributes:
        point: ``(..., dim)`` the nearest point of the polyline.
        distance: ``(...)`` the distance to it.
        segment: ``(...)`` index ``i`` of the segment ``points[i] -> points[i + 1]`` (wrapping) it lies on.
        fraction: ``(...)`` where on that segment, in ``[0, 1]``.
    """

    point: jnp.ndarray
    distance: jnp.ndarray
    segment: jnp.ndarray
    fraction: jnp.ndarray

    def arc_position(self, n_points: int):
        """``(...)`` the position along the polyline in samples, in ``[0, n_points)`` (uniform samples:
        divide by ``n_points`` for the fraction of its length)."""
        return jnp.mod(self.segment + self.fraction, n_points)


def project(z, points) -> Projection:
    """The :class:`Projection` of states ``z`` ``(..., dim)`` onto the closed polyline through ``points``.

    Every segment is tried (one pass over them, coordinate by coordinate), so the point is the exact nearest
    point of the polyline whatever its shape: sharp tips, where samples of the other side come nearer than a
    segment's own ends, included. A point on the polyline projects onto itself.
    """
    a = points
    ab = jnp.roll(points, -1, axis=0) - points  # (n_points, dim) segment i: points[i] -> points[i + 1]
    length2 = jnp.maximum(jnp.sum(ab * ab, axis=-1), 1e-30)
    # The search runs on constants: the nearest point's derivative is that of its own segment, so the backward
    # pass touches one segment per state instead of all of them. It works per coordinate on (..., n_points)
    # arrays: a trailing axis of 2 vectorises badly on a CPU (7x slower for 10 000 states x 1 000 segments).
    zs, as_, abs_ = (jax.lax.stop_gradient(v) for v in (z, a, ab))
    offsets = [zs[..., None, k] - as_[:, k] for k in range(z.shape[-1])]  # dim x (..., n_points)
    t = jnp.clip(sum(o * abs_[:, k] for k, o in enumerate(offsets)) / jax.lax.stop_gradient(length2), 0.0, 1.0)
    d2 = sum((o - t * abs_[:, k]) ** 2 for k, o in enumerate(offsets))  # (..., n_points)
    segment = jnp.argmin(d2, axis=-1)
    start, direction = a[segment], ab[segment]
    fraction = jnp.clip(jnp.sum((z - start) * direction, axis=-1) / length2[segment], 0.0, 1.0)
    point = start + fraction[..., None] * direction
    return Projection(point, jnp.linalg.norm(z - point, axis=-1), segment, fraction)


def tangents(points):
    """``(n_points, dim)`` unit tangents of the closed polyline at its samples (central differences)."""
    forward = jnp.roll(points, -1, axis=0) - jnp.roll(points, 1, axis=0)
    return forward / jnp.maximum(jnp.linalg.norm(forward, axis=-1, keepdims=True), 1e-30)


def segment_directions(points):
    """``(n_points, dim)`` unit directions of the segments ``points[i] -> points[i + 1]`` (wrapping)."""
    along = jnp.roll(points, -1, axis=0) - points
    return along / jnp.maximum(jnp.linalg.norm(along, axis=-1, keepdims=True), 1e-30)


def segment_midpoints(points):
    """``(n_points, dim)`` the middle of each segment ``points[i] -> points[i + 1]`` (wrapping)."""
    return 0.5 * (points + jnp.roll(points, -1, axis=0))


__all__ = ["Projection", "project", "segment_directions", "segment_midpoints", "tangents"]
