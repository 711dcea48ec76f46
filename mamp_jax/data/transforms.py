"""Array operations on demonstrations: smoothing, resampling, subsampling, bending to a goal, padding, windows.

Each takes validated ``(T, dim)`` arrays (or their padded stack) and returns new arrays; :func:`~mamp_jax.data.
preprocess.prepare` chains them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import splev, splprep

from .validate import _is_int, _is_real

__all__ = [
    "bend_to_goals",
    "imitation_windows",
    "pad_edge",
    "resample_arclength",
    "smooth_spline",
    "subsample_time",
]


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
