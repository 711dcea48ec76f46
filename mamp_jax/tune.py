"""Hyperparameter search with Optuna (``mamp tune``).

A study samples configs from a :class:`SearchSpace`, trains each one (one seed, the same seed for every
trial, so trials differ by their hyperparameters only), evaluates it and minimises
:func:`objective_value`. Trials report a cheap intermediate objective while they train (the same
objective on the coarse selection grid, ``select_grid`` points per axis and ``select_steps`` Euler steps),
and a :class:`optuna.pruners.MedianPruner` stops those that fall behind the median of earlier trials.

Studies live in an Optuna storage: by default the embedded SQLite file ``<out>/optuna.db``; any Optuna
RDB URL (``postgresql://user:pass@host/db``, ``mysql://...``) works too. Several ``mamp tune`` processes
given the same ``--storage`` and ``--study`` cooperate on one study (``load_if_exists=True``): each runs
its own ``--trials`` trials and the sampler sees everyone's results, on one machine or on many.

Optuna is imported here only, lazily, so ``import mamp_jax`` stays light.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import io
import json
import math
import shlex
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp

from . import jsonio
from .checkpoint import atomic_write
from .config import METHODS, Config, field_names
from .methods import CONDOR_FAMILY, build_model
from .model import Params, stats_from_dataset
from .pipeline import evaluate_run, prepare_spec, summarize_any
from .train import NumericalFault, Progress, chunk_lengths, fit_method, seed_keys

if TYPE_CHECKING:
    import optuna

TRIALS_FILE = "tune_trials.csv"
BEST_FILE = "best_config.json"
HISTORY_FILE = "tune_history.png"
STORAGE_FILE = "optuna.db"

# Weights of objective_value: one percentage point of spurious grid starts costs as much as one data unit
# (mm for LASA) of reproduction RMSE, and so does one data unit of mean end-to-goal distance.
GOAL_WEIGHT = 1.0
SPURIOUS_WEIGHT = 1.0

_KINDS = ("float", "int", "categorical")
_SPEC_KEYS = {"type", "low", "high", "log", "choices"}


# --------------------------------------------------------------------------------------------------------
# Search space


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
    multi_condor = method.startswith("multi_condor")
    if multi_condor and config.latent_dynamics in ("gaussian", "gaussian_normalized", "additive_gaussian"):
        params.append(Param("sigma", "float", 0.3, 3.0, log=True))
    if multi_condor and METHODS.get(method, {}).get("mapping_weight", 0.0) > 0:
        params += [Param("mapping_weight", "float", 0.1, 10.0, log=True),
                   Param("mapping_decay", "float", 0.99, 0.9999)]
    return SearchSpace(tuple(params))


# --------------------------------------------------------------------------------------------------------
# Objective


def _mean(metrics: Mapping[str, Any], key: str) -> float | None:
    """``metrics[key]["mean"]`` (a :func:`~mamp_jax.evaluate.summarize` dict) or ``metrics[key]`` (flat)."""
    value = metrics.get(key)
    if isinstance(value, Mapping):
        value = value.get("mean")
    return None if value is None else float(value)


def objective_value(metrics: Mapping[str, Any], goal_weight: float = GOAL_WEIGHT,
                    spurious_weight: float = SPURIOUS_WEIGHT) -> float:
    """CONDOR-style scalar to minimise: ``rmse + goal_weight * goal_distance + spurious_weight * spurious_pct``.

    ``metrics`` is a summary dict of :func:`~mamp_jax.pipeline.summarize_any` (``{"rmse": {"mean": ...}}``)
    or the same keys with plain numbers. ``rmse`` is the reproductions' RMSE against the demonstrations and
    ``goal_distance`` the grid ends' mean distance to their nearest goal, both in data units (mm for LASA);
    ``spurious_pct`` is in percent (0-100). A contour run has no RMSE: ``chamfer_mean`` (data units) stands
    in; a pose run has no grid goal distance: ``position_error_median`` (data units) stands in. A missing
    or non-finite term makes the value ``inf`` (worst), so a diverged model never looks good.
    """
    rmse = _mean(metrics, "rmse")
    if rmse is None:
        rmse = _mean(metrics, "chamfer_mean")
    goal = _mean(metrics, "goal_distance")
    if goal is None:
        goal = _mean(metrics, "position_error_median")
    spurious = _mean(metrics, "spurious_pct")
    terms = (rmse, goal, spurious)
    if any(t is None or not math.isfinite(t) for t in terms):
        return math.inf
    return rmse + goal_weight * goal + spurious_weight * spurious


def scalar_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The run-mean of every metric (non-finite ones as None) and ``goals_stable``: JSON for user attrs."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, Mapping) and "mean" in value:
            out[key] = value["mean"] if math.isfinite(value["mean"]) else None
        elif isinstance(value, bool | int | float):
            out[key] = value
    return out


def coarse_config(config: Config) -> Config:
    """The config of the intermediate evaluations: the selection grid (``select_grid`` per axis, at least 2,
    ``select_steps`` Euler steps) instead of the final one, and as many random poses as it has points."""
    grid = max(2, config.select_grid)
    return config.replace(grid=grid, grid_steps=config.select_steps,
                          eval_starts=min(config.eval_starts, grid ** 3))


def progress_params(config: Config, progress: Progress, dataset) -> Params:
    """The selected model so far of a one-seed :func:`~mamp_jax.train.fit_method` run, as params with a
    leading run axis of 1 (what :func:`~mamp_jax.pipeline.evaluate_run` takes)."""
    net = progress.state.best_net  # (1, ...) leaves; stacked_condor: (n_goals, ...), one per goal
    if config.method == "stacked_condor":
        net = jax.tree.map(lambda a: jnp.reshape(a, (1,) + a.shape), net)
    stats = jax.tree.map(lambda a: a[None], stats_from_dataset(dataset))
    return Params(net, stats)


def evaluate_value(model, params: Params, prepared, config: Config) -> tuple[float, dict]:
    """``(objective_value, summary metrics)`` of ``params`` evaluated with ``config``'s grid."""
    metrics = summarize_any(jax.block_until_ready(evaluate_run(model, params, prepared, config)))
    return objective_value(metrics), metrics


