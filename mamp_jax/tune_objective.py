"""What a ``mamp tune`` trial minimises: :func:`objective_value` of a run's metrics, the cheap intermediate
evaluation a trial reports while it trains, and :func:`make_objective`, the Optuna objective that trains and
evaluates one sampled config.

Optuna is imported inside :func:`make_objective` only, so ``import mamp_jax`` stays light.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from .config import Config
from .methods import build_model
from .model import Params, stats_from_dataset
from .prepared import prepare_spec
from .registry import method_spec
from .run_metrics import evaluate_run, summarize_any
from .training import NumericalFault, Progress, chunk_lengths, fit_method, seed_keys
from .tune_space import SearchSpace

# Weights of objective_value: one percentage point of spurious grid starts costs as much as one data unit
# (mm for LASA) of reproduction RMSE, and so does one data unit of mean end-to-goal distance.
GOAL_WEIGHT = 1.0
SPURIOUS_WEIGHT = 1.0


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
    """The selected model so far of a one-seed :func:`~mamp_jax.training.fit_method` run, as params with a
    leading run axis of 1 (what :func:`~mamp_jax.pipeline.evaluate_run` takes)."""
    net = progress.state.best_net  # (1, ...) leaves; stacked_condor: (n_goals, ...), one per goal
    if method_spec(config.method).family == "stacked":
        net = jax.tree.map(lambda a: jnp.reshape(a, (1,) + a.shape), net)
    stats = jax.tree.map(lambda a: a[None], stats_from_dataset(dataset))
    return Params(net, stats)


def evaluate_value(model, params: Params, prepared, config: Config) -> tuple[float, dict]:
    """``(objective_value, summary metrics)`` of ``params`` evaluated with ``config``'s grid."""
    metrics = summarize_any(jax.block_until_ready(evaluate_run(model, params, prepared, config)))
    return objective_value(metrics), metrics


def default_report_every(config: Config) -> int:
    """Chunks between intermediate reports: about 8 reports over the run."""
    return max(1, math.ceil(len(chunk_lengths(config)) / 8))


def make_objective(config: Config, spec: str, space: SearchSpace, *, seed: int = 0,
                   report_every: int | None = None, log=None):
    """The Optuna objective: sample ``space`` into ``config``, train one seed, return :func:`objective_value`.

    Every ``report_every`` chunks (default :func:`default_report_every`) the selected model so far is
    evaluated on :func:`coarse_config`'s grid and ``trial.report(value, iterations_done)``; a trial the
    pruner stops raises :class:`optuna.TrialPruned`. A NaN/inf in training
    (:class:`~mamp_jax.training.NumericalFault`) prunes the trial too, its message kept in the trial's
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
