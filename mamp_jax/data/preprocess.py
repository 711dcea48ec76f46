"""Turns raw demonstrations into a normalised, windowed :class:`~mamp_jax.data.types.Dataset`.

Pipeline of :func:`prepare`: validate -> (smooth) -> (resample by arc length) -> workspace bounds ->
normalise to ``[-1, 1]`` -> edge pad -> imitation windows -> goals by k-means -> velocity bounds.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import splev, splprep

from .types import Dataset, normalize

__all__ = [
    "validate_demo",
    "validate_demos",
    "workspace_bounds",
    "resample_arclength",
    "smooth_spline",
    "pad_edge",
    "imitation_windows",
    "kmeans_goals",
    "prepare",
    "subsample_time",
]


def validate_demo(demo, label: str) -> np.ndarray:
    """Checks one demonstration and returns it as a float64 array.

    Parameters
    ----------
    demo : array_like
        ``(T, dim)`` positions.
    label : str
        How to name the demonstration in error messages (e.g. ``"demos: demo 3"`` or a file name).

    Returns
    -------
    np.ndarray
        ``(T, dim)`` float64 copy.

    Raises
    ------
    ValueError
        If the array is not numeric (or complex), not 2-D, has no columns, has fewer than 2 points,
        has more columns than rows (a transposed ``(dim, T)`` array), or holds NaN/inf (the message
        gives the first bad row).
    """
    try:
        raw = np.asarray(demo)
        complex_values = np.iscomplexobj(raw)
        array = None if complex_values else np.array(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"{label}: not a numeric array ({error})") from None
    if complex_values:
        raise ValueError(f"{label}: complex values are not positions (dtype {raw.dtype})")
    if array.ndim != 2:
        raise ValueError(f"{label}: expected a 2-D array (T, dim), got shape {array.shape}")
    if array.shape[1] < 1:
        raise ValueError(f"{label}: expected at least one coordinate column, got shape {array.shape}")
    if array.shape[0] < 2:
        raise ValueError(f"{label}: needs at least 2 points, got {array.shape[0]}")
    if array.shape[1] > array.shape[0]:
        raise ValueError(
            f"{label}: shape {array.shape} has more coordinates ({array.shape[1]}) than points "
            f"({array.shape[0]}); is it stored transposed? expected (T, dim) with T points as rows"
        )
    finite = np.isfinite(array)
    if not finite.all():
        row = int(np.argmin(finite.all(axis=1)))
        raise ValueError(f"{label}: non-finite value (NaN/inf) at row {row}: {array[row].tolist()}")
    return array


def validate_demos(demos: Sequence, source: str = "demos") -> list[np.ndarray]:
    """Checks a list of demonstrations and returns float64 copies.

    Parameters
    ----------
    demos : sequence of array_like
        ``n_demos`` arrays, each ``(T_i, dim)``; lengths may differ, ``dim`` may not.
        A ``(n_demos, T, dim)`` array is accepted too.
    source : str
        Name of where the demonstrations came from, used in error messages.

    Returns
    -------
    list of np.ndarray
        ``n_demos`` float64 arrays ``(T_i, dim)``.

    Raises
    ------
    ValueError
        For an empty list, a single ``(T, dim)`` array instead of a list, or any demonstration failing
        :func:`validate_demo`, or mismatched ``dim``; messages name ``source`` and the demo index.
    """
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        raise ValueError(f"{source}: got a single (T, dim) array; pass a list of demonstrations")
    if isinstance(demos, np.ndarray) and demos.dtype != object and demos.ndim != 3:
        raise ValueError(f"{source}: expected a list of (T, dim) arrays or an (n_demos, T, dim) array, "
                         f"got an array of shape {demos.shape}")
    if demos is None or isinstance(demos, (str, bytes, dict)) or not hasattr(demos, "__iter__"):
        raise ValueError(f"{source}: expected a list of (T, dim) arrays, got {type(demos).__name__}")
    demos = list(demos)
    if len(demos) == 0:
        raise ValueError(f"{source}: no demonstrations")
    checked = [validate_demo(demo, f"{source}: demo {i}") for i, demo in enumerate(demos)]
    dim = checked[0].shape[1]
    for i, demo in enumerate(checked):
        if demo.shape[1] != dim:
            raise ValueError(
                f"{source}: demo 0 has dimension {dim} but demo {i} has dimension {demo.shape[1]}"
            )
    return checked


def workspace_bounds(demos: Sequence[np.ndarray], margin: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box around all demonstrations, enlarged by a margin.

    Each axis range ``[lo, hi]`` grows by ``margin * (hi - lo) / 2`` on each side, so the total width
    is ``(1 + margin) * (hi - lo)`` (CONDOR's convention). An axis of zero range gets width
    ``1 + margin`` (data units) around its value, so normalising never divides by zero.

    Parameters
    ----------
    demos : sequence of np.ndarray
        Arrays ``(T_i, dim)``.
    margin : float
        Non-negative total relative enlargement.

    Returns
    -------
    x_min, x_max : np.ndarray
        ``(dim,)`` float64 lower and upper bounds.
    """
    if not _is_real(margin) or not 0 <= margin < np.inf:
        raise ValueError(f"workspace margin must be a finite number >= 0, got {margin!r}")
    if len(demos) == 0:
        raise ValueError("workspace_bounds: no demonstrations")
    points = np.concatenate([np.asarray(demo, dtype=np.float64) for demo in demos], axis=0)
    lo, hi = points.min(axis=0), points.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):  # huge coordinates give inf; prepare reports them
        span = hi - lo
        degenerate = span <= 1e-12 * np.maximum(1.0, np.abs(lo))
        span = np.where(degenerate, 1.0, span)
        center = 0.5 * (lo + hi)
        half_width = 0.5 * (1.0 + margin) * span
        return center - half_width, center + half_width


