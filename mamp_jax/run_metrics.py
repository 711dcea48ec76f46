"""What a run's ``metrics.json`` holds: the evaluation its method calls for (grid, random start poses or
contour), its summary, and the entries beside it (threshold, data crossings, latent attractors, scale)."""

from __future__ import annotations

import sys
import warnings

import jax
import numpy as np

from .config import Config
from .data import Dataset, denormalize
from .data.crossings import crossing_pairs
from .data.spec import spec_labels
from .data.stroke_checks import check_strokes
from .evaluate import Evaluation
from .metrics.latent import model_latent_attractors, summarize_latent
from .metrics.threshold import ThresholdWarning, threshold_pct, threshold_value, threshold_warning
from .model import Model, Params
from .prepared import Prepared
from .registry import method_spec


def evaluate_run(model: Model, params: Params, prepared: Prepared, config: Config, *, grid=None,
                 grid_steps=None) -> Evaluation:
    """The evaluation ``config.method`` calls for (:func:`mamp_jax.methods.evaluation.evaluator`) of a trained
    run (a leading run axis on ``params``); ``grid``/``grid_steps`` default to the config's."""
    from .methods.evaluation import evaluator

    return evaluator(config).evaluate(model, params, prepared, config, grid=grid or config.grid,
                                      grid_steps=config.grid_steps if grid_steps is None else grid_steps,
                                      threshold=run_threshold(config, prepared))


def run_threshold(config: Config, prepared: Prepared) -> float:
    """The spurious threshold in data units on ``prepared``'s workspace (:mod:`mamp_jax.metrics.threshold`)."""
    return threshold_value(config, prepared.dataset.x_min, prepared.dataset.x_max)


def threshold_entry(config: Config, prepared: Prepared) -> dict:
    """``metrics.json``'s record of the threshold: in data units, as % of the workspace diagonal, and whether
    it was given in data units (``absolute``) or as that percentage."""
    x_min, x_max = prepared.dataset.x_min, prepared.dataset.x_max
    return {"threshold": run_threshold(config, prepared), "threshold_pct": threshold_pct(config, x_min, x_max),
            "threshold_absolute": config.threshold > 0}


def warn_threshold(config: Config, prepared: Prepared, stacklevel: int = 3) -> None:
    """A :class:`~mamp_jax.metrics.threshold.ThresholdWarning` where an absolute threshold does not fit the
    data (``stacklevel`` frames up: the caller of the public job)."""
    problem = threshold_warning(config, prepared.dataset.x_min, prepared.dataset.x_max)
    if problem:
        warnings.warn(f"{prepared.name}: {problem}", ThresholdWarning, stacklevel=stacklevel)


def data_crossings(prepared: Prepared) -> dict | None:
    """For planar multi-goal demonstrations, how many pairs of demonstrations with different goals cross
    (:func:`mamp_jax.data.crossings.crossing_pairs`): ``crossing_pairs`` and ``pairs_of_different_goals``.
    None for other data (one goal, a contour, more than 2 dimensions)."""
    dataset = prepared.dataset
    if not isinstance(dataset, Dataset) or dataset.dim != 2 or len(prepared.demos) < 2:
        return None
    goal_ids = np.asarray(dataset.goal_ids)
    if len(np.unique(goal_ids)) < 2:
        return None
    demos = [d[:n] for d, n in zip(prepared.demos, prepared.lengths)]
    n_ids = np.bincount(goal_ids)
    return {"crossing_pairs": len(crossing_pairs(demos, goal_ids)),
            "pairs_of_different_goals": int((len(goal_ids) ** 2 - np.sum(n_ids ** 2)) // 2)}


def data_notes(prepared: Prepared, spec: str, config: Config) -> list[dict]:
    """What :func:`mamp_jax.data.stroke_checks.check_strokes` finds in the demonstrations of a point-goal run
    on a Euclidean state space (strokes drawn the wrong way, ends apart from their goal, goals within the ends'
    scatter, starts shared by different goals), each ``{"kind", "items", "message"}``, the demonstrations
    named by their files; empty for other runs."""
    dataset = prepared.dataset
    if not isinstance(dataset, Dataset) or config.space != "euclidean" or len(prepared.demos) < 2:
        return []
    demos = [d[:n] for d, n in zip(prepared.demos, prepared.lengths)]
    goals = denormalize(np.asarray(dataset.goals, np.float64), dataset.x_min, dataset.x_max)
    labels = spec_labels(spec, len(demos))
    return [{"kind": n.kind, "items": list(n.items), "message": n.message}
            for n in check_strokes(demos, goals, np.asarray(dataset.goal_ids), labels)]


def data_entry(prepared: Prepared, spec: str, config: Config) -> dict | None:
    """The ``data`` entry of ``metrics.json``: :func:`data_crossings` and the ``notes`` of :func:`data_notes`;
    None when there is neither."""
    crossings, notes = data_crossings(prepared), data_notes(prepared, spec, config)
    return None if crossings is None and not notes else {**(crossings or {}), "notes": notes}


def announce_data(entry: dict | None, say=None) -> None:
    """Each finding of a :func:`data_entry` as a one-line note, before training: ``say(line)`` (default: printed
    on stderr)."""
    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    entry = entry or {}
    for note in entry.get("notes", []):
        say(f"note: {note['message']}")
    if entry.get("crossing_pairs"):
        say(f"note: {entry['crossing_pairs']} of {entry['pairs_of_different_goals']} pairs of demonstrations "
            "with different goals cross each other; no first-order field follows both through a crossing, so "
            "expect those reproductions to deviate there (see own_goal_pct)")


def latent_entry(model: Model, params: Params, config: Config) -> dict:
    """``{"latent_attractors": ...}`` for a Multi-Condor model's designed multi-goal latent field (whether
    each latent goal keeps its own attractor, :mod:`mamp_jax.metrics.latent`); empty for other methods."""
    if not method_spec(config.method).latent_goals or config.n_goals < 2 or config.latent_dynamics == "single":
        return {}
    return {"latent_attractors": summarize_latent(model_latent_attractors(model, params))}


def workspace_scale(dataset: Dataset, metrics: dict) -> dict:
    """The data's scale, so distances compare across datasets of different units and sizes: ``workspace``
    (``x_min``/``x_max``, the normalisation box in data units, and its ``diagonal``) and ``rmse_relative``,
    the RMSE as a percentage of that diagonal (mean/std/per_seed like ``rmse``)."""
    x_min, x_max = np.asarray(dataset.x_min, dtype=float), np.asarray(dataset.x_max, dtype=float)
    diagonal = float(np.linalg.norm(x_max - x_min))
    per_seed = [100.0 * v / diagonal for v in metrics["rmse"]["per_seed"]]
    return {"workspace": {"x_min": x_min.tolist(), "x_max": x_max.tolist(), "diagonal": diagonal},
            "rmse_relative": {"mean": float(np.mean(per_seed)), "std": float(np.std(per_seed)),
                              "per_seed": per_seed}}


def first_run(tree, index: int = 0):
    """The ``index``-th run of a pytree with a leading run axis."""
    return jax.tree.map(lambda a: a[index], tree)


def summarize_any(evaluation) -> dict:
    """The ``metrics.json`` entries of any method's evaluation (:mod:`mamp_jax.methods.evaluation`)."""
    from .methods.evaluation import summarize_result

    return summarize_result(evaluation)


__all__ = ["data_crossings", "evaluate_run", "first_run", "latent_entry", "run_threshold", "summarize_any",
           "threshold_entry", "warn_threshold", "workspace_scale"]