# --------------------------------------------------------------------------------------------------------
# The study


def default_report_every(config: Config) -> int:
    """Chunks between intermediate reports: about 8 reports over the run."""
    return max(1, math.ceil(len(chunk_lengths(config)) / 8))


def default_pruner(config: Config) -> optuna.pruners.BasePruner:
    """:class:`~optuna.pruners.MedianPruner`: after 5 finished trials, stop a trial whose intermediate value
    is worse than the median of the others' at the same iteration; never in the first quarter of a run,
    where every model is still poor."""
    import optuna

    return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=config.iterations // 4)


def storage_url(storage: str | None, out_dir) -> str | None:
    """``storage``, else the SQLite file ``<out_dir>/optuna.db`` (None: in memory, when there is no out_dir)."""
    if storage:
        return storage
    if out_dir is None:
        return None
    return f"sqlite:///{(Path(out_dir) / STORAGE_FILE).resolve()}"


def open_study(storage: str | None, study_name: str, sampler=None, pruner=None) -> optuna.Study:
    """Creates the study or joins the existing one of that name (what lets many workers share it)."""
    import optuna

    try:
        return optuna.create_study(storage=storage, study_name=study_name, direction="minimize", sampler=sampler,
                                   pruner=pruner, load_if_exists=True)
    except ImportError as err:  # e.g. postgresql:// without a driver
        raise ValueError(f"--storage {storage!r}: its database driver is not installed ({err} For PostgreSQL: "
                         "pip install psycopg2-binary)") from None
    except Exception as err:
        if isinstance(err, KeyboardInterrupt):
            raise
        raise ValueError(f"--storage {storage!r}: cannot open the study {study_name!r} ({type(err).__name__}: "
                         f"{err})") from None


def _check_same_study(study: optuna.Study, spec: str, config: Config) -> None:
    """A study joined again must tune the same data and base config, or its trials are not comparable."""
    attrs = study.user_attrs
    if "data" not in attrs:
        study.set_user_attr("data", spec)
        study.set_user_attr("base_config", config.to_dict())
        return
    if attrs["data"] != spec:
        raise ValueError(f"study {study.study_name!r} tunes data {attrs['data']!r}, not {spec!r} (use another --study)")
    base = attrs.get("base_config", {})
    changed = sorted(k for k, v in config.to_dict().items() if k in base and base[k] != v)
    if changed:
        k = changed[0]
        raise ValueError(f"study {study.study_name!r} was started with {k}={base[k]!r}, this call has "
                         f"{k}={getattr(config, k)!r} ({len(changed)} field(s) differ; use the same options or "
                         "another --study)")


