"""Strict JSON for every file and answer the project writes.

Python's ``json`` writes NaN and inf as the bare words ``NaN`` and ``Infinity``, which are not JSON: other
readers (JavaScript's ``JSON.parse``, ``jq``, strict parsers) refuse the whole file. A metric can be NaN
(a diverged rollout, a goal no start reached), so non-finite floats are written as ``null`` and read back
as NaN where a number is expected (:func:`number`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, inf) replaced by ``None``, through dicts, lists and tuples."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    return value


def dumps(obj: Any, **kwargs) -> str:
    """``json.dumps`` that never writes ``NaN``/``Infinity``: non-finite floats become ``null``."""
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError:  # a non-finite float somewhere: the slower, copying path only then
        return json.dumps(finite_or_none(obj), allow_nan=False, **kwargs)


def _reject_constant(name: str):
    raise ValueError(f"non-standard JSON constant {name}")


def loads(text: str | bytes) -> Any:
    """``json.loads`` that refuses ``NaN``/``Infinity``/``-Infinity`` (strict JSON, as :func:`dumps` writes)."""
    return json.loads(text, parse_constant=_reject_constant)


def number(value: Any) -> float:
    """A number read from JSON: ``null`` (a non-finite value when written) is NaN."""
    return math.nan if value is None else float(value)


def write(path: str | Path, obj: Any, **kwargs) -> None:
    """Writes ``obj`` as strict JSON to ``path`` atomically (a temporary file and a rename)."""
    from .checkpoint import atomic_write

    atomic_write(path, dumps(obj, **kwargs))
