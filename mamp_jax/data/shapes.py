"""Closed goal curves (continuous attractors) with hard negatives: from images, analytic shapes or point arrays.

Every loader returns a :class:`~mamp_jax.data.types.Contour` in the same normalised workspace as
demonstrations: the bounding box of the contour and all its negatives, enlarged by ``margin`` exactly like
:func:`~mamp_jax.data.preprocess.workspace_bounds` does for demonstrations, is mapped to ``[-1, 1]^2``
(each axis separately).

Images (:func:`contour_from_image`): grayscale, inverse binary Otsu threshold (dark shapes on a light
background are the foreground), outermost contours, the largest by area. Hard negatives come from a 13x13
elliptical kernel: 3 successive dilations of the filled shape give the outer rings +1, +2, +3 (about 6,
12 and 18 px outside) and 1 erosion the inner ring -1 (about 6 px inside); other blobs and holes of the
shape are ignored. Data units are pixels with the image's y axis flipped, so that up in the image is +y:
a pixel at ``(row, col)`` is the point ``(col, H - 1 - row)``.

Analytic shapes (:func:`analytic_contour`) and point arrays (:func:`contour_from_points`): hard negatives
are copies of the contour scaled about its (area) centroid, outer rings at 1.1, 1.2 and 1.3 and the inner
ring at 0.85 by default. That puts them outside/inside the curve when the shape is star-shaped about its
centroid (true for circle, triangle, star and heart).

Every ring is ordered by :func:`order_contour` (nearest-neighbour traversal with a k-d tree), turned
counter-clockwise in the data frame and started at its topmost point (the leftmost of ties), then
resampled at uniform arc length by :func:`resample_closed`: ``n_points`` contour points, ``n_per_ring``
points per negative ring, so contours of different shapes stack and vmap. The orientation is assigned
uniformly along the ordered contour by :func:`assign_theta`.

Everything here is numpy / scipy / OpenCV on the host; OpenCV and scipy.spatial are imported only inside
the functions that use them, so importing the package does not import ``cv2``.
"""

from __future__ import annotations

import difflib
import numbers
import os
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..extras import require
from .preprocess import check_workspace, workspace_bounds
from .types import Contour, denormalize, normalize

__all__ = [
    "BUILTIN_IMAGE_NAMES",
    "CONTOUR_SPEC_FORMS",
    "SHAPE_NAMES",
    "analytic_contour",
    "assign_theta",
    "builtin_image",
    "builtin_names",
    "contour_data_units",
    "contour_from_image",
    "contour_from_points",
    "load_contour_spec",
    "order_contour",
    "resample_closed",
    "write_builtin_images",
]

SHAPE_NAMES: tuple[str, ...] = ("circle", "triangle", "star", "heart")
BUILTIN_IMAGE_NAMES: tuple[str, ...] = ("circle", "star", "heart", "blob", "gear", "key", "hand")
CONTOUR_SPEC_FORMS: tuple[str, ...] = (
    "image:PATH (an image file: a dark shape on a light background)",
    "image:builtin/NAME (a built-in drawing: " + ", ".join(BUILTIN_IMAGE_NAMES) + ")",
    "shape:NAME (an analytic shape: " + ", ".join(SHAPE_NAMES) + ")",
)

# Hard negatives of images: a 13x13 elliptical kernel, 3 dilations (outer rings), 1 erosion (inner ring).
KERNEL_SIZE = 13
N_DILATIONS = 3
N_EROSIONS = 1
# Hard negatives of analytic shapes and point arrays: scale factors about the centroid.
OUTER_SCALES: tuple[float, ...] = (1.1, 1.2, 1.3)
INNER_SCALES: tuple[float, ...] = (0.85,)
# An image's shape must have at least this many contour points and this area (px^2).
MIN_CONTOUR_POINTS = 20
MIN_CONTOUR_AREA = 100.0
# A step of the ordered contour longer than this many median steps is a gap: the curve is not closed.
GAP_FACTOR = 5.0
BUILTIN_SIZE = 400  # built-in images are BUILTIN_SIZE x BUILTIN_SIZE pixels

_STAR_INNER_RATIO = 0.4  # inner / outer radius of the five-pointed star (analytic and built-in)


