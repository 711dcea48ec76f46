"""Array containers for demonstrations after preprocessing."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class Dataset(NamedTuple):
    """Preprocessed demonstrations, ready for training (a pytree of arrays).

    All states are normalised to the box ``[-1, 1]^dim`` spanned by ``x_min``/``x_max``.

    Attributes:
        demos: ``(n_demos, T, dim)`` normalised demonstrations, edge-padded to a common length ``T``.
        lengths: ``(n_demos,)`` number of real (unpadded) points of each demonstration.
        windows: ``(n_demos, T, window, dim)`` imitation windows: ``windows[i, t, k]`` is the point
            ``k`` steps after ``demos[i, t]`` (clipped at the end of the demonstration).
        goals: ``(n_goals, dim)`` normalised goals (k-means centroids of the demonstration end points).
        goal_ids: ``(n_demos,)`` index of the goal each demonstration ends at.
        x_min: ``(dim,)`` lower workspace bound in data units (margin included).
        x_max: ``(dim,)`` upper workspace bound in data units (margin included).
        vel_min: ``(dim,)`` smallest per-step displacement of the normalised demonstrations.
        vel_max: ``(dim,)`` largest per-step displacement of the normalised demonstrations.
    """

    demos: jnp.ndarray
    lengths: jnp.ndarray
    windows: jnp.ndarray
    goals: jnp.ndarray
    goal_ids: jnp.ndarray
    x_min: jnp.ndarray
    x_max: jnp.ndarray
    vel_min: jnp.ndarray
    vel_max: jnp.ndarray

    @property
    def n_demos(self) -> int:
        return self.demos.shape[-3]

    @property
    def dim(self) -> int:
        return self.demos.shape[-1]

    @property
    def n_goals(self) -> int:
        return self.goals.shape[-2]


def normalize(x, x_min, x_max):
    """Maps data units to ``[-1, 1]`` per axis; ``x`` is ``(..., dim)``."""
    return 2.0 * (x - x_min) / (x_max - x_min) - 1.0


def denormalize(z, x_min, x_max):
    """Inverse of :func:`normalize`."""
    return (z + 1.0) * 0.5 * (x_max - x_min) + x_min


def denormalize_displacement(dz, x_min, x_max):
    """Scales a displacement in normalised units back to data units (no offset)."""
    return dz * 0.5 * (x_max - x_min)


class Contour(NamedTuple):
    """A closed goal curve (every point a goal) with its hard negatives, for the continuous case.

    Normalised to the box ``[-1, 1]^2`` spanned by ``x_min``/``x_max`` exactly like demonstrations, so the
    same models, grids and plots apply. Array sizes are fixed by the loader's arguments (the contour is
    resampled at uniform arc length), so contours of different shapes stack and vmap.

    Attributes:
        points: ``(n_points, 2)`` contour points in traversal order (normalised).
        theta: ``(n_points,)`` orientation assigned uniformly along the ordered contour, in ``[-pi, pi)``.
        negatives: ``(n_negatives, 2)`` hard negatives near the curve: points of the dilated (outer) and
            eroded (inner) contours, or of scaled copies for analytic shapes (normalised).
        negative_ring: ``(n_negatives,)`` which ring each negative comes from: ``k >= 1`` for the k-th
            outer ring, ``-k`` for the k-th inner ring.
        x_min, x_max: ``(2,)`` workspace bounds in data units (pixels for images), margin included.
    """

    points: jnp.ndarray
    theta: jnp.ndarray
    negatives: jnp.ndarray
    negative_ring: jnp.ndarray
    x_min: jnp.ndarray
    x_max: jnp.ndarray