def make_objective(config: Config, spec: str, space: SearchSpace, *, seed: int = 0,
                   report_every: int | None = None, log=None):
    """The Optuna objective: sample ``space`` into ``config``, train one seed, return :func:`objective_value`.

    Every ``report_every`` chunks (default :func:`default_report_every`) the selected model so far is
    evaluated on :func:`coarse_config`'s grid and ``trial.report(value, iterations_done)``; a trial the
    pruner stops raises :class:`optuna.TrialPruned`. A NaN/inf in training
    (:class:`~mamp_jax.train.NumericalFault`) prunes the trial too, its message kept in the trial's
    ``fault`` user attribute. User attributes of a finished trial: ``params``, ``metrics`` (run means),
    ``train_seconds``, ``selected_iteration``.
    """
    import optuna

    log = log or (lambda message: print(message, file=sys.stderr))

    def objective(trial: optuna.Trial) -> float:
        params = {p.name: p.suggest(trial) for p in space.params}
        trial.set_user_attr("params", params)
        trial_config = config.replace(**params)
        prepared = prepare_spec(spec, trial_config)
        model = build_model(trial_config, prepared.dataset.dim)
        coarse = coarse_config(trial_config)
        every = report_every or default_report_every(trial_config)
        n_chunks = len(chunk_lengths(trial_config))

        def on_chunk(progress: Progress) -> None:
            # The last chunk is judged by the final evaluation instead.
            if progress.chunks_done % every or progress.chunks_done >= n_chunks:
                return
            current = progress_params(trial_config, progress, prepared.dataset)
            value, _ = evaluate_value(model, current, prepared, coarse)
            trial.report(value, progress.iterations_done)
            if trial.should_prune():
                raise optuna.TrialPruned(f"pruned at iteration {progress.iterations_done} (value {value:.4g})")

        try:
            result = fit_method(trial_config, prepared.dataset, seed_keys(seed, 1), progress=False,
                                on_chunk=on_chunk)
        except NumericalFault as fault:
            trial.set_user_attr("fault", str(fault))
            log(f"trial {trial.number}: {fault}")
            raise optuna.TrialPruned(f"numerical fault: {fault}") from None
        value, metrics = evaluate_value(model, result.params, prepared, trial_config)
        trial.set_user_attr("metrics", scalar_metrics(metrics))
        trial.set_user_attr("train_seconds", result.seconds)
        trial.set_user_attr("selected_iteration", int(result.selected_step[0]))
        return value

    return objective


