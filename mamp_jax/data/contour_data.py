"""Training data of the continuous case: a contour's goals, orientations and hard negatives as arrays, and the
goal curve of demonstrations (the circle through their goals, the thesis' Fig. 31)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .shapes import contour_from_points
from .types import Contour, Dataset, denormalize, normalize


class ContinuousData(NamedTuple):
    """Training data of the continuous case (a pytree of arrays, normalised units).

    Attributes:
        goals: ``(n_points, 2)`` the ordered contour: every point is a goal.
        theta: ``(n_points,)`` the orientation assigned to each contour point.
        negatives: ``(n_negatives, 2)`` hard negatives near the contour.
        negative_ring: ``(n_negatives,)`` +k for the k-th outer ring, -k for the k-th inner ring.
        x_min, x_max: ``(2,)`` workspace bounds in data units.
        vel_min, vel_max: ``(2,)`` the decoder's output range per step (``-/+ speed``, widened to the
            demonstrations' speeds).
        demos: optional :class:`~mamp_jax.data.Dataset` of demonstrations ending on the curve (same
            workspace), for the imitation term; ``None`` without.
    """

    goals: jnp.ndarray
    theta: jnp.ndarray
    negatives: jnp.ndarray
    negative_ring: jnp.ndarray
    x_min: jnp.ndarray
    x_max: jnp.ndarray
    vel_min: jnp.ndarray
    vel_max: jnp.ndarray
    demos: Dataset | None = None

    @property
    def dim(self) -> int:
        return self.goals.shape[-1]


def continuous_data(contour: Contour, speed: float, demos: Dataset | None = None) -> ContinuousData:
    """:class:`ContinuousData` of a :class:`~mamp_jax.data.Contour` (and optional demonstrations); ``speed``:
    the largest step (normalised units) the decoder must reach towards the contour (``Config.contour_speed``)."""
    points = np.asarray(contour.points, np.float32)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 8:
        raise ValueError(f"contour: points must be (n_points >= 8, 2), got {points.shape}")
    if demos is not None and demos.dim != 2:
        raise ValueError(f"demos for a contour must be 2-D, got dim {demos.dim}")
    bound = np.full(2, speed, np.float32)
    low, high = -bound, bound
    if demos is not None:  # the decoder must also reach the demonstrations' speeds
        low = np.minimum(low, np.asarray(demos.vel_min, np.float32))
        high = np.maximum(high, np.asarray(demos.vel_max, np.float32))
        demos = jax.tree.map(jnp.asarray, demos)
    return ContinuousData(jnp.asarray(points), jnp.asarray(contour.theta, jnp.float32),
                          jnp.asarray(contour.negatives, jnp.float32), jnp.asarray(contour.negative_ring, jnp.int32),
                          jnp.asarray(contour.x_min, jnp.float32),
                          jnp.asarray(contour.x_max, jnp.float32), jnp.asarray(low), jnp.asarray(high), demos)


def _fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the circle through ``points`` ``(n, 2)``: the midpoint circle for two, the
    algebraic least-squares (Kasa) fit for three or more (exact through three points)."""
    if len(points) == 2:
        return points.mean(axis=0), float(np.linalg.norm(points[1] - points[0]) / 2)
    A = np.c_[2 * points, np.ones(len(points))]
    b = np.sum(points**2, axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = np.array([cx, cy])
    return centre, float(np.sqrt(max(c + centre @ centre, 0.0)))


def _renormalize(z, old_lo, old_hi, lo, hi):
    """Normalised states of the box ``[old_lo, old_hi]`` expressed in the box ``[lo, hi]`` (data units)."""
    return normalize(denormalize(np.asarray(z), old_lo, old_hi), lo, hi)


def _rebox(data: Dataset, lo, hi) -> Dataset:
    """``data`` re-normalised to the box ``[lo, hi]`` (data units) instead of its own."""
    old_lo, old_hi = np.asarray(data.x_min), np.asarray(data.x_max)
    to_new = lambda z: _renormalize(z, old_lo, old_hi, lo, hi)
    scale = (old_hi - old_lo) / (hi - lo)  # displacements
    return data._replace(demos=to_new(data.demos), windows=to_new(data.windows), goals=to_new(data.goals),
                         x_min=np.asarray(lo, np.float32), x_max=np.asarray(hi, np.float32),
                         vel_min=np.asarray(data.vel_min) * scale, vel_max=np.asarray(data.vel_max) * scale)


def circle_through_goals(data: Dataset, n_points: int, margin: float, source: str = "demos") -> tuple[Contour, Dataset]:
    """The goal curve of demonstrations: the circle through their goals (thesis Fig. 31), as a
    :class:`~mamp_jax.data.Contour` of ``n_points`` points (its workspace ``margin`` as in
    :func:`~mamp_jax.data.contour_from_points`), and the demonstrations re-normalised to the common workspace."""

    goals = np.asarray(denormalize(data.goals, data.x_min, data.x_max), np.float64)
    if data.dim != 2:
        raise ValueError(f"{source}: the continuous case needs 2-D demonstrations, got dim {data.dim}")
    if len(goals) < 2:
        raise ValueError(f"{source}: a circle through the goals needs at least 2 goals (--goals N), got "
                         f"{len(goals)}")
    spread = np.linalg.svd(goals - goals.mean(axis=0), compute_uv=False)
    collinear = len(goals) > 2 and spread[-1] < 1e-3 * spread[0]
    centre, radius = _fit_circle(goals)
    if collinear or not radius > 0 or not np.isfinite(radius):
        raise ValueError(f"{source}: the {len(goals)} goals are collinear or equal; no circle passes through "
                         "them")
    t = np.linspace(0.0, 2.0 * np.pi, 4 * n_points, endpoint=False)
    circle = centre + radius * np.stack([np.cos(t), np.sin(t)], axis=-1)
    contour = contour_from_points(circle, ordered=True, n_points=n_points, margin=margin,
                                  name=f"{source} (circle through the goals)")
    lo = np.minimum(np.asarray(contour.x_min), np.asarray(data.x_min))
    hi = np.maximum(np.asarray(contour.x_max), np.asarray(data.x_max))
    c_lo, c_hi = np.asarray(contour.x_min), np.asarray(contour.x_max)
    moved = lambda z: _renormalize(z, c_lo, c_hi, lo, hi)
    contour = contour._replace(points=moved(contour.points).astype(np.float32),
                               negatives=moved(contour.negatives).astype(np.float32),
                               x_min=lo.astype(np.float32), x_max=hi.astype(np.float32))
    return contour, _rebox(data, lo, hi)


__all__ = ["ContinuousData", "circle_through_goals", "continuous_data"]
