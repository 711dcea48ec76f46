"""Closed goal curves (continuous attractors) with hard negatives: from point arrays, analytic shapes or specs.

Every loader returns a :class:`~mamp_jax.data.types.Contour` in the same normalised workspace as
demonstrations (see :mod:`mamp_jax.data.contour`, which orders, resamples and assembles every ring).

Analytic shapes (:func:`analytic_contour`) and point arrays (:func:`contour_from_points`): hard negatives
are copies of the contour scaled about its (area) centroid, outer rings at 1.1, 1.2 and 1.3 and the inner
ring at 0.85 by default. That puts them outside/inside the curve when the shape is star-shaped about its
centroid (true for circle, triangle, star and heart). :func:`load_contour_spec` reads a spec string
(``image:...`` or ``shape:...``).

Images and the built-in drawings live in :mod:`mamp_jax.data.contour_image` (OpenCV, imported lazily); this
module re-exports every public name of the contour modules, so ``mamp_jax.data.shapes`` is the one place to
import them from.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..names import canonical
from .analytic_curves import _analytic_points
from .contour import GAP_FACTOR as GAP_FACTOR
from .contour import (
    _assemble,
    _centroid,
    _check_count,
    _check_margin,
    _did_you_mean,
    _GapError,
    _is_real,
    _numeric_points,
    _ordered_ring,
    _signed_area,
    assign_theta,
    contour_data_units,
    order_contour,
    resample_closed,
)
from .contour_image import BUILTIN_IMAGE_NAMES, builtin_image, builtin_names, contour_from_image, write_builtin_images
from .contour_image import BUILTIN_SIZE as BUILTIN_SIZE
from .contour_image import KERNEL_SIZE as KERNEL_SIZE
from .contour_image import MIN_CONTOUR_AREA as MIN_CONTOUR_AREA
from .contour_image import MIN_CONTOUR_POINTS as MIN_CONTOUR_POINTS
from .contour_image import N_DILATIONS as N_DILATIONS
from .contour_image import N_EROSIONS as N_EROSIONS
from .types import Contour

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

SHAPE_NAMES: tuple[str, ...] = ("circle", "ellipse", "triangle", "star", "heart")
CONTOUR_SPEC_FORMS: tuple[str, ...] = (
    "image:PATH (an image file: a dark shape on a light background)",
    "image:builtin/NAME (a built-in drawing: " + ", ".join(BUILTIN_IMAGE_NAMES) + ")",
    "shape:NAME (an analytic shape: " + ", ".join(SHAPE_NAMES) + ")",
)

# Hard negatives of analytic shapes and point arrays: scale factors about the centroid.
OUTER_SCALES: tuple[float, ...] = (1.1, 1.2, 1.3)
INNER_SCALES: tuple[float, ...] = (0.85,)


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
    ``circle`` (diameter ``size``), ``ellipse`` (0.6 x as tall as wide), ``triangle`` (equilateral, a vertex
    up), ``star`` (five tips, one up, inner radius 0.4 x outer) and ``heart`` (the classic
    ``16 sin^3 t, 13 cos t - 5 cos 2t - ...`` curve).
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
    name = canonical(name, SHAPE_NAMES) or name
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
            name = canonical(name, BUILTIN_IMAGE_NAMES) or name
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
        rest = canonical(rest, SHAPE_NAMES) or rest
        if rest not in SHAPE_NAMES:
            raise ValueError(f"{text!r}: unknown analytic shape {rest!r}.{_did_you_mean(rest, SHAPE_NAMES)} "
                             f"Valid shapes: {', '.join(SHAPE_NAMES)}")
        return analytic_contour(rest, n_points=n_points, n_per_ring=n_per_ring, margin=margin), rest
    raise ValueError(f"bad contour spec {text!r}; valid forms: {'; '.join(CONTOUR_SPEC_FORMS)}")
