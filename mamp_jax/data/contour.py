"""Closed curves made into a :class:`~mamp_jax.data.types.Contour`: ordering, resampling, orientation, assembly.

Every ring (the contour and each hard negative) is ordered by :func:`order_contour` (nearest-neighbour
traversal with a k-d tree), turned counter-clockwise in the data frame and started at its topmost point (the
leftmost of ties), then resampled at uniform arc length by :func:`resample_closed`: ``n_points`` contour points,
``n_per_ring`` points per negative ring, so contours of different shapes stack and vmap. The orientation is
assigned uniformly along the ordered contour by :func:`assign_theta`. The bounding box of the contour and all
its negatives, enlarged by ``margin`` exactly like :func:`~mamp_jax.data.workspace.workspace_bounds` does for
demonstrations, is mapped to ``[-1, 1]^2`` (each axis separately).

The loaders (:mod:`mamp_jax.data.shapes`, :mod:`mamp_jax.data.contour_image`) share these steps and the
argument checks here. scipy.spatial is imported only inside the functions that use it.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

from ..names import closest
from .types import Contour, denormalize, normalize
from .workspace import check_workspace, workspace_bounds

__all__ = [
    "assign_theta",
    "contour_data_units",
    "order_contour",
    "resample_closed",
]

# A step of the ordered contour longer than this many median steps is a gap: the curve is not closed.
GAP_FACTOR = 5.0


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_count(value, what: str, label: str, minimum: int = 3) -> int:
    if not _is_int(value) or value < minimum:
        raise ValueError(f"{label}: {what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_margin(margin, label: str) -> float:
    if not _is_real(margin) or not 0 <= margin < np.inf:
        raise ValueError(f"{label}: workspace margin must be a finite number >= 0, got {margin!r}")
    return float(margin)


def _did_you_mean(name, choices: Sequence[str]) -> str:
    close = closest(name, choices)
    return f" Did you mean {close!r}?" if close else ""


# ---------------------------------------------------------------------------------------- ordering


def order_contour(points, *, repair: bool = True) -> np.ndarray:
    """Orders unordered points of a closed curve by a nearest-neighbour traversal.

    Starts at ``points[0]`` and repeatedly moves to the closest point not visited yet. A k-d tree
    (``scipy.spatial.cKDTree``) answers "the k nearest points"; when all k are visited, k grows, and once it
    would grow past 64 the tree is rebuilt over the unvisited points only, so every step costs about
    ``O(log n)`` and thousands of points take milliseconds. Ties go to the point the tree lists first
    (deterministic).

    A greedy traversal can skip points at a sharp corner (it cuts across the tip) and reach them only at the
    end, by long jumps. With ``repair`` (default) the traversal is cut at its jumps (steps longer than
    ``GAP_FACTOR`` median steps, the closing step included); the longest piece is kept and every other
    piece is re-inserted, whole and in either direction, where it lengthens the closed path least. A truly
    open curve keeps one jump (its ends), which :func:`contour_from_points` reports.

    Parameters
    ----------
    points : array_like
        ``(n, dim)`` points, ``n >= 1``.
    repair : bool
        Re-insert the pieces the greedy traversal left behind (see above).

    Returns
    -------
    np.ndarray
        ``(n,)`` int64 permutation of ``range(n)``, starting with 0: ``points[order]`` is the traversal.
    """
    from scipy.spatial import cKDTree

    pts = _numeric_points(points, "order_contour", dim=None)
    n = len(pts)
    if n == 0:
        raise ValueError("order_contour: no points")
    order = np.empty(n, dtype=np.int64)
    order[0] = 0
    visited = np.zeros(n, dtype=bool)
    visited[0] = True
    ids = np.arange(n)  # which points the tree holds
    tree = cKDTree(pts)
    current = 0
    for step in range(1, n):
        k = 8
        while True:
            k_now = min(k, len(ids))
            _, found = tree.query(pts[current], k=k_now)
            candidates = ids[np.atleast_1d(found)]
            free = ~visited[candidates]
            if free.any():
                current = int(candidates[np.argmax(free)])
                break
            if k_now >= 64 or k_now == len(ids):  # the neighbourhood is used up: keep only unvisited points
                ids = np.flatnonzero(~visited)
                tree = cKDTree(pts[ids])
                k = 8
            else:
                k *= 4
        visited[current] = True
        order[step] = current
    return _repair_jumps(pts, order) if repair else order


_MAX_REPAIR_PIECES = 1000  # more pieces than this: no repair (noise, not a curve)


def _repair_jumps(pts: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Cheapest re-insertion of the pieces of a closed traversal between its jumps (see order_contour).

    The path is a doubly linked list; each piece (longest first) is tried at the path edges next to the
    16 path points nearest to either of its ends (all path edges if none of those is on the path yet).
    """
    from scipy.spatial import cKDTree

    n = len(order)
    if n < 4:
        return order
    ordered = pts[order]
    steps = np.linalg.norm(np.roll(ordered, -1, axis=0) - ordered, axis=1)  # steps[i]: i -> i + 1 (closing)
    positive = steps[steps > 0]
    if len(positive) == 0:
        return order
    jumps = np.flatnonzero(steps > GAP_FACTOR * np.median(positive))
    if len(jumps) < 2 or len(jumps) > _MAX_REPAIR_PIECES:
        return order
    rolled = np.roll(order, -(jumps[0] + 1))  # now every piece ends at a jump, the last one at the closing step
    pieces = np.split(rolled, jumps[1:] - jumps[0])
    longest = int(np.argmax([len(piece) for piece in pieces]))
    nxt, prv = np.full(n, -1), np.full(n, -1)
    on_path = np.zeros(n, dtype=bool)
    chain = pieces[longest]
    nxt[chain], prv[chain], on_path[chain] = np.roll(chain, -1), np.roll(chain, 1), True
    tree = cKDTree(pts)
    k = min(16, n)
    for piece in sorted((p for i, p in enumerate(pieces) if i != longest), key=len, reverse=True):
        first, last = pts[piece[0]], pts[piece[-1]]
        near = np.concatenate([np.atleast_1d(tree.query(end, k=k)[1]) for end in (first, last)])
        near = near[on_path[near]]
        if len(near) == 0:
            near = np.flatnonzero(on_path)
        here = np.unique(np.concatenate([near, prv[near]]))  # candidate edges here -> nxt[here]
        p_here, p_after = pts[here], pts[nxt[here]]
        base = np.linalg.norm(p_after - p_here, axis=1)
        forward = np.linalg.norm(p_here - first, axis=1) + np.linalg.norm(p_after - last, axis=1) - base
        backward = np.linalg.norm(p_here - last, axis=1) + np.linalg.norm(p_after - first, axis=1) - base
        j_fwd, j_bwd = int(np.argmin(forward)), int(np.argmin(backward))
        if forward[j_fwd] <= backward[j_bwd]:
            u = here[j_fwd]
        else:
            u, piece = here[j_bwd], piece[::-1]
        v = nxt[u]
        nxt[piece[:-1]], prv[piece[1:]] = piece[1:], piece[:-1]
        nxt[u], prv[piece[0]], nxt[piece[-1]], prv[v] = piece[0], u, v, piece[-1]
        on_path[piece] = True
    result = np.empty(n, dtype=np.int64)
    u = int(order[0])
    for i in range(n):
        result[i] = u
        u = nxt[u]
    return result


