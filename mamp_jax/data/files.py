"""Demonstrations from ``.npy``, ``.npz`` and ``.csv`` files (e.g. the LAIR drawings)."""

from __future__ import annotations

import glob
import os
import re
import warnings

import numpy as np

from .preprocess import validate_demo

__all__ = ["SUPPORTED_SUFFIXES", "file_labels", "load_files"]

SUPPORTED_SUFFIXES: tuple[str, ...] = (".npy", ".npz", ".csv")

_DEMO_COLUMNS = ("demo", "demo_id")


def _natural_key(path: str) -> list:
    """Sort key that orders ``demo_2`` before ``demo_10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path)]


def _is_supported(path: str) -> bool:
    return os.path.splitext(path)[1].lower() in SUPPORTED_SUFFIXES


def _resolve(pattern: str) -> list[str]:
    """Files named by a folder, a glob or a single path, in natural sort order."""
    if not pattern.strip():
        raise ValueError("files: empty path or pattern")
    if os.path.isdir(pattern):
        try:
            names = [os.path.join(pattern, name) for name in os.listdir(pattern)]
        except OSError as error:
            raise ValueError(f"{pattern}: cannot list folder ({error})") from None
        paths = [path for path in names if os.path.isfile(path) and _is_supported(path)]
        if not paths:
            raise ValueError(f"{pattern}: folder has no {'/'.join(SUPPORTED_SUFFIXES)} files")
    elif glob.has_magic(pattern):
        matches = [path for path in glob.glob(pattern) if os.path.isfile(path)]
        paths = [path for path in matches if _is_supported(path)]
        if not paths:
            found = f" (matched only unsupported files: {matches[0]}, ...)" if matches else ""
            raise ValueError(f"{pattern}: no {'/'.join(SUPPORTED_SUFFIXES)} file matches{found}")
    elif os.path.isfile(pattern):
        if not _is_supported(pattern):
            expected = ", ".join(SUPPORTED_SUFFIXES)
            raise ValueError(f"{pattern}: unsupported file type, expected one of {expected}")
        paths = [pattern]
    else:
        raise ValueError(f"{pattern}: no such file or folder")
    return sorted(paths, key=_natural_key)


def _split_array(array: np.ndarray, label: str) -> list[tuple[np.ndarray, str]]:
    """``(T, d)`` -> one demo; ``(n, T, d)`` -> ``n`` demos (``(1, T, d)`` included)."""
    if array.ndim == 2:
        return [(array, label)]
    if array.ndim == 3:
        if len(array) == 0:
            raise ValueError(f"{label}: holds no demonstrations (shape {array.shape})")
        if len(array) == 1:
            return [(array[0], label)]
        return [(demo, f"{label} (demo {i})") for i, demo in enumerate(array)]
    raise ValueError(f"{label}: expected an array of shape (T, d), (1, T, d) or (n, T, d), got {array.shape}")


_NPY_MAGIC, _ZIP_MAGIC = b"\x93NUMPY", b"PK\x03\x04"


def _read_npy(path: str) -> list[tuple[np.ndarray, str]]:
    try:
        with open(path, "rb") as file:
            magic = file.read(6)
    except OSError as error:
        raise ValueError(f"{path}: cannot read .npy file ({error})") from None
    if not magic.startswith((_NPY_MAGIC, _ZIP_MAGIC)):  # numpy would call anything else pickled data
        raise ValueError(f"{path}: cannot read .npy file (no NumPy header: not written by numpy.save)")
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as error:  # numpy raises several types for corrupt files
        raise ValueError(f"{path}: cannot read .npy file ({error})") from None
    if not isinstance(array, np.ndarray):  # np.load opens a zip archive whatever the suffix
        array.close()
        raise ValueError(f"{path}: is an .npz archive, not an .npy file; rename it to .npz")
    return _split_array(array, path)


def _read_npz(path: str) -> list[tuple[np.ndarray, str]]:
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as error:
        raise ValueError(f"{path}: cannot read .npz file ({error})") from None
    if isinstance(loaded, np.ndarray):
        raise ValueError(f"{path}: is an .npy array, not an .npz archive; rename it to .npy")
    try:
        with loaded as archive:
            arrays = [(archive[key], f"{path}[{key}]") for key in archive.files]
    except Exception as error:
        raise ValueError(f"{path}: cannot read .npz file ({error})") from None
    if not arrays:
        raise ValueError(f"{path}: .npz file holds no arrays")
    return [part for array, label in arrays for part in _split_array(array, label)]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except (ValueError, OverflowError):
        return False
    return True


def _first_data_line(path: str) -> str:
    with open(path, encoding="utf-8") as file:
        for line in file:
            if line.strip() and not line.lstrip().startswith("#"):
                return line
    return ""


def _read_csv(path: str) -> list[tuple[np.ndarray, str]]:
    try:
        first_line = _first_data_line(path)
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: cannot read .csv file ({error})") from None
    if not first_line:
        raise ValueError(f"{path}: .csv file has no data rows")
    if "," not in first_line:
        other = next((sep for sep in (";", "\t", "|") if sep in first_line), None)
        if other is not None:
            raise ValueError(f"{path}: .csv files must be comma separated, the first line uses {other!r}")
    fields = [field.strip() for field in first_line.split(",")]
    # A header names at least one column; an empty field alone (e.g. "1,") is a bad data row instead.
    has_header = any(field and not _is_number(field) for field in fields)
    try:
        with warnings.catch_warnings():  # numpy warns about blank lines, which are fine here
            warnings.filterwarnings("ignore", message="Input line", category=UserWarning)
            table = np.loadtxt(path, delimiter=",", comments="#", ndmin=2, dtype=str, encoding="utf-8")
    except (ValueError, OSError) as error:
        raise ValueError(f"{path}: cannot parse .csv file ({error})") from None
    if has_header:
        table = table[1:]
        if len(table) == 0:
            raise ValueError(f"{path}: .csv file has a header line but no data rows")
    try:
        values = table.astype(np.float64)
    except (ValueError, OverflowError):
        numeric = np.vectorize(_is_number, otypes=[bool])(table)
        row, column = (int(i) for i in np.argwhere(~numeric)[0])
        raise ValueError(f"{path}: non-numeric value {str(table[row, column])!r} in data row {row} "
                         f"(header excluded), column {column}") from None
    names = [field.lower() for field in fields] if has_header else []
    demo_column = next((names.index(name) for name in _DEMO_COLUMNS if name in names), None)
    if demo_column is None:
        return [(values, path)]
    demo_ids = values[:, demo_column]
    coordinates = np.delete(values, demo_column, axis=1)
    if not np.isfinite(demo_ids).all():
        raise ValueError(f"{path}: column {fields[demo_column]!r} has non-finite demo ids")
    return [
        (coordinates[demo_ids == demo_id], f"{path} ({fields[demo_column]}={demo_id:g})")
        for demo_id in np.unique(demo_ids)
    ]


_READERS = {".npy": _read_npy, ".npz": _read_npz, ".csv": _read_csv}


def load_files(pattern: str) -> list[np.ndarray]:
    """Loads demonstrations from files.

    Parameters
    ----------
    pattern : str
        A folder (every ``.npy``/``.npz``/``.csv`` file directly in it), a glob (e.g. ``"runs/*.npy"``;
        unsupported matches are ignored) or a single file. Files are read in natural sort order
        (``x_2`` before ``x_10``). Per file type:

        - ``.npy``: one array ``(T, d)``, ``(1, T, d)`` or ``(n, T, d)``;
        - ``.npz``: every array inside (in stored order), each with the ``.npy`` shape rules;
        - ``.csv``: one demo ``(T, d)``, comma separated, ``#`` comments allowed; an optional header
          line of column names is skipped, and a ``demo``/``demo_id`` column, if present, splits the
          rows into one demo per id (sorted by id, row order kept).

    Returns
    -------
    list of np.ndarray
        Demonstrations, each ``(T_i, d)`` float64 with the same ``d``.

    Raises
    ------
    ValueError
        Naming the file: no file found, unreadable file, wrong number of dimensions or a transposed
        layout, NaN/inf (with the demo and row), a non-numeric CSV cell (with row and column), fewer than
        2 points, dimensions that differ between demos (both named), or a demo that does not move.
    """
    parts = _read_parts(pattern)
    demos = [validate_demo(array, label) for array, label in parts]
    first_label, dim = parts[0][1], demos[0].shape[1]
    for (_, label), demo in zip(parts, demos):
        if demo.shape[1] != dim:
            raise ValueError(
                f"dimension mismatch: {first_label} has dimension {dim} but {label} has {demo.shape[1]}"
            )
    for (_, label), demo in zip(parts, demos):
        if (demo == demo[0]).all():
            raise ValueError(f"{label}: the demonstration does not move (all its {len(demo)} points are "
                             f"{demo[0].tolist()}); remove it")
    return demos


def _read_parts(pattern) -> list[tuple[np.ndarray, str]]:
    """``(array, label)`` of every demonstration the pattern names, in :func:`load_files`' order."""
    parts = []
    for path in _resolve(os.fspath(pattern)):
        parts.extend(_READERS[os.path.splitext(path)[1].lower()](path))
    return parts


def file_labels(pattern) -> list[str]:
    """How messages name the demonstrations of :func:`load_files` ``(pattern)``, in its order: the file name
    (with the demo's index or id inside a file that holds several)."""
    return [os.path.basename(label) for _, label in _read_parts(pattern)]