def resample_arclength(demo: np.ndarray, n_points: int) -> np.ndarray:
    """Resamples a path to points equally spaced along its arc length.

    Linear interpolation along the cumulative distance; the first and last points are kept exactly.
    Standstills (repeated points) are dropped, so timing information is lost on purpose.

    Parameters
    ----------
    demo : np.ndarray
        ``(T, dim)`` positions.
    n_points : int
        Number of output points, at least 2.

    Returns
    -------
    np.ndarray
        ``(n_points, dim)`` float64.
    """
    if not _is_int(n_points) or n_points < 2:
        raise ValueError(f"resample: n_points must be an integer >= 2, got {n_points!r}")
    demo = np.asarray(demo, dtype=np.float64)
    # Distances of the demo scaled to unit size: tiny coordinates would underflow when squared.
    scale = np.abs(demo).max() if demo.size else 0.0
    unit = demo / scale if 0.0 < scale < np.inf else demo
    steps = np.linalg.norm(np.diff(unit, axis=0), axis=1)
    # np.interp needs strictly increasing distances: drop points that do not move.
    moving = np.concatenate([[True], steps > 0])
    points = demo[moving]
    distance = np.concatenate([[0.0], np.cumsum(steps[steps > 0])])
    if distance[-1] == 0.0:
        return np.repeat(demo[:1], n_points, axis=0)
    targets = np.linspace(0.0, distance[-1], n_points)
    resampled = np.stack(
        [np.interp(targets, distance, points[:, axis]) for axis in range(demo.shape[1])], axis=1
    )
    resampled[0], resampled[-1] = demo[0], demo[-1]
    return resampled


_MAX_SPLINE_DIM = 10  # splprep fits at most 10 coordinates

# Weight of the first and last points in the smoothing fit: large, so the start and the goal stay put.
_ENDPOINT_WEIGHT = 100.0


def smooth_spline(demo: np.ndarray, smoothing: float) -> np.ndarray:
    """Smooths a demonstration with a parametric smoothing spline (``scipy.interpolate.splprep``).

    The spline is parametrised by the sample index (time), so the velocity profile and standstills are
    kept, and evaluated at the same ``T`` instants. The smoothing condition is
    ``sum of squared residuals <= smoothing * T``, i.e. ``smoothing`` is roughly the mean squared
    deviation allowed, in squared data units. Start and end points are weighted heavily so they stay
    (almost) fixed.

    Parameters
    ----------
    demo : np.ndarray
        ``(T, dim)`` positions, ``dim <= 10`` (a FITPACK limit).
    smoothing : float
        Non-negative smoothing factor; 0 returns an unchanged copy.

    Returns
    -------
    np.ndarray
        ``(T, dim)`` float64.
    """
    if not _is_real(smoothing) or not 0 <= smoothing < np.inf:
        raise ValueError(f"smoothing must be a finite number >= 0, got {smoothing!r}")
    demo = np.asarray(demo, dtype=np.float64)
    if smoothing == 0:
        return demo.copy()
    if not 1 <= demo.shape[1] <= _MAX_SPLINE_DIM:
        raise ValueError(f"smoothing works on 1 to {_MAX_SPLINE_DIM} coordinates (a FITPACK limit), "
                         f"got a demonstration of shape {demo.shape}; use smoothing=0")
    n_steps = demo.shape[0]
    degree = min(3, n_steps - 1)
    time = np.linspace(0.0, 1.0, n_steps)
    weights = np.ones(n_steps)
    weights[[0, -1]] = _ENDPOINT_WEIGHT
    tck, _ = splprep(list(demo.T), w=weights, u=time, k=degree, s=smoothing * n_steps)
    return np.stack(splev(time, tck), axis=1)


