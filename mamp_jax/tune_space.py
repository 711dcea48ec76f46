"""The search space of ``mamp tune``: the tuned config fields (:class:`Param`, :class:`SearchSpace`), their
JSON form, the check that every bound fits the base config, and each method's default space.

Optuna appears in annotations only (:meth:`Param.suggest` takes a trial): this module never imports it.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .config import METHODS, Config, field_names
from .methods import CONDOR_FAMILY
from .registry import method_spec

if TYPE_CHECKING:
    import optuna

_KINDS = ("float", "int", "categorical")
_SPEC_KEYS = {"type", "low", "high", "log", "choices"}


@dataclasses.dataclass(frozen=True)
class Param:
    """One tuned config field.

    ``kind`` "float"/"int": a value in ``[low, high]`` (log-uniform when ``log``); "categorical": one of
    ``choices``. ``name`` is a :class:`~mamp_jax.config.Config` field; values are in that field's units.
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()

    def __post_init__(self):
        where = f"search space: {self.name!r}"
        if self.kind not in _KINDS:
            raise ValueError(f"{where}: type={self.kind!r} (valid: {', '.join(_KINDS)})")
        if self.kind == "categorical":
            if self.low is not None or self.high is not None or self.log:
                raise ValueError(f"{where}: a categorical parameter takes 'choices' only, not low/high/log")
            if not self.choices:
                raise ValueError(f"{where}: 'choices' must be a non-empty list")
            bad = [c for c in self.choices if not isinstance(c, bool | int | float | str)]
            if bad:
                raise ValueError(f"{where}: choices must be numbers, booleans or strings (got {bad[0]!r})")
            return
        if self.choices:
            raise ValueError(f"{where}: a {self.kind} parameter takes low/high, not 'choices'")
        for end in ("low", "high"):
            value = getattr(self, end)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{where}: {end}={value!r} (must be a finite number)")
            if self.kind == "int" and value != int(value):
                raise ValueError(f"{where}: {end}={value!r} (an int parameter needs whole bounds)")
        if not self.low < self.high:
            raise ValueError(f"{where}: low={self.low!r} must be < high={self.high!r}")
        if self.log and not self.low > 0:
            raise ValueError(f"{where}: log=true needs low > 0 (got low={self.low!r})")

    def values_to_check(self) -> tuple:
        """The values whose configs must be valid: both bounds, or every choice."""
        if self.kind == "categorical":
            return self.choices
        cast = int if self.kind == "int" else float
        return cast(self.low), cast(self.high)

    def suggest(self, trial: optuna.Trial):
        """The trial's value of this field (Optuna records it under ``name``)."""
        if self.kind == "categorical":
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.name, float(self.low), float(self.high), log=self.log)

    def to_dict(self) -> dict:
        if self.kind == "categorical":
            return {"type": "categorical", "choices": list(self.choices)}
        return {"type": self.kind, "low": self.low, "high": self.high, "log": self.log}


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """The tuned fields, in sampling order. JSON form (:meth:`from_dict`, ``mamp tune --space FILE``)::

        {"learning_rate": {"type": "float", "low": 1e-4, "high": 3e-3, "log": true},
         "window": {"type": "int", "low": 5, "high": 20},
         "batch_size": {"type": "categorical", "choices": [100, 250, 500]}}

    ``type`` may be left out: ``choices`` makes a categorical, otherwise the Config field's type
    (int or float) is used. A file replaces the default space; fields it leaves out keep the base
    config's value.
    """

    params: tuple[Param, ...]

    def __post_init__(self):
        if not self.params:
            raise ValueError("search space: empty (name at least one config field to tune)")
        for p in self.params:
            _check_known(p.name)
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ValueError(f"search space: {sorted({n for n in names if names.count(n) > 1})[0]!r} appears twice")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def to_dict(self) -> dict:
        return {p.name: p.to_dict() for p in self.params}

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> SearchSpace:
        if not isinstance(spec, Mapping):
            raise ValueError(f"search space: expected a JSON object of config fields, got {type(spec).__name__}")
        types = {f.name: f.type for f in dataclasses.fields(Config)}
        params = []
        for name, entry in spec.items():
            _check_known(name)
            if not isinstance(entry, Mapping):
                raise ValueError(f"search space: {name!r}: expected an object like {{\"low\": ..., \"high\": ...}}")
            unknown = sorted(set(entry) - _SPEC_KEYS)
            if unknown:
                raise ValueError(f"search space: {name!r}: unknown key {unknown[0]!r} (valid: "
                                 f"{', '.join(sorted(_SPEC_KEYS))})")
            field_kind = types[name] if types[name] in ("int", "float") else "categorical"
            kind = entry.get("type", "categorical" if "choices" in entry else field_kind)
            log = entry.get("log", False)
            if not isinstance(log, bool):
                raise ValueError(f"search space: {name!r}: log={log!r} (must be true or false)")
            choices = entry.get("choices", ())
            if not isinstance(choices, list | tuple):
                raise ValueError(f"search space: {name!r}: choices={choices!r} (must be a list)")
            params.append(Param(name, kind, entry.get("low"), entry.get("high"), log, tuple(choices)))
        return cls(tuple(params))

    @classmethod
    def load(cls, path) -> SearchSpace:
        """Reads a JSON space file; a missing file, bad JSON or a bad entry is a ValueError naming it."""
        path = Path(path)
        try:
            spec = json.loads(path.read_text())
        except OSError as err:
            raise ValueError(f"--space {path}: cannot read it ({err.strerror or err})") from None
        except json.JSONDecodeError as err:
            raise ValueError(f"--space {path}: not valid JSON ({err})") from None
        try:
            return cls.from_dict(spec)
        except ValueError as err:
            raise ValueError(f"--space {path}: {err}") from None


