"""Dataset specification strings: ``lasa:NAME``, ``synthetic:NAME[?k=v&...]``, ``files:PATTERN`` and
``mix:SPEC+SPEC[+...][#spacing=S]`` (single-goal sets placed side by side)."""

from __future__ import annotations

import glob
import os

import numpy as np

from .files import SUPPORTED_SUFFIXES, file_labels, load_files
from .lasa import load_lasa
from .mix import place_side_by_side
from .synthetic import make_synthetic

__all__ = ["SPEC_FORMS", "load_spec", "spec_labels"]

SPEC_FORMS: tuple[str, ...] = (
    "lasa:NAME",
    "synthetic:NAME",
    "synthetic:NAME?seed=3&demos_per_goal=4&n_points=200",
    "files:PATTERN (folder, glob or file)",
    "mix:SPEC+SPEC[+...][#spacing=0.6] (one goal per SPEC, placed side by side)",
    "poses:NAME?seed=0&n_demos=10&n_points=200 (two_poses, two_poses_close: R3xS3; two_points, two_points_close: R3)",
)

_SYNTHETIC_OPTIONS = ("seed", "demos_per_goal", "n_points")


_POSE_OPTIONS = ("seed", "n_demos", "n_points")


def _parse_options(query: str, spec: str, valid=_SYNTHETIC_OPTIONS) -> dict[str, int]:
    """``"seed=3&n_points=100"`` -> ``{"seed": 3, "n_points": 100}`` (integer options only)."""
    options: dict[str, int] = {}
    for item in filter(None, query.split("&")):
        key, sep, value = item.partition("=")
        if not sep or key not in valid:
            keys = ", ".join(valid)
            raise ValueError(f"{spec!r}: bad option {item!r}; expected KEY=INT with KEY in {keys}")
        try:
            options[key] = int(value)
        except ValueError:
            raise ValueError(f"{spec!r}: option {key!r} needs an integer, got {value!r}") from None
    return options


def _options_suffix(options: dict[str, int]) -> str:
    """``{"seed": 3, "n_points": 100}`` -> ``"_seed3_npoints100"`` (for dataset names)."""
    return "".join(f"_{key.replace('_', '')}{value}" for key, value in options.items())


def _files_name(pattern: str) -> str:
    """Short name of a file pattern: its last path component free of glob characters, minus a file suffix."""
    parts = [part for part in os.path.normpath(pattern).split(os.sep) if part and not glob.has_magic(part)]
    if not parts:
        return "files"
    stem, suffix = os.path.splitext(parts[-1])
    return stem if suffix.lower() in SUPPORTED_SUFFIXES else parts[-1]


def load_spec(spec: str) -> tuple[list[np.ndarray], str]:
    """Loads the demonstrations a specification string names.

    Parameters
    ----------
    spec : str
        ``"lasa:NAME"`` (a :data:`~mamp_jax.data.lasa.LASA_NAMES` shape), ``"synthetic:NAME"`` with optional
        integer options ``?seed=S&demos_per_goal=D&n_points=N``, or ``"files:PATTERN"`` (see
        :func:`~mamp_jax.data.files.load_files`).

    Returns
    -------
    demos : list of np.ndarray
        Arrays ``(T_i, dim)`` float64 in data units.
    name : str
        Short dataset name: the LASA shape, the synthetic scenario (plus ``_seed3`` etc. for non-default
        options), or the folder / file stem of the pattern.

    Raises
    ------
    ValueError
        For an unknown prefix (listing the valid forms) or anything the underlying loader rejects.
    """
    kind, sep, rest = str(spec).strip().partition(":")
    if not sep or not rest:
        kind = ""
    if kind == "lasa":
        return load_lasa(rest), rest
    if kind == "synthetic":
        name, _, query = rest.partition("?")
        options = _parse_options(query, spec)
        suffix = _options_suffix(options)
        try:
            demos = make_synthetic(name, **options)
        except ValueError as error:
            raise ValueError(f"{spec!r}: {error}") from None
        return demos, name + suffix
    if kind == "poses":
        from .poses import make_pose_set

        name, _, query = rest.partition("?")
        options = _parse_options(query, spec, _POSE_OPTIONS)
        try:
            demos = make_pose_set(name, **options)
        except ValueError as error:
            raise ValueError(f"{spec!r}: {error}") from None
        return demos, name + _options_suffix(options)
    if kind == "files":
        return load_files(rest), _files_name(rest)
    if kind == "mix":
        return _load_mix(rest, spec)
    raise ValueError(f"bad dataset spec {spec!r}; valid forms: {'; '.join(SPEC_FORMS)}")


def spec_labels(spec: str, n_demos: int) -> list[str]:
    """How messages name the ``n_demos`` demonstrations of ``spec``: their file names for ``files:``, else
    ``demo 0``, ``demo 1``, ..."""
    kind, _, rest = str(spec).strip().partition(":")
    if kind == "files":
        labels = file_labels(rest)
        if len(labels) == n_demos:
            return labels
    return [f"demo {i}" for i in range(n_demos)]


DEFAULT_SPACING = 0.6  # of the common shape size: start regions overlap, goals stay apart


def _load_mix(rest: str, spec: str) -> tuple[list[np.ndarray], str]:
    body, _, options = rest.partition("#")
    spacing = DEFAULT_SPACING
    for item in filter(None, options.split("&")):
        key, sep, value = item.partition("=")
        if key != "spacing" or not sep:
            raise ValueError(f"{spec!r}: bad option {item!r}; the only option is spacing=FLOAT")
        try:
            spacing = float(value)
        except ValueError:
            raise ValueError(f"{spec!r}: spacing needs a number, got {value!r}") from None
    parts = [p for p in body.split("+") if p]
    if len(parts) < 2:
        raise ValueError(f"{spec!r}: a mix needs at least two specs joined by '+'")
    if any(p.startswith("mix:") for p in parts):
        raise ValueError(f"{spec!r}: mixes cannot be nested")
    loaded = [load_spec(p) for p in parts]
    try:
        demos = place_side_by_side([d for d, _ in loaded], spacing, names=parts)
    except ValueError as error:
        raise ValueError(f"{spec!r}: {error}") from None
    name = "+".join(name for _, name in loaded)
    return demos, name if spacing == DEFAULT_SPACING else f"{name}_spacing{spacing:g}"
