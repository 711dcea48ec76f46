"""Closed goal curves (:class:`~mamp_jax.data.types.Contour`) from images with OpenCV, and the built-in test drawings.

Images (:func:`contour_from_image`): grayscale, inverse binary Otsu threshold (dark shapes on a light
background are the foreground), outermost contours, the largest by area. Hard negatives come from a 13x13
elliptical kernel: 3 successive dilations of the filled shape give the outer rings +1, +2, +3 (about 6,
12 and 18 px outside) and 1 erosion the inner ring -1 (about 6 px inside); other blobs and holes of the
shape are ignored. Data units are pixels with the image's y axis flipped, so that up in the image is +y:
a pixel at ``(row, col)`` is the point ``(col, H - 1 - row)``. Every ring is then ordered, made canonical,
resampled and normalised as :mod:`mamp_jax.data.contour` describes.

OpenCV is imported only inside the functions that use it, so importing the package does not import ``cv2``.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..extras import require
from ..names import canonical
from .analytic_curves import _heart_curve, _star_vertices
from .contour import _assemble, _check_count, _check_margin, _did_you_mean, _GapError, _ordered_ring
from .types import Contour

__all__ = [
    "BUILTIN_IMAGE_NAMES",
    "builtin_image",
    "builtin_names",
    "contour_from_image",
    "write_builtin_images",
]

BUILTIN_IMAGE_NAMES: tuple[str, ...] = ("circle", "star", "heart", "blob", "gear", "key", "hand", "lshape")

# Hard negatives of images: a 13x13 elliptical kernel, 3 dilations (outer rings), 1 erosion (inner ring).
KERNEL_SIZE = 13
N_DILATIONS = 3
N_EROSIONS = 1
# An image's shape must have at least this many contour points and this area (px^2).
MIN_CONTOUR_POINTS = 20
MIN_CONTOUR_AREA = 100.0
BUILTIN_SIZE = 400  # built-in images are BUILTIN_SIZE x BUILTIN_SIZE pixels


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


_IMAGE_HINT = ("the outline has 1 px threads (spurs or bridges) that a nearest-neighbour ordering cannot follow, "
               "even after opening the shape with a 3x3 square; clean up or thicken the shape")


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
    narrow gaps); ``lshape`` (an L 260 px tall and wide, its bars 90 px thick: five convex corners and a
    reflex one, not star-shaped about its centroid). Drawn with OpenCV at ``BUILTIN_SIZE`` x ``BUILTIN_SIZE``
    (400 x 400) pixels with anti-aliased edges; deterministic.

    Returns
    -------
    np.ndarray
        ``(400, 400, 3)`` uint8 BGR.
    """
    name = canonical(name, BUILTIN_IMAGE_NAMES) or name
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
    elif name == "lshape":
        corners = [(70, 70), (160, 70), (160, 240), (330, 240), (330, 330), (70, 330)]
        cv2.fillPoly(image, [np.array(corners, np.int32)], (40, 40, 40), lineType=aa)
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
