"""Static configuration: the flat :class:`Config` of a run, joined from one frozen part per concern
(:mod:`mamp_jax.config_model`, :mod:`mamp_jax.config_run`), named presets, and strict overrides."""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from .config_base import ConfigPart, one_of, raise_problems, type_problems
from .config_model import (
    CURVE_DYNAMICS,
    ContourConfig,
    FieldConfig,
    LossConfig,
    NetworkConfig,
    PoseConfig,
    StableNodeConfig,
    manifold_name_problem,
)
from .config_run import (
    ACTIVATION_DTYPES,
    MATMUL_ALGORITHMS,
    REMAT_MODES,
    DataConfig,
    EvalConfig,
    ExecConfig,
    OptimConfig,
    SelectionConfig,
)
from .names import canonical
from .registry import method_names, method_spec

_MULTI_CONDOR = method_names(family="condor", multi_goal=True)
_PUMA = method_names(family="puma")
_VALID_METHODS = method_names()

# Every part of a configuration, one concern each (mamp_jax.config_model, mamp_jax.config_run).
PARTS = (NetworkConfig, FieldConfig, LossConfig, StableNodeConfig, ContourConfig, PoseConfig, OptimConfig,
         ExecConfig, SelectionConfig, DataConfig, EvalConfig)


@dataclasses.dataclass(frozen=True)
class Config(EvalConfig, DataConfig, SelectionConfig, ExecConfig, OptimConfig, PoseConfig, ContourConfig,
             StableNodeConfig, LossConfig, FieldConfig, NetworkConfig):
    """Everything that shapes a run: the method and every part's fields, flat (as ``config.json`` saves them and
    ``--set key=value`` addresses them). Hashable, so it can be closed over by jitted functions.

    Each concern is also a frozen dataclass of its own (:data:`PARTS`), which checks its fields and is read as
    a view: ``config.network``, ``config.field``, ``config.losses``, ``config.optim``, ``config.execution``,
    ``config.selection``, ``config.data``, ``config.evaluation``, and the single-method parts
    ``config.stable_node``, ``config.contour``, ``config.pose``. Defaults are CONDOR's LASA settings
    (first-order, 2-D); :data:`PRESETS` holds named variants.
    """

    method: str = "condor"

    def __post_init__(self):
        # Types first (a string where a number belongs would break the range checks below).
        raise_problems(type_problems(self))
        problems = one_of(self, "method", _VALID_METHODS)
        for part in PARTS:
            problems += part.problems(self)
        raise_problems(problems + self._problems_across_parts())

    def _problems_across_parts(self) -> list[str]:
        """The checks that span parts: the method against the field, the goals and the state space."""
        problems = []
        single = self.method == "condor" or (self.latent_dynamics == "single" and self.method in _MULTI_CONDOR)
        if single and self.n_goals > 1:
            problems.append(f"n_goals={self.n_goals} (method {self.method!r} with latent_dynamics="
                            f"{self.latent_dynamics!r} has a single attractor: use 1 goal or a multi-goal method)")
        if self.latent_dynamics == "partitioned" and self.n_goals != 2:
            problems.append(f"n_goals={self.n_goals} (latent_dynamics 'partitioned' has exactly 2 attractors)")
        if 0 < self.max_points < self.window:
            problems.append(f"max_points={self.max_points} (the subsampled demos could be shorter than window="
                            f"{self.window})")
        if 1 < self.resample < self.window:
            problems.append(f"resample={self.resample} (the resampled demos would be shorter than window="
                            f"{self.window})")
        curve_method, curve_field = self.method == "continuous", self.latent_dynamics in CURVE_DYNAMICS
        if curve_method != curve_field:
            problems.append(f"method={self.method!r} with latent_dynamics={self.latent_dynamics!r} (the curve fields "
                            f"{', '.join(CURVE_DYNAMICS)} go with method 'continuous' and only with it)")
        if self.space != "euclidean" and not manifold_name_problem(self.space) and self.method not in _PUMA:
            problems.append(f"space={self.space!r} with method {self.method!r} (state spaces with sphere parts are "
                            f"learned by the PUMA methods {', '.join(_PUMA)}; other methods need 'euclidean')")
        if self.method == "puma" and self.n_goals != 1:
            problems.append(f"n_goals={self.n_goals} (method 'puma' has a single goal; use 'multi_puma')")
        return problems

    network = property(NetworkConfig.of, doc="The :class:`~mamp_jax.config_model.NetworkConfig` part.")
    field = property(FieldConfig.of, doc="The :class:`~mamp_jax.config_model.FieldConfig` part.")
    losses = property(LossConfig.of, doc="The :class:`~mamp_jax.config_model.LossConfig` part.")
    stable_node = property(StableNodeConfig.of, doc="The :class:`~mamp_jax.config_model.StableNodeConfig` part.")
    contour = property(ContourConfig.of, doc="The :class:`~mamp_jax.config_model.ContourConfig` part.")
    pose = property(PoseConfig.of, doc="The :class:`~mamp_jax.config_model.PoseConfig` part.")
    optim = property(OptimConfig.of, doc="The :class:`~mamp_jax.config_run.OptimConfig` part.")
    execution = property(ExecConfig.of, doc="The :class:`~mamp_jax.config_run.ExecConfig` part.")
    selection = property(SelectionConfig.of, doc="The :class:`~mamp_jax.config_run.SelectionConfig` part.")
    data = property(DataConfig.of, doc="The :class:`~mamp_jax.config_run.DataConfig` part.")
    evaluation = property(EvalConfig.of, doc="The :class:`~mamp_jax.config_run.EvalConfig` part.")

    @classmethod
    def from_parts(cls, *parts: ConfigPart, method: str = "condor") -> Config:
        """The configuration of ``method`` with ``parts`` (instances of :data:`PARTS`; the others default)."""
        values: dict[str, Any] = {}
        for part in parts:
            if not isinstance(part, PARTS) or isinstance(part, Config):
                raise TypeError(f"from_parts: {type(part).__name__} is not a configuration part "
                                f"({', '.join(p.__name__ for p in PARTS)})")
            values.update(dataclasses.asdict(part))
        return cls(method=method, **values)

    def replace(self, **changes: Any) -> Config:
        """A copy with ``changes``; an unknown key is an error that names it."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ValueError(f"unknown config key(s): {', '.join(unknown)}{_did_you_mean(unknown[0])} "
                             f"(known: {', '.join(field_names())})")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        from . import jsonio

        return jsonio.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Config:
        values = dict(values)
        if isinstance(values.get("lean_norm_gelu"), bool):  # saved before it took "auto" / "on" / "off"
            values["lean_norm_gelu"] = "on" if values["lean_norm_gelu"] else "off"
        if values and "goal_equilibria" not in values:  # saved before goals could be anchored: the learned field
            values["goal_equilibria"] = "learned"
        return cls().replace(**values)


def field_names() -> list[str]:
    """The fields of :class:`Config`: ``method`` first, then each part's in :data:`PARTS` order."""
    return ["method"] + [name for part in PARTS for name in part.field_names()]