def _cv2():
    require("image", "contours from images")
    import cv2

    return cv2


@contextmanager
def _quiet_opencv(cv2):
    """OpenCV prints decoder warnings to stderr for broken files; we raise our own error instead."""
    try:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - builds without the logging module
        yield
        return
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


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
_IMAGE_HINT = ("the outline has 1 px threads (spurs or bridges) that a nearest-neighbour ordering cannot follow, "
               "even after opening the shape with a 3x3 square; clean up or thicken the shape")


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


# ---------------------------------------------------------------------------------------- point arrays


def _check_scales(outer_scales, inner_scales, label: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    try:
        outer = tuple(float(s) for s in outer_scales)
        inner = tuple(float(s) for s in inner_scales)
    except (TypeError, ValueError):
        raise ValueError(f"{label}: outer_scales and inner_scales must be sequences of numbers") from None
    if not all(np.isfinite(s) and s > 1 for s in outer) or any(b <= a for a, b in zip(outer, outer[1:])):
        raise ValueError(f"{label}: outer_scales must be finite, > 1 and increasing, got {outer}")
    if not all(0 < s < 1 for s in inner) or any(b >= a for a, b in zip(inner, inner[1:])):
        raise ValueError(f"{label}: inner_scales must be in (0, 1) and decreasing, got {inner}")
    if not outer and not inner:
        raise ValueError(f"{label}: need at least one negative ring (outer_scales or inner_scales)")
    return outer, inner


def contour_from_points(
    points,
    *,
    ordered: bool = False,
    n_points: int = 1000,
    n_per_ring: int = 250,
    margin: float = 0.3,
    outer_scales: Sequence[float] = OUTER_SCALES,
    inner_scales: Sequence[float] = INNER_SCALES,
    name: str = "points",
) -> Contour:
    """A :class:`Contour` from the points of a closed curve in data units.

    Parameters
    ----------
    points : array_like
        ``(m, 2)`` points of the closed curve (a repeated first point at the end is dropped). Sample the
        whole curve: a step longer than ``GAP_FACTOR`` (5) times the median spacing counts as a gap.
    ordered : bool
        ``True``: the points are already in traversal order. ``False`` (default): they are ordered by
        :func:`order_contour` (duplicates dropped first).
    n_points, n_per_ring : int
        Resampled sizes of the contour and of each negative ring (>= 3).
    margin : float
        Workspace margin (see :func:`~mamp_jax.data.preprocess.workspace_bounds`).
    outer_scales, inner_scales : sequence of float
        Negative rings: the contour scaled about its area centroid, ring ``+k`` by ``outer_scales[k-1]``
        (> 1, increasing) and ring ``-k`` by ``inner_scales[k-1]`` (in (0, 1), decreasing).
    name : str
        How to name the points in error messages.

    Returns
    -------
    Contour
        float32 ``points (n_points, 2)``, ``theta (n_points,)``, ``negatives (n_rings * n_per_ring, 2)``,
        ``x_min``/``x_max (2,)``; int32 ``negative_ring``. Outer rings come first (+1, +2, ...), then inner.

    Raises
    ------
    ValueError
        Named by ``name``: not a finite numeric ``(m, 2)`` array, fewer than 3 distinct points, a curve that
        is not closed (a gap), a curve enclosing no area, or bad sizes, margin or scales.
    """
    label = str(name)
    n_points = _check_count(n_points, "n_points", label)
    n_per_ring = _check_count(n_per_ring, "n_per_ring", label)
    margin = _check_margin(margin, label)
    outer, inner = _check_scales(outer_scales, inner_scales, label)
    try:
        curve = _ordered_ring(_numeric_points(points, label), label, "the contour", bool(ordered))
    except _GapError as error:
        raise ValueError(str(error)) from None
    span = np.ptp(curve, axis=0)
    if abs(_signed_area(curve)) <= 1e-9 * float(span.max()) ** 2:
        raise ValueError(f"{label}: the contour encloses no area (its points lie on a line)")
    centre = _centroid(curve)
    rings = [(k + 1, centre + s * (curve - centre)) for k, s in enumerate(outer)]
    rings += [(-(k + 1), centre + s * (curve - centre)) for k, s in enumerate(inner)]
    return _assemble(curve, rings, n_points, n_per_ring, margin, label)


# ---------------------------------------------------------------------------------------- analytic shapes


def _star_vertices(outer_radius: float, inner_ratio: float = _STAR_INNER_RATIO) -> np.ndarray:
    """(10, 2) vertices of a five-pointed star, a tip straight up, counter-clockwise."""
    angle = np.pi / 2 + np.arange(10) * np.pi / 5
    radius = np.where(np.arange(10) % 2 == 0, outer_radius, inner_ratio * outer_radius)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def _heart_curve(width: float, n: int = 4096) -> np.ndarray:
    """(n, 2) points of the classic heart curve, ``width`` wide, counter-clockwise."""
    t = 2 * np.pi * np.arange(n) / n
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return (width / 32.0) * np.stack([-x, y], axis=1)  # -x: counter-clockwise


def _analytic_points(name: str, size: float) -> np.ndarray:
    if name == "circle":
        t = 2 * np.pi * np.arange(4096) / 4096
        return 0.5 * size * np.stack([np.cos(t), np.sin(t)], axis=1)
    if name == "triangle":  # equilateral, a vertex up, `size` wide
        angle = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        radius = size / np.sqrt(3.0)
        return radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    if name == "star":  # outer tips span `size` horizontally: 2 R cos(18 deg) = size
        return _star_vertices(size / (2 * np.cos(np.pi / 10)))
    return _heart_curve(size)


def analytic_contour(
    name: str,
    *,
    n_points: int = 1000,
    n_per_ring: int = 250,
    margin: float = 0.3,
    size: float = 100.0,
) -> Contour:
    """A :class:`Contour` of an analytic shape, sampled from its formula (data units: mm).

    Shapes (:data:`SHAPE_NAMES`), each about ``size`` wide and centred on its area centroid at the origin:
    ``circle`` (diameter ``size``), ``triangle`` (equilateral, a vertex up), ``star`` (five tips, one up,
    inner radius 0.4 x outer) and ``heart`` (the classic ``16 sin^3 t, 13 cos t - 5 cos 2t - ...`` curve).
    Negatives: the contour scaled by 1.1, 1.2, 1.3 (outer rings +1, +2, +3) and 0.85 (inner ring -1) about
    the centroid. The polygons (triangle, star) are resampled exactly along their edges.

    Returns
    -------
    Contour
        As :func:`contour_from_points`: ``points (n_points, 2)``, ``theta (n_points,)``,
        ``negatives (4 * n_per_ring, 2)``, ``negative_ring (4 * n_per_ring,)``, ``x_min``/``x_max (2,)``.

    Raises
    ------
    ValueError
        For an unknown name (listing the valid ones), a non-positive ``size``, or bad sizes / margin.
    """
    if name not in SHAPE_NAMES:
        raise ValueError(f"unknown analytic shape {name!r}.{_did_you_mean(name, SHAPE_NAMES)} "
                         f"Valid shapes: {', '.join(SHAPE_NAMES)}")
    label = f"shape:{name}"
    if not _is_real(size) or not 0 < size < np.inf:
        raise ValueError(f"{label}: size must be a finite number > 0, got {size!r}")
    points = _analytic_points(name, float(size))
    points = points - _centroid(points)
    return contour_from_points(points, ordered=True, n_points=n_points, n_per_ring=n_per_ring, margin=margin,
                               name=label)


def _did_you_mean(name, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(name), list(choices), n=1)
    return f" Did you mean {close[0]!r}?" if close else ""


# ---------------------------------------------------------------------------------------- images


def _read_image(path, label: str) -> np.ndarray:
    """Reads an image file with OpenCV (any format it decodes), keeping an alpha channel if present."""
    cv2 = _cv2()
    file = Path(path)
    if not file.exists():
        raise ValueError(f"{label}: no such image file")
    if file.is_dir():
        raise ValueError(f"{label}: is a folder, not an image file")
    try:
        data = file.read_bytes()
    except OSError as error:
        raise ValueError(f"{label}: cannot read the file ({error.strerror or error})") from None
    if not data:
        raise ValueError(f"{label}: empty file (0 bytes), not an image")
    with _quiet_opencv(cv2):
        try:
            image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error:
            image = None
        if image is None:
            try:
                known_format = bool(cv2.haveImageReader(str(file)))
            except cv2.error:
                known_format = False
    if image is None and known_format:
        raise ValueError(f"{label}: unreadable image: OpenCV recognises the format but cannot decode the file "
                         f"(corrupt or truncated?)")
    if image is None:
        raise ValueError(f"{label}: not an image file (OpenCV recognises no image format in it); use a PNG, "
                         f"JPEG, BMP or TIFF image")
    return image


def _to_gray(image, label: str) -> np.ndarray:
    """(H, W) uint8 grayscale of an (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA image."""
    cv2 = _cv2()
    if isinstance(image, (str, bytes)) or image is None:
        raise ValueError(f"{label}: expected an image path or a uint8 array, got {type(image).__name__}")
    try:
        array = np.asarray(image)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{label}: not an image array ({error})") from None
    if array.dtype == np.uint16:  # 16-bit files
        array = (array.astype(np.uint32) * 255 // 65535).astype(np.uint8)
    if array.dtype != np.uint8:
        raise ValueError(f"{label}: expected a uint8 image (values 0..255), got dtype {array.dtype}")
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (3, 4))):
        raise ValueError(f"{label}: expected an image of shape (H, W), (H, W, 3) or (H, W, 4), got {array.shape}")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(f"{label}: empty image (shape {array.shape})")
    array = np.ascontiguousarray(array)
    if array.ndim == 2:
        return array
    if array.shape[2] == 4:  # transparent pixels count as white background
        alpha = array[..., 3:].astype(np.float64) / 255.0
        array = np.round(array[..., :3] * alpha + 255.0 * (1.0 - alpha)).astype(np.uint8)
    return cv2.cvtColor(array, cv2.COLOR_BGR2GRAY)