def _check_known(name: str) -> None:
    """A ValueError naming ``name`` (and the closest field) unless it is a Config field."""
    known = field_names()
    if name not in known:
        close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"search space: unknown config key {name!r}{hint}")


def check_space(space: SearchSpace, config: Config) -> None:
    """Raises a ValueError naming the field when a bound or choice of ``space`` makes ``config`` invalid."""
    for p in space.params:
        for value in p.values_to_check():
            try:
                config.replace(**{p.name: value})
            except ValueError as err:
                raise ValueError(f"search space: {p.name!r} = {value!r} is not valid for this config ({err})") \
                    from None


def default_space(config: Config) -> SearchSpace:
    """The default space for ``config.method``.

    Every method: ``learning_rate`` log-uniform in [1e-4, 3e-3], ``window`` (imitation window, steps) in
    [5, 20], ``batch_size`` in {100, 250, 500}. Methods with an encoder (all but ``stable_node``):
    ``latent_dim`` in {16, 64, 300}. CONDOR-family methods with a stability loss: ``stability_weight`` in
    [0.3, 0.99] and the contrastive ``margin`` log-uniform in [0.005, 0.1] (latent units). Multi-Condor with a
    Gaussian field: its width ``sigma`` log-uniform in [0.3, 3] (latent units); with teacher forcing:
    ``mapping_weight`` log-uniform in [0.1, 10] and ``mapping_decay`` in [0.99, 0.9999] (per iteration).
    """
    method = config.method
    params = [Param("learning_rate", "float", 1e-4, 3e-3, log=True)]
    condor_like = method in (*CONDOR_FAMILY, "stacked_condor")
    if condor_like and config.stability_weight > 0 and config.stability_loss == "contrastive":
        params += [Param("stability_weight", "float", 0.3, 0.99), Param("margin", "float", 0.005, 0.1, log=True)]
    params += [Param("window", "int", 5, 20), Param("batch_size", "categorical", choices=(100, 250, 500))]
    if method != "stable_node":
        params.append(Param("latent_dim", "categorical", choices=(16, 64, 300)))
    multi_condor = method_spec(method).latent_goals
    if multi_condor and config.latent_dynamics in ("gaussian", "gaussian_normalized", "additive_gaussian"):
        params.append(Param("sigma", "float", 0.3, 3.0, log=True))
    if multi_condor and METHODS.get(method, {}).get("mapping_weight", 0.0) > 0:
        params += [Param("mapping_weight", "float", 0.1, 10.0, log=True),
                   Param("mapping_decay", "float", 0.99, 0.9999)]
    return SearchSpace(tuple(params))