# Short names users type for config fields, which string similarity alone does not find.
_ALIASES = {"lr": "learning_rate", "iters": "iterations", "steps": "grid_steps", "goals": "n_goals",
            "batch": "batch_size", "layers": "n_layers", "width": "hidden", "clip": "grad_clip",
            "seed": "--seed", "seeds": "--seeds"}


def _did_you_mean(key: str) -> str:
    """``"; did you mean 'learning_rate'?"`` for a mistyped key, or ``""``."""
    key = str(key)
    alias = _ALIASES.get(key.lower().replace("-", "_"))
    if alias is not None and alias.startswith("--"):
        return f"; did you mean the option {alias}?"
    close = [alias] if alias else difflib.get_close_matches(key, field_names(), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


PRESETS: dict[str, Config] = {
    # CONDOR's published LASA hyperparameters.
    "condor": Config(),
    # A few minutes on a 2-core CPU: smaller networks, fewer iterations, coarser evaluation grid.
    "quick": Config(hidden=128, latent_dim=128, iterations=4000, batch_size=128, chunk=250, grid=40,
                    grid_steps=2000, select_every=500, select_grid=10, select_steps=2000),
    # About a minute per LASA model on a 2-core CPU, chosen by time to accuracy (docs/results.md, "The fast
    # preset"): quick networks, a smaller batch, a higher learning rate decayed by a cosine, and demos
    # subsampled to about 250 points so a 15-step window covers 6 % of a LASA demonstration instead of 1.5 %.
    "fast": Config(hidden=128, latent_dim=128, iterations=4000, batch_size=64, learning_rate=1e-3,
                   lr_final_fraction=0.05, max_points=250, chunk=250, grid=40, grid_steps=2000,
                   select_every=1000, select_grid=10, select_steps=2000),
    # Seconds: for tests and smoke runs.
    "tiny": Config(hidden=32, latent_dim=32, iterations=200, batch_size=32, window=5, chunk=50, grid=10,
                   grid_steps=50, select_every=0),
}


# What a size preset sets for the multi-goal point-goal fields (the Multi-Condor family and stacked CONDOR;
# not StableNODE, whose goals are fixed by its Lyapunov correction, nor PUMA's poses) on top of its own
# values. `fast` anchors their goals: hand-drawn ends scatter and imitation pulls the learned equilibria off
# the goals (2-goal drawing of tests/handdrawn.py, 5 seeds, 2-core CPU: learned 2 seeds 5-7 % spurious at 1 %
# of the diagonal, goals up to 2.9 % of it away; anchored 0 % and 0.0 %). And it trains them twice as long,
# about a minute per model there: at 4 000 iterations one seed of 5 on the 3-goal drawing left 1.7 % of the
# grid trapped at a box corner and one on the close goals 2.9 % still moving; at 8 000 all ten are 0 %.
# Single-goal CONDOR keeps the learned step and 4 000: LASA's demonstrations end on their goal (0.28 mm).
_POINT_GOAL_FAMILIES = ("condor", "stacked")
MULTI_GOAL_PRESET_SETTINGS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "fast": MappingProxyType({"goal_equilibria": "anchored", "iterations": 8000}),
})

