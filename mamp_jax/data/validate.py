"""Checks of raw demonstrations: numeric, finite, ``(T, dim)`` arrays of one ``dim``.

Also the integer / real type tests the other preprocessing modules share for their settings.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

__all__ = ["validate_demo", "validate_demos"]


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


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
