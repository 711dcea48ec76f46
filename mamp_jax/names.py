"""Names the user types (methods, presets, datasets, shapes): matched without regard to case, and a mistyped
one answered with the closest valid name."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def _key(name: str) -> str:
    return str(name).casefold()


def canonical(name, choices: Iterable[str]) -> str | None:
    """The entry of ``choices`` that ``name`` names: itself, or the one it equals up to case (``None`` if
    none does, or if several differ only by case)."""
    choices = list(choices)
    if name in choices:
        return name
    same = [c for c in choices if _key(c) == _key(name)]
    return same[0] if len(same) == 1 else None


def closest(name, choices: Iterable[str]) -> str | None:
    """The entry of ``choices`` nearest to ``name`` (compared without case), or ``None`` if none is close."""
    choices = list(choices)
    by_key = {_key(c): c for c in choices}
    close = difflib.get_close_matches(_key(name), list(by_key), n=1, cutoff=0.6)
    return by_key[close[0]] if close else None


def resolve(name, choices: Iterable[str], what: str) -> str:
    """``canonical(name, choices)``, or a ValueError naming ``what``, the closest choice and the valid ones."""
    choices = list(choices)
    found = canonical(name, choices)
    if found is not None:
        return found
    near = closest(name, choices)
    hint = f"; did you mean {near!r}?" if near else ""
    raise ValueError(f"unknown {what} {name!r}{hint} (valid: {', '.join(choices)})")


__all__ = ["canonical", "closest", "resolve"]
