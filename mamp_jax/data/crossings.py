"""Where demonstrations of different goals cross: paths that no first-order field can both follow.

The integral curves of an autonomous field ``x' = f(x)`` never meet, since ``f`` has one value per point.
Where two planar demonstrations heading to different goals intersect, a learned policy
``x_{t+1} = x_t + dt * f(x_t)`` can follow at most one of them through the crossing. The other one
deviates there, and may be carried to the wrong goal. That is a property of the data, not of the
training: :func:`crossing_pairs` finds such pairs before any model is trained.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["crossing_pairs", "count_crossings"]

_ROWS = 256  # segments of the first path per block: bounds the (rows, m) temporaries to a few MB


def _orientation(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sign of the turn o -> a -> b (2-D cross product), broadcast over leading axes."""
    (ax, ay), (bx, by) = np.moveaxis(a - o, -1, 0), np.moveaxis(b - o, -1, 0)
    return np.sign(ax * by - ay * bx)


def count_crossings(a: np.ndarray, b: np.ndarray) -> int:
    """Number of proper crossings between the polylines ``a`` ``(n, 2)`` and ``b`` ``(m, 2)``.

    Segments that only touch or overlap on a line are not counted (a crossing changes sides strictly).
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != 2 or b.shape[1] != 2:
        raise ValueError(f"count_crossings needs two planar paths (n, 2) and (m, 2), got {a.shape} and {b.shape}")
    if len(a) < 2 or len(b) < 2:
        return 0
    if np.any(a.max(0) < b.min(0)) or np.any(b.max(0) < a.min(0)):  # bounding boxes apart
        return 0
    q0, q1 = b[None, :-1], b[None, 1:]
    starts, ends = a[:-1, None], a[1:, None]  # the segments of a, (n - 1, 1, 2)
    total = 0
    for block in range(0, len(starts), _ROWS):
        p0, p1 = starts[block:block + _ROWS], ends[block:block + _ROWS]
        sides_of_p = _orientation(q0, q1, p0) * _orientation(q0, q1, p1)
        sides_of_q = _orientation(p0, p1, q0) * _orientation(p0, p1, q1)
        total += int(np.sum((sides_of_p < 0) & (sides_of_q < 0)))
    return total


def crossing_pairs(demos: Sequence[np.ndarray], goal_ids: Sequence[int]) -> list[tuple[int, int, int]]:
    """Pairs of planar demonstrations with different goals whose paths cross.

    Parameters
    ----------
    demos : sequence of arrays ``(T_i, 2)``
        Demonstrations (any units), without padding.
    goal_ids : sequence of int, one per demonstration
        The goal each demonstration ends at (e.g. ``Dataset.goal_ids``).

    Returns
    -------
    list of ``(i, j, crossings)``
        Demonstration indices ``i < j`` with ``goal_ids[i] != goal_ids[j]`` and the number of times
        their paths cross (at least 1). Empty when no such pair crosses.
    """
    if len(demos) != len(goal_ids):
        raise ValueError(f"crossing_pairs: {len(demos)} demonstrations but {len(goal_ids)} goal ids")
    found = []
    for i in range(len(demos)):
        for j in range(i + 1, len(demos)):
            if goal_ids[i] != goal_ids[j]:
                n = count_crossings(demos[i], demos[j])
                if n:
                    found.append((i, j, n))
    return found
