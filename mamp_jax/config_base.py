"""The shared machinery of the configuration parts: frozen dataclasses that check their own fields.

Each part (:mod:`mamp_jax.config_model`, :mod:`mamp_jax.config_run`) holds the fields of one concern and says
what is wrong with them (:meth:`ConfigPart.problems`); :class:`mamp_jax.config.Config` joins all parts into
the flat configuration a run saves and ``--set`` addresses, and adds the checks that span parts.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

# Field annotations (strings, as every config module uses postponed annotations) -> the values they accept.
# ints are accepted for floats; bools are not numbers here.
_ACCEPTED = {"int": numbers.Integral, "float": numbers.Real, "bool": bool, "str": str}


def type_problems(config) -> list[str]:
    """``["name=value (must be int, got str)", ...]`` for the fields of ``config`` of the wrong type."""
    problems = []
    for field in dataclasses.fields(config):
        value, kind = getattr(config, field.name), _ACCEPTED.get(getattr(field.type, "__name__", field.type))
        if kind is None:
            continue
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            problems.append(f"{field.name}={value!r} (must be {field.type}, got {type(value).__name__})")
        elif kind is numbers.Real and not math.isfinite(value):
            problems.append(f"{field.name}={value!r} (must be a finite number)")
    return problems


def one_of(config, name: str, valid) -> list[str]:
    value = getattr(config, name)
    return [] if value in valid else [f"{name}={value!r} (valid: {', '.join(valid)})"]


def at_least(config, names, minimum) -> list[str]:
    return [f"{n}={getattr(config, n)} (must be >= {minimum})" for n in names if getattr(config, n) < minimum]


def positive(config, names) -> list[str]:
    return [f"{n}={getattr(config, n)} (must be > 0)" for n in names if not getattr(config, n) > 0]


def raise_problems(problems: list[str]) -> None:
    if problems:
        raise ValueError("invalid config: " + "; ".join(problems))


class ConfigPart:
    """A configuration part: its :meth:`problems` are checked when it is made (after the field types)."""

    def problems(self) -> list[str]:
        return []

    def __post_init__(self):
        raise_problems(type_problems(self) or type(self).problems(self))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def of(cls, config):
        """This part of ``config`` (a :class:`~mamp_jax.config.Config` or any object with its fields)."""
        return cls(**{name: getattr(config, name) for name in cls.field_names()})
