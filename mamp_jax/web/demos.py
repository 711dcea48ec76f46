"""Strokes drawn in the recorder page -> demonstrations in the project's demo format.

A stroke arrives as a list of ``[x, y, t_ms]`` points: ``x``, ``y`` in canvas pixels with the y axis
flipped to the usual math orientation (x to the right, y up, origin at the canvas' bottom-left corner),
``t_ms`` the pointer event's time in milliseconds. Each stroke is saved as one ``demo_NNN.npy`` file in
the output folder, a ``(T, 2)`` float64 array of positions (the layout ``mamp_jax.data.files`` reads), and
the timestamps go to ``recording.json`` beside them (not a demo file type, so the loader never sees it).
``mamp train --data files:DIR/demo_*.npy`` (or ``files:DIR``, if the folder holds nothing else) loads
exactly the saved demonstrations, in stroke order.

Saving never loses a recording: the previous one's files (``demo_NNN.npy`` and ``recording.json``) are
moved into a new ``DIR/backup-YYYYmmdd-HHMMSS-ffffff/`` folder first, where neither the glob above nor a
``files:DIR`` listing (files of the folder itself only) finds them. Saving the same strokes again writes
nothing and keeps no backup.
"""

from __future__ import annotations

import glob
import io
import json
import math
import numbers
import os
import re
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import jsonio
from ..checkpoint import atomic_write

RECORDING_FILE = "recording.json"
DEMO_GLOB = "demo_*.npy"
UNITS = "canvas pixels: x to the right, y up, origin at the canvas' bottom-left corner"
CANVAS_LIMITS = (100, 4000)  # pixels per side
MAX_STROKES, MAX_POINTS = 1000, 100_000
_DEMO_NAME = re.compile(r"demo_\d+\.npy")
BACKUP_PREFIX = "backup"


class Stroke(NamedTuple):
    """One demonstration: ``points`` ``(T, 2)`` (canvas pixels, y up), ``t_ms`` ``(T,)`` from its first point."""

    points: np.ndarray
    t_ms: np.ndarray


def demo_name(index: int) -> str:
    """File name of stroke ``index`` (0-based): ``demo_000.npy``, ``demo_001.npy``, ..."""
    return f"demo_{index:03d}.npy"


def stroke_label(index: int) -> str:
    """How messages name stroke ``index`` (0-based): ``"stroke 3 (demo_002.npy)"``, as the page numbers them."""
    return f"stroke {index + 1} ({demo_name(index)})"


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def clean_stroke(raw, index: int) -> Stroke:
    """Validates stroke ``index`` (0-based) and drops points that repeat the previous position.

    Raises:
        ValueError: naming the stroke: not a list of ``[x, y, t_ms]`` numbers, a NaN/inf, timestamps that
            go backwards, or fewer than 2 distinct points (a click, or a pen that did not move).
    """
    label = stroke_label(index)
    if not isinstance(raw, list | tuple):
        raise ValueError(f"{label}: expected a list of [x, y, t_ms] points, got {type(raw).__name__}")
    if len(raw) > MAX_POINTS:
        raise ValueError(f"{label}: {len(raw)} points, at most {MAX_POINTS} are accepted")
    for j, point in enumerate(raw):
        if not (isinstance(point, list | tuple) and len(point) == 3 and all(_is_number(v) for v in point)):
            raise ValueError(f"{label}: point {j} is {point!r}, expected [x, y, t_ms] (three finite numbers)")
    array = np.asarray(raw, np.float64).reshape(-1, 3)
    # A pointer that rests sends the same position again: those samples are no motion, drop them.
    keep = np.ones(len(array), bool)
    keep[1:] = np.any(np.diff(array[:, :2], axis=0) != 0, axis=1)
    array = array[keep]
    if len(array) < 2:
        raise ValueError(f"{label}: only {len(array)} distinct point{'s' if len(array) != 1 else ''} "
                         f"({len(raw)} recorded); a demonstration needs a path of at least 2 points: press, "
                         "drag and release")
    backwards = np.flatnonzero(np.diff(array[:, 2]) < 0)
    if backwards.size:
        raise ValueError(f"{label}: the timestamps go backwards after point {int(backwards[0])}")
    return Stroke(array[:, :2].copy(), array[:, 2] - array[0, 2])


def clean_strokes(raw) -> list[Stroke]:
    """:func:`clean_stroke` for each stroke of ``raw`` (a list of strokes); an empty list is an error."""
    if not isinstance(raw, list | tuple):
        raise ValueError("strokes: expected a list of strokes, each a list of [x, y, t_ms] points")
    if not raw:
        raise ValueError("nothing drawn: draw at least one demonstration (press, drag and release on the canvas)")
    if len(raw) > MAX_STROKES:
        raise ValueError(f"strokes: {len(raw)} strokes, at most {MAX_STROKES} are accepted")
    return [clean_stroke(stroke, i) for i, stroke in enumerate(raw)]


