"""The workspace box that normalisation maps to ``[-1, 1]``: its bounds and the check that float32 can hold them.

Shared by demonstrations (:func:`~mamp_jax.data.preprocess.prepare`) and closed contours
(:mod:`mamp_jax.data.contour`), so both are normalised the same way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .validate import _is_real

__all__ = ["check_workspace", "workspace_bounds"]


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