def assign_theta(n) -> np.ndarray:
    """Orientation of each of ``n`` ordered contour points: ``theta_i = -pi + 2 pi i / n``, in ``[-pi, pi)``.

    Returns
    -------
    np.ndarray
        ``(n,)`` float64.
    """
    n = _check_count(n, "n", "assign_theta", minimum=1)
    return -np.pi + 2.0 * np.pi * np.arange(n) / n


def resample_closed(points, n) -> np.ndarray:
    """Resamples an ordered closed curve at ``n`` points equally spaced along its arc length.

    The curve is closed by the segment from the last point back to the first. The output starts at
    ``points[0]`` and does not repeat it at the end (``n`` distinct steps of length ``perimeter / n``).
    Linear interpolation between the given points; repeated points are skipped.

    Parameters
    ----------
    points : array_like
        ``(m, dim)`` ordered points, ``m >= 2``, not all equal.
    n : int
        Number of output points, ``n >= 3``.

    Returns
    -------
    np.ndarray
        ``(n, dim)`` float64.
    """
    n = _check_count(n, "n", "resample_closed")
    pts = _numeric_points(points, "resample_closed", dim=None)
    if len(pts) < 2:
        raise ValueError(f"resample_closed: needs at least 2 points, got {len(pts)}")
    closed = np.concatenate([pts, pts[:1]], axis=0)
    steps = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 0])
    distance = np.concatenate([[0.0], np.cumsum(steps[steps > 0])])
    perimeter = distance[-1]
    if not perimeter > 0 or not np.isfinite(perimeter):
        raise ValueError(f"resample_closed: the curve has no length (perimeter {perimeter})")
    targets = perimeter * np.arange(n) / n
    kept = closed[keep]
    return np.stack([np.interp(targets, distance, kept[:, axis]) for axis in range(pts.shape[1])], axis=1)


def _numeric_points(points, label: str, dim: int | None = 2) -> np.ndarray:
    try:
        raw = np.asarray(points)
        array = None if np.iscomplexobj(raw) else np.array(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"{label}: not a numeric array ({error})") from None
    if array is None:
        raise ValueError(f"{label}: complex values are not points (dtype {raw.dtype})")
    if array.ndim != 2 or (dim is not None and array.shape[1] != dim) or array.shape[1] < 1:
        expected = f"(n, {dim})" if dim is not None else "(n, dim)"
        raise ValueError(f"{label}: expected an array of shape {expected}, got {array.shape}")
    if not np.isfinite(array).all():
        row = int(np.argmin(np.isfinite(array).all(axis=1)))
        raise ValueError(f"{label}: non-finite value (NaN/inf) at point {row}")
    return array