def pad_edge(demos: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pads demonstrations to a common length by repeating their last point.

    Parameters
    ----------
    demos : sequence of np.ndarray
        ``n_demos`` arrays ``(T_i, dim)``.

    Returns
    -------
    padded : np.ndarray
        ``(n_demos, T_max, dim)`` float64.
    lengths : np.ndarray
        ``(n_demos,)`` int64 original lengths ``T_i``.
    """
    if len(demos) == 0:
        raise ValueError("pad_edge: no demonstrations")
    lengths = np.array([len(demo) for demo in demos], dtype=np.int64)
    t_max = int(lengths.max())
    padded = np.stack([
        np.pad(np.asarray(demo, np.float64), ((0, t_max - len(demo)), (0, 0)), mode="edge") for demo in demos
    ])
    return padded, lengths


def imitation_windows(padded: np.ndarray, lengths: np.ndarray, window: int) -> np.ndarray:
    """Short future segments of each demonstration, the targets for imitation.

    ``windows[i, t, k] = padded[i, min(t + k, lengths[i] - 1)]``: each window starts at point ``t`` and
    is clipped at the demonstration's last real point (the goal), also inside the padding.

    Parameters
    ----------
    padded : np.ndarray
        ``(n_demos, T, dim)`` edge-padded demonstrations.
    lengths : np.ndarray
        ``(n_demos,)`` real lengths.
    window : int
        Points per window, at least 1.

    Returns
    -------
    np.ndarray
        ``(n_demos, T, window, dim)``, same dtype as ``padded``.
    """
    if not _is_int(window) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    n_demos, n_steps, _ = padded.shape
    last = np.asarray(lengths).reshape(n_demos, 1, 1) - 1
    index = np.minimum(np.arange(n_steps)[None, :, None] + np.arange(window)[None, None, :], last)
    return padded[np.arange(n_demos)[:, None, None], index]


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


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_settings(source: str, n_goals, window, margin, resample, smoothing, seed) -> None:
    """The hyperparameters of :func:`prepare`, named as the config keys they come from."""
    if not _is_int(n_goals) or n_goals < 1:
        raise ValueError(f"{source}: n_goals must be an integer >= 1, got {n_goals!r}")
    if not _is_int(window) or window < 1:
        raise ValueError(f"{source}: window must be an integer >= 1, got {window!r}")
    if not _is_real(margin) or not 0 <= margin < np.inf:
        raise ValueError(f"{source}: workspace margin must be a finite number >= 0, got {margin!r}")
    if resample is not None and (not _is_int(resample) or resample < 2):
        raise ValueError(f"{source}: resample must be None or an integer >= 2, got {resample!r}")
    if not _is_real(smoothing) or not 0 <= smoothing < np.inf:
        raise ValueError(f"{source}: smoothing must be a finite number >= 0, got {smoothing!r}")
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"{source}: seed must be an integer >= 0, got {seed!r}")


def _check_goals(source: str, end_points: np.ndarray, n_goals: int) -> None:
    n_demos, n_distinct = len(end_points), len(np.unique(end_points, axis=0))
    if n_goals > n_demos:
        raise ValueError(f"{source}: cannot find more goals (n_goals={n_goals}) than demonstrations ({n_demos})")
    if n_goals > n_distinct:
        raise ValueError(f"{source}: cannot find {n_goals} goals (n_goals): only {n_distinct} distinct end points "
                         f"among the {n_demos} demonstrations")


def check_workspace(source: str, x_min: np.ndarray, x_max: np.ndarray) -> None:
    """The bounds must survive the float32 the model keeps them in, with a non-zero width (else a
    ``ValueError`` naming ``source``)."""
    with np.errstate(over="ignore", invalid="ignore"):
        lo, hi = x_min.astype(np.float32), x_max.astype(np.float32)
        bad = ~(np.isfinite(lo) & np.isfinite(hi) & np.isfinite(hi - lo) & (hi > lo))
    if bad.any():
        axis = int(np.argmax(bad))
        raise ValueError(f"{source}: coordinates out of range on axis {axis}: workspace [{x_min[axis]:g}, "
                         f"{x_max[axis]:g}] is not representable in float32 with a non-zero width; rescale or "
                         f"centre the data")


def _as_f32(array) -> np.ndarray:
    return np.asarray(array, dtype=np.float32)


def _step_bounds(demos: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis min/max of consecutive differences of the demonstrations, with 0 included.

    Equal to the min/max over ``windows[:, :, 1:] - windows[:, :, :-1]`` at real points ``t < length``
    for any window of 2 or more points: those differences are demonstration steps, or 0 where the
    window is clipped at the goal (which always happens at ``t = length - 1``).
    """
    steps = np.concatenate([np.diff(demo, axis=0) for demo in demos], axis=0)
    return np.minimum(steps.min(axis=0), 0.0), np.maximum(steps.max(axis=0), 0.0)


def prepare(
    demos: Sequence,
    *,
    n_goals: int = 1,
    window: int = 15,
    margin: float = 0.3,
    resample: int | None = None,
    smoothing: float = 0.0,
    seed: int = 0,
    source: str = "demos",
    space: str = "euclidean",
    max_points: int | None = None,
    end_at_goal: bool = False,
) -> Dataset:
    """Builds a training :class:`Dataset` from raw demonstrations.

    Parameters
    ----------
    demos : sequence of array_like
        ``n_demos`` arrays ``(T_i, dim)`` in data units.
    n_goals : int
        Number of goals to find by k-means on the normalised end points.
    window : int
        Points per imitation window.
    margin : float
        Workspace margin, see :func:`workspace_bounds`.
    resample : int or None
        If given, resample every demonstration to this many points equally spaced in arc length.
    smoothing : float
        Smoothing factor of :func:`smooth_spline` (0 = none); applied before resampling.
    seed : int
        Seed of the k-means initialisation.
    source : str
        Name of the data used in error messages.
    max_points : int or None
        If given, demonstrations longer than this are subsampled in time, all with one stride
        ``ceil(longest / max_points)`` (the last point kept), so their relative speeds stay as recorded:
        :func:`subsample_time`. Applied after smoothing, before resampling.
    end_at_goal : bool
        Bend each demonstration so that it ends exactly on its goal (the centroid of its cluster of end
        points): :func:`bend_to_goals`. Hand-drawn demonstrations of one goal end a few units apart (LAIR:
        up to 6.6 px from their centroid); left as they are, imitation asks the field to stop at each end
        while the stability loss pulls every start to the centroid. Euclidean coordinates only.
    space : str
        State space (:func:`mamp_jax.manifolds.space_for`): ``"euclidean"``, or parts such as ``"R3xS3"``.
        Sphere parts are normalised to unit length (a part of zero norm is an error), S^3 parts (quaternions)
        made sign-continuous along each demonstration, and left out of the workspace normalisation (their
        bounds are ``[-1, 1]``, so normalising leaves them unchanged); their per-step velocity bounds are
        symmetric, ``+-`` the largest step of any sphere coordinate, so the field can turn either way.

    Returns
    -------
    Dataset
        numpy arrays: float32 ``demos (n_demos, T, dim)``, ``windows (n_demos, T, window, dim)``,
        ``goals (n_goals, dim)``, ``x_min``/``x_max``/``vel_min``/``vel_max (dim,)``; int32
        ``lengths`` and ``goal_ids (n_demos,)``.

    Raises
    ------
    ValueError
        Prefixed with ``source``: anything :func:`validate_demos` rejects; an out-of-range setting
        (``n_goals``/``window`` < 1, negative or non-finite margin or smoothing, ``resample`` < 2); a
        demonstration shorter than ``window`` (after resampling) or one that does not move; coordinates
        whose workspace does not fit float32; more goals than demonstrations or distinct end points.
    """
    _check_settings(source, n_goals, window, margin, resample, smoothing, seed)
    checked = validate_demos(demos, source)
    if smoothing > 0:
        if checked[0].shape[1] > _MAX_SPLINE_DIM:
            raise ValueError(f"{source}: smoothing works on at most {_MAX_SPLINE_DIM} coordinates (a FITPACK "
                             f"limit), the demonstrations have {checked[0].shape[1]}; use smoothing=0")
        checked = [smooth_spline(demo, smoothing) for demo in checked]
    if max_points is not None:
        if not _is_int(max_points) or max_points < 2:
            raise ValueError(f"{source}: max_points must be an integer >= 2, got {max_points!r}")
        checked = subsample_time(checked, max_points)
    sphere_parts = _sphere_parts(space, checked[0].shape[1], source)
    on_sphere = np.zeros(checked[0].shape[1], bool)
    for part, _ in sphere_parts:
        on_sphere[part] = True
    checked = [_on_spheres(demo, sphere_parts, f"{source}: demo {i}") for i, demo in enumerate(checked)]
    if resample is not None:
        checked = [_on_spheres(resample_arclength(demo, resample), sphere_parts, source) for demo in checked]
    checked = _align_quaternion_signs(checked, sphere_parts)
    for i, demo in enumerate(checked):
        if len(demo) < window:
            raise ValueError(f"{source}: demo {i} has {len(demo)} points, fewer than the training window "
                             f"(window={window}); use a smaller window or longer demonstrations")
    x_min, x_max = workspace_bounds(checked, margin)
    for part, _ in sphere_parts:
        x_min[part], x_max[part] = -1.0, 1.0
    check_workspace(source, x_min, x_max)
    normalised = [normalize(demo, x_min, x_max) for demo in checked]
    for i, demo in enumerate(normalised):
        as_f32 = demo.astype(np.float32)
        if (as_f32 == as_f32[0]).all():
            raise ValueError(f"{source}: demo {i} does not move (all its {len(demo)} points are equal, within "
                             f"float32 precision of the workspace); remove it")
    end_points = np.stack([demo[-1] for demo in normalised])
    _check_goals(source, end_points, n_goals)
    goals, goal_ids = kmeans_goals(end_points, n_goals, seed)
    for part, _ in sphere_parts:  # a centroid of unit vectors lies inside the sphere: put it back on
        goals[:, part] /= np.linalg.norm(goals[:, part], axis=1, keepdims=True)
    if end_at_goal:
        normalised = bend_to_goals(normalised, goals[goal_ids], ~on_sphere)
    padded, lengths = pad_edge(normalised)
    windows = imitation_windows(padded, lengths, window)
    vel_min, vel_max = _step_bounds(normalised)
    if sphere_parts:
        largest = max(np.abs(vel_min[on_sphere]).max(), np.abs(vel_max[on_sphere]).max())
        vel_min, vel_max = np.where(on_sphere, -largest, vel_min), np.where(on_sphere, largest, vel_max)
    return Dataset(
        demos=_as_f32(padded),
        lengths=lengths.astype(np.int32),
        windows=_as_f32(windows),
        goals=_as_f32(goals),
        goal_ids=goal_ids.astype(np.int32),
        x_min=_as_f32(x_min),
        x_max=_as_f32(x_max),
        vel_min=_as_f32(vel_min),
        vel_max=_as_f32(vel_max),
    )


def bend_to_goals(demos: Sequence[np.ndarray], targets: np.ndarray, coordinates: np.ndarray | None = None
                  ) -> list[np.ndarray]:
    """Each demonstration ``(T_i, dim)`` plus ``h(s) * (target_i - end_i)`` with the smoothstep
    ``h(s) = 3 s^2 - 2 s^3`` of its normalised time ``s`` in [0, 1]: the start point and the start and end
    velocities are kept, the end lands on ``targets[i]`` ``(dim,)``. ``coordinates`` ``(dim,)`` bool limits the
    bend to those coordinates (default: all)."""
    out = []
    for demo, target in zip(demos, targets):
        s = np.linspace(0.0, 1.0, len(demo))[:, None]
        offset = np.asarray(target, demo.dtype) - demo[-1]
        if coordinates is not None:
            offset = np.where(coordinates, offset, 0.0)
        out.append(demo + (3 * s**2 - 2 * s**3) * offset)
    return out


def subsample_time(demos: Sequence[np.ndarray], max_points: int) -> list[np.ndarray]:
    """Every ``stride``-th point of each demonstration ``(T_i, dim)``, its last point always kept, with one
    ``stride = ceil(max_i T_i / max_points)`` for all; unchanged when the longest has ``<= max_points``."""
    stride = -(-max(len(d) for d in demos) // max_points)
    if stride <= 1:
        return list(demos)
    out = []
    for demo in demos:
        keep = np.arange(0, len(demo), stride)
        if keep[-1] != len(demo) - 1:
            keep = np.append(keep, len(demo) - 1)
        out.append(demo[keep])
    return out


def _sphere_parts(space: str, dim: int, source: str) -> list[tuple[slice, bool]]:
    """``(slice, is_quaternion)`` of each sphere part of ``space`` for ``dim``-coordinate demonstrations."""
    from ..manifolds import space_for

    try:
        parsed = space_for(space, dim)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
    return [(s, p.size == 4) for p, s in zip(parsed.parts, parsed.slices) if p.kind == "S"]


def _on_spheres(demo: np.ndarray, parts: list[tuple[slice, bool]], label: str) -> np.ndarray:
    """``demo (T, dim)`` with unit sphere parts and sign-continuous quaternions."""
    if not parts:
        return demo
    demo = demo.copy()
    for part, is_quaternion in parts:
        norms = np.linalg.norm(demo[:, part], axis=1, keepdims=True)
        if (norms < 1e-6).any():
            t = int(np.argmin(norms))
            raise ValueError(f"{label}: point {t} has a sphere part (coordinates {part.start}-{part.stop - 1}) of "
                             f"norm {float(norms[t, 0]):.3g}; unit vectors / quaternions are expected there")
        demo[:, part] /= norms
        if is_quaternion:
            dots = np.sum(demo[1:, part] * demo[:-1, part], axis=1)
            signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
            demo[:, part] *= signs[:, None]
    return demo


def _align_quaternion_signs(demos: list[np.ndarray], parts: list[tuple[slice, bool]]) -> list[np.ndarray]:
    """Whole demonstrations flipped (``q -> -q``, the same rotations) so that demonstrations ending at one
    orientation end on the same sign: each demo's last quaternion takes the sign of the most aligned (in
    ``|dot|``) last quaternion of the demos before it, if that one is within ~50 degrees (``|dot| > 0.9``;
    demos ending at other orientations keep their sign). Sign continuity along each demo leaves its end sign
    to chance when the goal has ``w`` near 0 (the iiwa's tool-down grasp): the two signs then sit 2 apart
    in R^4 and k-means would split the goals by sign instead of by place."""
    quaternions = [part for part, is_quaternion in parts if is_quaternion]
    if not quaternions:
        return demos
    out = [demo.copy() for demo in demos]
    for part in quaternions:
        ends = [out[0][-1, part]]
        for demo in out[1:]:
            dots = np.array([float(demo[-1, part] @ e) for e in ends])
            best = dots[np.argmax(np.abs(dots))]
            if best < -0.9:  # the same end orientation (within ~50 degrees) on the other sign
                demo[:, part] *= -1.0
            ends.append(demo[-1, part])
    return out


def stack_datasets(datasets: Sequence[Dataset]) -> Dataset:
    """One :class:`Dataset` with a leading axis over ``datasets`` of different sizes (for ``vmap``).

    Every dataset must have the same ``dim``, window and number of goals. Shorter demonstrations are
    edge-padded in time (their ``lengths`` keep the real size) and missing demonstrations are added as
    padding entries of length 0, which training never samples and metrics leave out.
    """
    if not datasets:
        raise ValueError("stack_datasets: no datasets given")
    shapes = {(d.dim, d.windows.shape[-2], d.n_goals) for d in datasets}
    if len(shapes) != 1:
        raise ValueError(f"stack_datasets: datasets differ in (dim, window, n_goals): {sorted(shapes)}")
    n_demos = max(d.n_demos for d in datasets)
    T = max(d.demos.shape[1] for d in datasets)

    def pad(d: Dataset) -> Dataset:
        extra_t = T - d.demos.shape[1]
        demos = np.pad(np.asarray(d.demos), ((0, 0), (0, extra_t), (0, 0)), mode="edge")
        windows = np.pad(np.asarray(d.windows), ((0, 0), (0, extra_t), (0, 0), (0, 0)), mode="edge")
        extra_n = n_demos - d.n_demos
        demos = np.concatenate([demos, np.repeat(demos[:1], extra_n, axis=0)])
        windows = np.concatenate([windows, np.repeat(windows[:1], extra_n, axis=0)])
        lengths = np.concatenate([np.asarray(d.lengths), np.zeros(extra_n, np.int32)])
        goal_ids = np.concatenate([np.asarray(d.goal_ids), np.full(extra_n, -1, np.int32)])
        return d._replace(demos=demos, windows=windows, lengths=lengths, goal_ids=goal_ids)

    padded = [pad(d) for d in datasets]
    return Dataset(*[np.stack([np.asarray(getattr(d, f)) for d in padded]) for f in Dataset._fields])