def _largest_contour(cv2, binary: np.ndarray):
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    areas = [cv2.contourArea(c) for c in contours]
    return contours[int(np.argmax(areas))]


def contour_from_image(
    image_or_path,
    *,
    n_points: int = 1000,
    n_per_ring: int = 250,
    margin: float = 0.3,
    name: str | None = None,
) -> Contour:
    """A :class:`Contour` of the largest dark shape of an image, with its hard negatives.

    The image is converted to grayscale (``COLOR_BGR2GRAY``; transparent pixels count as white),
    thresholded with an inverse binary Otsu threshold (``THRESH_BINARY_INV + THRESH_OTSU``: the darker
    class is the foreground), and the largest outermost contour (``RETR_EXTERNAL``, ``CHAIN_APPROX_NONE``)
    by ``cv2.contourArea`` is the goal curve. The filled curve is dilated 3 times in succession and eroded
    once with a 13x13 elliptical kernel; the largest outer contour of each gives the rings +1, +2, +3 and
    -1 (the eroded shape is first opened with a 3x3 square, which drops the 1 px threads that necks about as
    wide as the kernel erode to). If the outline itself has 1 px threads (spurs, bridges) that the ordering
    cannot follow around one closed curve, the filled shape is opened with a 3x3 square and everything is
    extracted again from its largest piece. Points are in pixels with y up: ``(col, H - 1 - row)``. Each
    ring is ordered by :func:`order_contour` and resampled (see the module docstring).

    Parameters
    ----------
    image_or_path : str, os.PathLike or np.ndarray
        An image file OpenCV reads (PNG, JPEG, BMP, TIFF, ...), or an array: ``(H, W)`` gray,
        ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, uint8 (uint16 is scaled down).
    n_points, n_per_ring : int
        Resampled sizes of the contour and of each of the 4 negative rings (>= 3).
    margin : float
        Workspace margin (see :func:`~mamp_jax.data.preprocess.workspace_bounds`).
    name : str, optional
        How to name the image in error messages (default: the path, or ``"image"`` for arrays).

    Returns
    -------
    Contour
        float32 ``points (n_points, 2)``, ``theta (n_points,)``, ``negatives (4 * n_per_ring, 2)``,
        ``x_min``/``x_max (2,)`` (pixels); int32 ``negative_ring (4 * n_per_ring,)`` = +1, +2, +3, -1.

    Raises
    ------
    ValueError
        Naming the image: a missing path, a folder, an empty or non-image file, a file OpenCV cannot decode,
        an array of the wrong dtype or shape, a blank image (no foreground), a foreground filling the
        image (touching all four borders), a largest shape smaller than 20 contour points or 100 px^2,
        a shape too thin for the erosion kernel (less than 100 px^2 left: no inner contour), or a contour
        that cannot be ordered into one closed curve (1 px threads).
    """
    is_path = isinstance(image_or_path, (str, os.PathLike))
    label = str(name) if name is not None else (os.fspath(image_or_path) if is_path else "image")
    n_points = _check_count(n_points, "n_points", label)
    n_per_ring = _check_count(n_per_ring, "n_per_ring", label)
    margin = _check_margin(margin, label)
    cv2 = _cv2()
    image = _read_image(image_or_path, label) if is_path else image_or_path
    gray = _to_gray(image, label)
    height, width = gray.shape
    if gray.min() == gray.max():
        raise ValueError(f"{label}: blank image (every pixel is {int(gray[0, 0])}): no foreground shape; draw a "
                         f"dark shape on a light background")
    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    shape = _largest_contour(cv2, binary)
    if shape is None:  # pragma: no cover - Otsu on a non-constant image always leaves dark pixels
        raise ValueError(f"{label}: blank image: no foreground shape after thresholding")
    x, y, w, h = cv2.boundingRect(shape)
    if (x, y, w, h) == (0, 0, width, height):
        raise ValueError(f"{label}: the foreground fills the image (the shape touches all four borders); use "
                         f"a dark shape on a light background with some space around it (invert a light "
                         f"shape on a dark background)")
    area = float(cv2.contourArea(shape))
    if len(shape) < MIN_CONTOUR_POINTS or area < MIN_CONTOUR_AREA:
        raise ValueError(f"{label}: tiny contour: the largest shape has {len(shape)} contour points and an area "
                         f"of {area:g} px^2 (need >= {MIN_CONTOUR_POINTS} points and >= {MIN_CONTOUR_AREA:g} "
                         f"px^2); use a larger, solid dark shape")
    # Morphology on the filled shape alone, padded so the dilated rings never reach the canvas border.
    pad = N_DILATIONS * (KERNEL_SIZE // 2) + 2
    mask = np.zeros((height + 2 * pad, width + 2 * pad), dtype=np.uint8)
    cv2.drawContours(mask, [shape + pad], -1, 255, thickness=cv2.FILLED)
    try:
        rings = _image_rings(cv2, mask, shape + pad, height, pad, label)
    except _GapError as error:
        # 1 px threads (spurs, bridges) of the outline: open the shape with a 3x3 square, try its largest piece.
        opened = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
        piece = _largest_contour(cv2, opened)
        if piece is None or len(piece) < MIN_CONTOUR_POINTS or cv2.contourArea(piece) < MIN_CONTOUR_AREA:
            raise ValueError(str(error)) from None
        mask = np.zeros_like(mask)
        cv2.drawContours(mask, [piece], -1, 255, thickness=cv2.FILLED)
        try:
            rings = _image_rings(cv2, mask, piece, height, pad, label)
        except _GapError:
            raise ValueError(str(error)) from None
    return _assemble(rings[0][1], rings[1:], n_points, n_per_ring, margin, label)


def _image_rings(cv2, mask: np.ndarray, shape, height: int, pad: int, label: str) -> list[tuple[int, np.ndarray]]:
    """The ordered contour (ring 0) and negative rings of the filled, padded ``mask``, in data units."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (KERNEL_SIZE, KERNEL_SIZE))
    found = [(0, shape)]
    grown = mask
    for k in range(1, N_DILATIONS + 1):
        grown = cv2.dilate(grown, kernel)
        found.append((k, _largest_contour(cv2, grown)))
    shrunk = mask
    thread = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
    for k in range(1, N_EROSIONS + 1):
        shrunk = cv2.erode(shrunk, kernel)
        # Necks about as wide as the kernel erode to 1 px threads, which no nearest-neighbour order follows.
        inner = _largest_contour(cv2, cv2.morphologyEx(shrunk, cv2.MORPH_OPEN, thread))
        if inner is None or cv2.contourArea(inner) < MIN_CONTOUR_AREA:
            raise ValueError(f"{label}: the shape is too thin for the {KERNEL_SIZE}x{KERNEL_SIZE} erosion kernel: "
                             f"what is left of it is smaller than {MIN_CONTOUR_AREA:g} px^2, no inner contour for "
                             f"the hard negatives; use a thicker shape")
        found.append((-k, inner))
    rings = []
    for ring_id, contour in found:
        pixels = contour.reshape(-1, 2).astype(np.float64) - pad  # (col, row)
        data = np.stack([pixels[:, 0], (height - 1) - pixels[:, 1]], axis=1)
        what = "the contour" if ring_id == 0 else f"negative ring {ring_id:+d}"
        rings.append((ring_id, _ordered_ring(data, label, what, ordered=False, hint=_IMAGE_HINT)))
    return rings


# ---------------------------------------------------------------------------------------- built-in images


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in test images (:func:`builtin_image`)."""
    return BUILTIN_IMAGE_NAMES


def _polar_polygon(cx: float, cy: float, radius, n: int = 720) -> np.ndarray:
    """(n, 1, 2) int32 image points of the polar curve ``radius(phi)`` about (cx, cy) (rows down)."""
    phi = 2 * np.pi * np.arange(n) / n
    r = radius(phi)
    return np.round(np.stack([cx + r * np.cos(phi), cy - r * np.sin(phi)], axis=1)).astype(np.int32)[:, None]


def builtin_image(name: str) -> np.ndarray:
    """Draws a built-in test image: a dark silhouette on a white background.

    ``circle``; ``star`` (five tips); ``heart``; ``blob`` (a rounded, wavy outline); ``gear`` (12 teeth and
    a hole, which the contour ignores); ``key`` (a ring with a hole, a 24 px shaft and two 14 px wide bits:
    thin protrusions); ``hand`` (a palm with four 18 px wide fingers and a thumb: thin protrusions with
    narrow gaps). Drawn with OpenCV at ``BUILTIN_SIZE`` x ``BUILTIN_SIZE`` (400 x 400) pixels with
    anti-aliased edges; deterministic.

    Returns
    -------
    np.ndarray
        ``(400, 400, 3)`` uint8 BGR.
    """
    if name not in BUILTIN_IMAGE_NAMES:
        raise ValueError(f"unknown built-in image {name!r}.{_did_you_mean(name, BUILTIN_IMAGE_NAMES)} "
                         f"Valid names: {', '.join(BUILTIN_IMAGE_NAMES)}")
    cv2 = _cv2()
    s = BUILTIN_SIZE
    image = np.full((s, s, 3), 255, dtype=np.uint8)
    aa = cv2.LINE_AA
    c = s // 2
    if name == "circle":
        cv2.circle(image, (c, c), 130, (40, 40, 40), thickness=-1, lineType=aa)
    elif name == "star":
        vertices = _star_vertices(165.0) * [1, -1] + [c, c + 15]
        cv2.fillPoly(image, [np.round(vertices).astype(np.int32)], (90, 30, 20), lineType=aa)
    elif name == "heart":
        curve = _heart_curve(300.0, 720) * [1, -1] + [c, c - 10]
        cv2.fillPoly(image, [np.round(curve).astype(np.int32)], (40, 30, 150), lineType=aa)
    elif name == "blob":
        polygon = _polar_polygon(c, c, lambda p: 120 * (1 + 0.18 * np.sin(3 * p + 0.5) + 0.08 * np.cos(5 * p)))
        cv2.fillPoly(image, [polygon], (60, 70, 30), lineType=aa)
    elif name == "gear":
        cv2.circle(image, (c, c), 118, (50, 50, 50), thickness=-1, lineType=aa)
        for tooth in range(12):
            a = 2 * np.pi * tooth / 12
            radial, tangent = np.array([np.cos(a), -np.sin(a)]), np.array([np.sin(a), np.cos(a)])
            corners = [c + r * radial + t * tangent for r, t in ((100, -16), (160, -12), (160, 12), (100, 16))]
            cv2.fillPoly(image, [np.round(corners).astype(np.int32)], (50, 50, 50), lineType=aa)
        cv2.circle(image, (c, c), 40, (255, 255, 255), thickness=-1, lineType=aa)
    elif name == "key":
        ink = (30, 60, 90)
        cv2.circle(image, (110, c), 70, ink, thickness=-1, lineType=aa)
        cv2.circle(image, (110, c), 28, (255, 255, 255), thickness=-1, lineType=aa)
        cv2.rectangle(image, (170, c - 12), (360, c + 12), ink, thickness=-1, lineType=aa)
        for x0 in (290, 330):
            cv2.rectangle(image, (x0, c + 12), (x0 + 14, c + 60), ink, thickness=-1, lineType=aa)
    elif name == "hand":
        ink = (60, 60, 80)
        cv2.ellipse(image, (200, 270), (80, 95), 0, 0, 360, ink, thickness=-1, lineType=aa)
        for x_base, x_tip, y_tip in ((146, 140, 95), (182, 182, 60), (218, 222, 70), (254, 262, 110)):
            cv2.line(image, (x_base, 220), (x_tip, y_tip), ink, thickness=18, lineType=aa)
        cv2.line(image, (140, 300), (62, 215), ink, thickness=22, lineType=aa)  # thumb
    return image


def write_builtin_images(folder) -> list[Path]:
    """Saves every built-in image as ``folder/NAME.png`` (the folder is created); returns the paths."""
    cv2 = _cv2()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in BUILTIN_IMAGE_NAMES:
        path = folder / f"{name}.png"
        if not cv2.imwrite(str(path), builtin_image(name)):
            raise ValueError(f"{path}: OpenCV could not write the image")
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------------------- specs


def load_contour_spec(spec: str, *, n_points: int = 1000, n_per_ring: int = 250,
                      margin: float = 0.3) -> tuple[Contour, str]:
    """Loads the contour a specification string names.

    Parameters
    ----------
    spec : str
        ``"image:PATH"`` (an image file, see :func:`contour_from_image`), ``"image:builtin/NAME"`` (a
        built-in drawing, :func:`builtin_image`; no file needed; write ``image:./builtin/...`` for a real
        folder called ``builtin``) or ``"shape:NAME"`` (:func:`analytic_contour`).
    n_points, n_per_ring, margin
        Passed on to the loader.

    Returns
    -------
    contour : Contour
    name : str
        Short name: the built-in or analytic shape name, or the image file's stem.

    Raises
    ------
    ValueError
        For an unknown prefix (listing the valid forms), an unknown built-in or analytic name (listing the
        valid ones), or anything the loader rejects (messages start with the spec).
    """
    text = str(spec).strip()
    kind, sep, rest = text.partition(":")
    if sep and rest and kind == "image":
        if rest.startswith("builtin/"):
            name = rest[len("builtin/"):]
            if name not in BUILTIN_IMAGE_NAMES:
                raise ValueError(f"{text!r}: unknown built-in image {name!r}."
                                 f"{_did_you_mean(name, BUILTIN_IMAGE_NAMES)} Valid names: "
                                 f"{', '.join(BUILTIN_IMAGE_NAMES)}")
            image = builtin_image(name)
            return contour_from_image(image, n_points=n_points, n_per_ring=n_per_ring, margin=margin,
                                      name=text), name
        contour = contour_from_image(rest, n_points=n_points, n_per_ring=n_per_ring, margin=margin, name=text)
        return contour, Path(rest).stem or "image"
    if sep and rest and kind == "shape":
        if rest not in SHAPE_NAMES:
            raise ValueError(f"{text!r}: unknown analytic shape {rest!r}.{_did_you_mean(rest, SHAPE_NAMES)} "
                             f"Valid shapes: {', '.join(SHAPE_NAMES)}")
        return analytic_contour(rest, n_points=n_points, n_per_ring=n_per_ring, margin=margin), rest
    raise ValueError(f"bad contour spec {text!r}; valid forms: {'; '.join(CONTOUR_SPEC_FORMS)}")
