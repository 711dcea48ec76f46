"""Goals from demonstration end points: deterministic k-means (k-means++ seeding, Lloyd iterations)."""

from __future__ import annotations

import numpy as np

from .validate import _is_int

__all__ = ["kmeans_goals"]


def _kmeans_plus_plus(points: np.ndarray, n_clusters: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding: each new centre is drawn with probability proportional to squared distance."""
    centers = [points[rng.integers(len(points))]]
    for _ in range(1, n_clusters):
        sq_dist = np.min(((points[:, None, :] - np.array(centers)[None]) ** 2).sum(-1), axis=1)
        centers.append(points[rng.choice(len(points), p=sq_dist / sq_dist.sum())])
    return np.array(centers)


def _lloyd(
    points: np.ndarray, centers: np.ndarray, max_iter: int = 100
) -> tuple[np.ndarray, np.ndarray, float]:
    """Lloyd iterations; an emptied cluster is re-seeded at the point worst served by its centre."""
    labels = np.full(len(points), -1)
    for _ in range(max_iter):
        sq_dist = ((points[:, None, :] - centers[None]) ** 2).sum(-1)
        new_labels = sq_dist.argmin(axis=1)
        for cluster in range(len(centers)):
            counts = np.bincount(new_labels, minlength=len(centers))
            if counts[cluster] == 0:
                # Take the worst-served point from a cluster that can spare one.
                cost = np.where(counts[new_labels] > 1, sq_dist[np.arange(len(points)), new_labels], -1.0)
                new_labels[int(cost.argmax())] = cluster
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        centers = np.array([points[labels == cluster].mean(axis=0) for cluster in range(len(centers))])
    inertia = float(((points - centers[labels]) ** 2).sum())
    return centers, labels, inertia


def kmeans_goals(
    end_points: np.ndarray, n_goals: int, seed: int = 0, n_init: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Clusters demonstration end points into goals with deterministic k-means.

    Lloyd's algorithm from ``n_init`` k-means++ seedings (drawn from ``seed``); the run with the lowest
    inertia wins. Centroids are sorted lexicographically (first axis, then second, ...) so the goal
    order does not depend on the seeding. Every cluster is non-empty.

    Parameters
    ----------
    end_points : np.ndarray
        ``(n_demos, dim)`` last point of each demonstration.
    n_goals : int
        Number of clusters, ``1 <= n_goals <= n_demos``.
    seed : int
        Seed of the k-means++ initialisation.
    n_init : int
        Number of restarts.

    Returns
    -------
    centroids : np.ndarray
        ``(n_goals, dim)`` float64, sorted lexicographically.
    labels : np.ndarray
        ``(n_demos,)`` int64 index of each end point's centroid.
    """
    try:
        points = np.asarray(end_points, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"end points: not a numeric array ({error})") from None
    if points.ndim != 2 or points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"end points: expected a non-empty (n_demos, dim) array, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("end points: non-finite value (NaN/inf)")
    if not _is_int(n_goals) or n_goals < 1:
        raise ValueError(f"n_goals must be an integer >= 1, got {n_goals!r}")
    if n_goals > len(points):
        raise ValueError(f"cannot find more goals ({n_goals}) than demonstrations ({len(points)})")
    n_distinct = len(np.unique(points, axis=0))
    if n_goals > n_distinct:
        raise ValueError(f"cannot find {n_goals} goals: only {n_distinct} distinct end points")
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(n_init):
        result = _lloyd(points, _kmeans_plus_plus(points, n_goals, rng))
        if best is None or result[2] < best[2]:
            best = result
    centroids, labels, _ = best
    order = np.lexsort(centroids.T[::-1])  # lexsort's primary key is the last one given
    rank = np.empty_like(order)
    rank[order] = np.arange(n_goals)
    return centroids[order], rank[labels]
