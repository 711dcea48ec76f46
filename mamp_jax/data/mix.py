"""Multi-goal sets built from single-goal ones: shapes placed side by side.

Each component (e.g. a LASA shape, a folder of LAIR demos) is scaled to a common size and translated so
that its goal lands on a row of goals ``spacing`` shape-sizes apart. With ``spacing < 1`` the shapes'
start regions overlap while their goals stay apart: the hard case for multi-goal learning (a start must
be sent to its own goal although another shape's demos pass nearby).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["place_side_by_side"]


def _goal(demos: Sequence[np.ndarray]) -> np.ndarray:
    return np.mean([d[-1] for d in demos], axis=0)


def _size(demos: Sequence[np.ndarray]) -> float:
    points = np.concatenate(list(demos))
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def place_side_by_side(groups: Sequence[Sequence[np.ndarray]], spacing: float = 0.6,
                       names: Sequence[str] | None = None) -> list[np.ndarray]:
    """Demonstrations of every group, rescaled and shifted so the groups' goals differ.

    Parameters
    ----------
    groups : sequence of sequences of arrays ``(T_i, dim)``
        One single-goal set of demonstrations per future goal, all of the same ``dim``.
    spacing : float
        Distance between consecutive goals along the first axis, in units of the common shape size
        (the mean bounding-box diagonal of the groups, which also keeps the data units of the inputs).
    names : sequence of str, optional
        Group names for error messages.

    Returns
    -------
    list of np.ndarray
        All demonstrations, group after group, in the units of the inputs' mean size.
    """
    names = list(names) if names is not None else [f"group {i}" for i in range(len(groups))]
    if len(groups) < 2:
        raise ValueError(f"a side-by-side set needs at least 2 groups, got {len(groups)}")
    if not 0 < spacing < np.inf:
        raise ValueError(f"spacing must be a finite number > 0, got {spacing}")
    dims = {name: {np.asarray(d).shape[-1] for d in group} for name, group in zip(names, groups)}
    if any(not group for group in groups):
        raise ValueError(f"empty group among {names}")
    if len(set().union(*dims.values())) != 1:
        raise ValueError(f"groups have different state dimensions: {dims}")
    sizes = [_size(group) for group in groups]
    for name, size in zip(names, sizes):
        if not size > 0:
            raise ValueError(f"{name}: demonstrations span no distance (all points equal)")
    common = float(np.mean(sizes))
    dim = next(iter(dims[names[0]]))
    out = []
    for k, (group, size) in enumerate(zip(groups, sizes)):
        scale = common / size
        target = np.zeros(dim)
        target[0] = k * spacing * common
        goal = _goal(group)
        out.extend([(np.asarray(d, np.float64) - goal) * scale + target for d in group])
    return out
