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

The search space is :mod:`~mamp_jax.tune_space`, the objective :mod:`~mamp_jax.tune_objective`, the reports
:mod:`~mamp_jax.tune_report`; this module opens the study and runs it, and every public name of the three is
importable from here too.

Optuna is imported inside functions only, lazily, so ``import mamp_jax`` stays light.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .config import Config
from .prepared import prepare_spec
from .tune_objective import GOAL_WEIGHT as GOAL_WEIGHT
from .tune_objective import SPURIOUS_WEIGHT as SPURIOUS_WEIGHT
from .tune_objective import coarse_config as coarse_config
from .tune_objective import default_report_every as default_report_every
from .tune_objective import evaluate_value as evaluate_value
from .tune_objective import make_objective as make_objective
from .tune_objective import objective_value as objective_value
from .tune_objective import progress_params as progress_params
from .tune_objective import scalar_metrics as scalar_metrics
from .tune_report import BEST_FILE as BEST_FILE
from .tune_report import HISTORY_FILE as HISTORY_FILE
from .tune_report import TRIALS_FILE as TRIALS_FILE
from .tune_report import best_summary as best_summary
from .tune_report import history_figure as history_figure
from .tune_report import trials_table as trials_table
from .tune_report import write_reports as write_reports
from .tune_space import Param as Param
from .tune_space import SearchSpace as SearchSpace
from .tune_space import check_space as check_space
from .tune_space import default_space as default_space

if TYPE_CHECKING:
    import optuna

STORAGE_FILE = "optuna.db"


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


__all__ = ["Param", "SearchSpace", "best_summary", "check_space", "coarse_config", "default_pruner",
           "default_space", "make_objective", "objective_value", "open_study", "storage_url", "trials_table",
           "tune", "write_reports"]