def tune(config: Config, spec: str, n_trials: int, storage: str | None = None, study_name: str | None = None, *,
         space: SearchSpace | None = None, out_dir=None, seed: int = 0, sampler=None, pruner=None,
         report_every: int | None = None, progress: bool = True, train_args: list[str] | None = None) -> optuna.Study:
    """Runs ``n_trials`` trials of a hyperparameter search on data ``spec`` around the base ``config``.

    Args:
        config: the base config; the fields of ``space`` are sampled, all others stay as they are.
        storage: an Optuna storage URL; default: the SQLite file ``<out_dir>/optuna.db`` (in memory without
            ``out_dir``). Several processes given the same storage and ``study_name`` cooperate on one study,
            each running its own ``n_trials`` (on many machines: a PostgreSQL/MySQL URL they all reach).
        study_name: default ``"<method>-<spec>"``. A study joined again must have the same data and base
            config (a ValueError otherwise).
        space: default :func:`default_space`; every bound and choice is checked against ``config`` first.
        out_dir: where the reports go (:func:`write_reports`): ``tune_trials.csv``, ``best_config.json``,
            ``tune_history.png``, each written atomically, and the default SQLite storage.
        seed: the training seed of every trial.
        sampler, pruner: default TPE and :func:`default_pruner`.
        report_every: chunks between intermediate reports (:func:`make_objective`).
        train_args: ``mamp train`` arguments that recreate ``config`` (the CLI's), for the command line in
            ``best_config.json``.

    Bad input (``n_trials < 1``, a space that does not fit the config, unloadable data, a storage that
    cannot be opened) is a ValueError raised before anything is written. Returns the study.
    """
    import optuna
    from tqdm.auto import tqdm

    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"--trials {n_trials!r}: must be an integer >= 1")
    space = space or default_space(config)
    check_space(space, config)
    prepare_spec(spec, config)  # bad data fails here, before the storage or any file is created
    study_name = study_name or f"{config.method}-{spec}"
    url = storage_url(storage, out_dir)
    if out_dir is not None and storage is None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    study = open_study(url, study_name, sampler, pruner or default_pruner(config))
    _check_same_study(study, spec, config)

    bar = tqdm(total=n_trials, desc=f"tune {study_name}", unit="trial", disable=not progress)
    log = (lambda message: bar.write(message, file=sys.stderr)) if progress else None
    objective = make_objective(config, spec, space, seed=seed, report_every=report_every, log=log)

    def advance(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        bar.update(1)
        done = [t.value for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]
        if done:
            bar.set_postfix({"best": f"{min(done):.4g}", "last": trial.state.name.lower()})

    try:
        with bar:
            # A config the sampled values make invalid fails that trial only (Optuna logs why).
            study.optimize(objective, n_trials=n_trials, catch=(ValueError,), callbacks=[advance])
    finally:  # also after Ctrl-C: the reports cover every trial stored so far
        if out_dir is not None and study.get_trials(deepcopy=False):
            write_reports(study, config, out_dir, train_args=train_args)
    return study


# --------------------------------------------------------------------------------------------------------
# Reports


def trials_table(study: optuna.Study) -> list[dict[str, Any]]:
    """One row per trial: number, state, value, duration (s), every param, the main metrics, the fault."""
    names = sorted({k for t in study.get_trials(deepcopy=False) for k in t.params})
    rows = []
    for t in study.get_trials(deepcopy=False):
        metrics = t.user_attrs.get("metrics", {})
        duration = t.duration.total_seconds() if t.duration is not None else None
        row = {"number": t.number, "state": t.state.name, "value": t.value, "duration_s": duration}
        row.update({f"param_{k}": t.params.get(k) for k in names})
        row.update({k: metrics.get(k) for k in ("rmse", "goal_distance", "spurious_pct")})
        row["last_intermediate"] = t.intermediate_values[max(t.intermediate_values)] if t.intermediate_values \
            else None
        row["fault"] = t.user_attrs.get("fault", "")
        rows.append(row)
    return rows


def best_summary(study: optuna.Study, config: Config, train_args: list[str] | None = None) -> dict | None:
    """The best finished trial as JSON: its ``params``, ``set`` (``key=value`` overrides for ``mamp train
    --set``), ``config`` (the full config, ``Config.from_dict(...)`` loads it), ``metrics`` and, given
    ``train_args``, the ``command`` that trains it. None when no trial has finished."""
    import optuna

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        return None
    best = min(complete, key=lambda t: t.value)
    best_config = config.replace(**best.params)
    overrides = [f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}" for k, v in best.params.items()]
    out = {"study": study.study_name, "trial": best.number, "value": best.value, "params": best.params,
           "set": overrides, "metrics": best.user_attrs.get("metrics", {}), "config": best_config.to_dict()}
    if train_args is not None:
        out["command"] = shlex.join(["mamp", "train", *_merge_sets(train_args, overrides)])
    return out


def _merge_sets(train_args: list[str], overrides: list[str]) -> list[str]:
    """``train_args`` with ``overrides`` appended to its ``--set`` list (or a new ``--set``)."""
    args = list(train_args)
    if "--set" not in args:
        return [*args, "--set", *overrides]
    at = args.index("--set") + 1
    while at < len(args) and not args[at].startswith("--"):
        at += 1
    return args[:at] + overrides + args[at:]


def history_figure(path, study: optuna.Study) -> Path:
    """``tune_history.png``: the value of every finished trial, pruned trials at their last intermediate value
    (crosses), and the best value so far (a step line), against the trial number."""
    import optuna

    from .plot import _plt

    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    done, pruned = [], []
    for t in study.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.COMPLETE and math.isfinite(t.value):
            done.append((t.number, t.value))
        elif t.state == optuna.trial.TrialState.PRUNED and t.intermediate_values:
            pruned.append((t.number, t.intermediate_values[max(t.intermediate_values)]))
    fig, ax = plt.subplots(figsize=(7, 4))
    if done:
        numbers, values = zip(*sorted(done))
        ax.plot(numbers, values, "o", color="tab:blue", label="trial")
        best = [min(values[: i + 1]) for i in range(len(values))]
        ax.step(numbers, best, where="post", color="tab:red", label="best so far")
    if pruned:
        numbers, values = zip(*pruned)
        ax.plot(numbers, values, "x", color="0.5", label="pruned (last report)")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (rmse + goal distance + % spurious)")
    ax.set_title(f"{study.study_name}: {len(done)} finished, {len(pruned)} pruned")
    values = [v for _, v in done + pruned]
    if values:
        ax.legend()
        if min(values) > 0 and max(values) > 10 * min(values):  # a log axis only where values span decades
            ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    buffer = io.BytesIO()  # written through atomic_write: workers sharing an out folder never clash on a tmp name
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, buffer.getvalue())
    return Path(path)


def write_reports(study: optuna.Study, config: Config, out_dir, train_args: list[str] | None = None) -> list[Path]:
    """Writes ``tune_trials.csv``, ``best_config.json`` (when a trial has finished) and ``tune_history.png``
    under ``out_dir``, each atomically (a temporary file, then a rename)."""
    out_dir = Path(out_dir)
    rows = trials_table(study)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else ["number"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out_dir / TRIALS_FILE, buffer.getvalue())
    written = [out_dir / TRIALS_FILE]
    best = best_summary(study, config, train_args)
    if best is not None:
        jsonio.write(out_dir / BEST_FILE, best, indent=2)
        written.append(out_dir / BEST_FILE)
    written.append(history_figure(out_dir / HISTORY_FILE, study))
    return written


__all__ = ["Param", "SearchSpace", "best_summary", "check_space", "coarse_config", "default_pruner",
           "default_space", "make_objective", "objective_value", "open_study", "storage_url", "trials_table",
           "tune", "write_reports"]