# What each method name sets on top of a size preset (mamp_jax.registry holds the methods).
METHODS: Mapping[str, Mapping[str, Any]] = MappingProxyType({n: method_spec(n).settings for n in method_names()})


def preset(name: str, method: str | None = None) -> Config:
    """The size preset ``name``, with the settings of ``method`` (a key of :data:`METHODS`) applied; both in
    any case. ``"auto"`` is :func:`mamp_jax.api.resolve_preset`'s (it needs the backend)."""
    name = canonical(name, PRESETS) or name
    if name not in PRESETS:
        hint = " (resolve it first: mamp_jax.resolve_preset)" if str(name).casefold() == "auto" else ""
        raise ValueError(f"unknown preset {name!r}{hint} (valid: {', '.join(PRESETS)})")
    config = PRESETS[name]
    if method is None:
        return config
    method = canonical(method, METHODS) or method
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (valid: {', '.join(METHODS)})")
    spec = method_spec(method)
    changes = dict(spec.settings)
    if spec.multi_goal:  # multi-goal methods keep the preset's n_goals only if it is not CONDOR's 1
        changes.setdefault("n_goals", max(config.n_goals, 2))
    if spec.multi_goal and spec.family in _POINT_GOAL_FAMILIES:
        changes = {**MULTI_GOAL_PRESET_SETTINGS.get(name, {}), **changes}
    return config.replace(**changes)


def is_multi_goal(method: str) -> bool:
    """Whether ``method`` learns several goals in one field."""
    return method_spec(method).multi_goal


THRESHOLD_PRESETS: Mapping[str, float] = MappingProxyType({
    "condor": 2.0,  # CONDOR's LASA protocol: 2 mm
    "thesis": 5.0,  # the thesis' multi-goal tables: 5 px
})
"""Named absolute spurious thresholds (data units) that ``--set threshold=NAME`` accepts."""


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parses ``key=value`` strings into typed values using the :class:`Config` field types; ``threshold``
    also takes a name of :data:`THRESHOLD_PRESETS`."""
    types = {f.name: f.type for f in dataclasses.fields(Config)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"override {item!r} is not of the form key=value")
        if key not in types:
            raise ValueError(f"unknown config key {key!r} in --set {item!r}{_did_you_mean(key)} "
                             f"(known: {', '.join(types)})")
        kind = types[key]
        try:
            if kind in ("bool", bool):
                low = raw.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(raw)
                out[key] = low in ("true", "1", "yes")
            elif kind in ("int", int):
                out[key] = int(raw)
            elif key == "threshold" and (name := raw.strip().lower()) in THRESHOLD_PRESETS:
                out[key] = THRESHOLD_PRESETS[name]
            elif kind in ("float", float):
                out[key] = float(raw)
            else:
                out[key] = raw
        except ValueError:
            raise ValueError(f"--set {item!r}: {raw!r} is not a valid {kind} for {key!r}") from None
    return out


__all__ = ["ACTIVATION_DTYPES", "MATMUL_ALGORITHMS", "METHODS", "MULTI_GOAL_PRESET_SETTINGS", "PARTS", "PRESETS",
           "REMAT_MODES", "THRESHOLD_PRESETS", "Config",
           "ContourConfig", "DataConfig", "EvalConfig", "ExecConfig", "FieldConfig", "LossConfig", "NetworkConfig",
           "OptimConfig", "PoseConfig", "SelectionConfig", "StableNodeConfig", "field_names", "is_multi_goal",
           "parse_overrides", "preset"]