def check_canvas(canvas) -> tuple[int, int]:
    """``(width, height)`` in pixels from ``{"width": W, "height": H}``, each within :data:`CANVAS_LIMITS`."""
    low, high = CANVAS_LIMITS
    if not isinstance(canvas, dict):
        raise ValueError('canvas: expected {"width": W, "height": H} in pixels')
    size = []
    for key in ("width", "height"):
        value = canvas.get(key)
        if not (_is_number(value) and float(value).is_integer() and low <= value <= high):
            raise ValueError(f"canvas {key} {value!r}: must be a whole number of pixels in [{low}, {high}]")
        size.append(int(value))
    return size[0], size[1]


def fresh_path(parent, prefix: str) -> Path:
    """``parent/PREFIX-YYYYmmdd-HHMMSS-ffffff`` (local time), with ``-2``, ``-3``, ... if that is taken."""
    base = Path(parent) / f"{prefix}-{datetime.now():%Y%m%d-%H%M%S-%f}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def recording_files(out_dir) -> list[Path]:
    """The files of the recording in ``out_dir``: its ``demo_NNN.npy`` and ``recording.json``, sorted."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return []
    return sorted(p for p in out_dir.iterdir()
                  if p.is_file() and (_DEMO_NAME.fullmatch(p.name) or p.name == RECORDING_FILE))


def recording_bytes(strokes: list[Stroke], canvas: tuple[int, int]) -> dict[str, bytes]:
    """File name -> content of the recording of ``strokes``: ``demo_NNN.npy`` each, then ``recording.json``."""
    files = {}
    for i, stroke in enumerate(strokes):
        buffer = io.BytesIO()
        np.save(buffer, np.asarray(stroke.points, np.float64))
        files[demo_name(i)] = buffer.getvalue()
    index = {
        "format": 1,
        "units": UNITS,
        "canvas": {"width": canvas[0], "height": canvas[1]},
        "demos": [{"file": demo_name(i), "points": len(s.points), "t_ms": np.round(s.t_ms, 3).tolist()}
                  for i, s in enumerate(strokes)],
    }
    files[RECORDING_FILE] = jsonio.dumps(index, indent=1).encode()
    return files


def back_up(out_dir, files: list[Path]) -> Path:
    """Moves ``files`` (of ``out_dir``) into a new ``out_dir/backup-...`` folder, which is returned."""
    while True:
        backup = fresh_path(out_dir, BACKUP_PREFIX)
        try:
            backup.mkdir()
            break
        except FileExistsError:  # made by another save in the same microsecond
            continue
    for path in files:
        os.replace(path, backup / path.name)
    return backup


def save_recording(out_dir, strokes: list[Stroke], canvas: tuple[int, int]) -> tuple[list[Path], Path | None]:
    """Writes every stroke as ``out_dir/demo_NNN.npy`` and ``recording.json`` (canvas size, units,
    timestamps), each atomically, so that the folder holds exactly these demonstrations; a different
    previous recording is moved into a backup folder first. Returns the demo paths in stroke order and
    the backup folder (None: there was no previous recording, or it was this one)."""
    out_dir = Path(out_dir)
    files = recording_bytes(strokes, canvas)
    paths = [out_dir / demo_name(i) for i in range(len(strokes))]
    previous = recording_files(out_dir)
    if {p.name: p.read_bytes() for p in previous} == files:
        return paths, None
    backup = back_up(out_dir, previous) if previous else None
    for name, data in files.items():
        atomic_write(out_dir / name, data)
    return paths, backup


def load_recording(out_dir) -> tuple[list[Stroke], tuple[int, int] | None]:
    """The strokes and canvas size saved by :func:`save_recording` (``([], None)`` where there are none)."""
    out_dir = Path(out_dir)
    index_path = out_dir / RECORDING_FILE
    if not index_path.is_file():
        return [], None
    try:
        index = json.loads(index_path.read_text())
        canvas = check_canvas(index["canvas"])
        strokes = []
        for entry in index["demos"]:
            points = np.load(out_dir / entry["file"], allow_pickle=False)
            t_ms = np.asarray(entry["t_ms"], np.float64)
            if points.shape != (len(t_ms), 2):
                raise ValueError(f"{entry['file']} has shape {points.shape}, {len(t_ms)} timestamps")
            strokes.append(Stroke(points, t_ms))
    except (OSError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{index_path}: not a recording written by 'mamp record' ({err}); move it away or "
                         "choose another --out") from None
    return strokes, canvas


def demo_spec(out_dir) -> str:
    """The ``--data`` spec that loads exactly the saved demonstrations: ``files:/abs/DIR/demo_*.npy``."""
    return "files:" + str(Path(glob.escape(str(Path(out_dir).resolve()))) / DEMO_GLOB)


def strokes_json(strokes: list[Stroke]) -> list[list[list[float]]]:
    """Strokes back in the page's ``[[x, y, t_ms], ...]`` form."""
    return [np.column_stack([s.points, s.t_ms]).tolist() for s in strokes]