def _signed_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon: positive when counter-clockwise (y up)."""
    centred = points - points.mean(axis=0)
    x, y = centred[:, 0], centred[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _centroid(points: np.ndarray) -> np.ndarray:
    """Area centroid of a closed polygon (the vertex mean if it has no area)."""
    mean = points.mean(axis=0)
    centred = points - mean
    x, y = centred[:, 0], centred[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = 0.5 * cross.sum()
    if abs(area) <= 1e-12 * max(float(np.ptp(x) * np.ptp(y)), 1e-300):
        return mean
    return mean + np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6.0 * area)


def _canonical(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise (y up), starting at the topmost point (leftmost of ties)."""
    if _signed_area(points) < 0:
        points = np.concatenate([points[:1], points[:0:-1]], axis=0)
    start = int(np.lexsort((points[:, 0], -points[:, 1]))[0])
    return np.roll(points, -start, axis=0)


def _drop_repeats(points: np.ndarray, ordered: bool) -> np.ndarray:
    """Ordered: drops consecutive repeats (and a last point equal to the first); unordered: all duplicates."""
    if not ordered:
        _, first = np.unique(points, axis=0, return_index=True)
        return points[np.sort(first)]
    if len(points) == 0:
        return points
    moving = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0, axis=1)])
    points = points[moving]
    while len(points) > 1 and np.array_equal(points[-1], points[0]):
        points = points[:-1]
    return points


def _largest_gap(points: np.ndarray) -> tuple[float, int, float]:
    """Longest step of the closed ordered curve, the index it starts at, and the median step."""
    steps = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    worst = int(np.argmax(steps))
    return float(steps[worst]), worst, float(np.median(steps))


_OPEN_HINT = "pass a closed curve sampled along its whole length, straight edges included"


class _GapError(ValueError):
    """A ring that is not closed (or could not be ordered into one closed curve)."""


def _ordered_ring(points: np.ndarray, label: str, what: str, ordered: bool, hint: str = _OPEN_HINT) -> np.ndarray:
    """Deduplicates, orders (unless ``ordered``), checks that the curve is closed, makes it canonical."""
    points = _drop_repeats(points, ordered)
    if len(points) < 3:
        raise ValueError(f"{label}: {what} has only {len(points)} distinct point(s); a closed contour needs "
                         f"at least 3")
    if not ordered:
        points = points[order_contour(points)]
    gap, at, median = _largest_gap(points)
    if gap > GAP_FACTOR * median:
        after = (at + 1) % len(points)
        how = "in the given order" if ordered else "after nearest-neighbour ordering"
        raise _GapError(
            f"{label}: {what} is not closed: the step from point {at} to point {after} ({how}) is {gap:.3g}, "
            f"{gap / median:.0f}x the median spacing {median:.3g} (at most {GAP_FACTOR:g}x allowed); {hint}"
        )
    return _canonical(points)


# ---------------------------------------------------------------------------------------- assembling


def _assemble(curve: np.ndarray, rings: Sequence[tuple[int, np.ndarray]], n_points: int, n_per_ring: int,
              margin: float, label: str) -> Contour:
    """Resamples the canonical curve and rings, fixes the workspace, normalises (float32 arrays)."""
    points = resample_closed(curve, n_points)
    negatives = [resample_closed(ring, n_per_ring) for _, ring in rings]
    x_min, x_max = workspace_bounds([points, *negatives], margin)
    check_workspace(label, x_min, x_max)
    negative_ring = np.concatenate([np.full(n_per_ring, ring_id, dtype=np.int32) for ring_id, _ in rings])
    return Contour(
        points=normalize(points, x_min, x_max).astype(np.float32),
        theta=assign_theta(n_points).astype(np.float32),
        negatives=normalize(np.concatenate(negatives, axis=0), x_min, x_max).astype(np.float32),
        negative_ring=negative_ring,
        x_min=x_min.astype(np.float32),
        x_max=x_max.astype(np.float32),
    )


def contour_data_units(contour: Contour) -> np.ndarray:
    """The contour points of ``contour`` in data units (pixels for images, mm for analytic shapes).

    Works on stacked contours too: ``points (..., n_points, 2)`` with ``x_min``/``x_max (..., 2)``.

    Returns
    -------
    np.ndarray
        ``(..., n_points, 2)`` float64.
    """
    x_min = np.asarray(contour.x_min, dtype=np.float64)[..., None, :]
    x_max = np.asarray(contour.x_max, dtype=np.float64)[..., None, :]
    return denormalize(np.asarray(contour.points, dtype=np.float64), x_min, x_max)
