"""How a trained run of each method is evaluated and drawn: its reproductions and the spurious grid, random
start poses on state spaces with sphere parts, or the contour. Each method family names its evaluation, its
summary and its figures here; the jobs ask :func:`evaluator` instead of branching on the method."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from ..config import Config
from ..evaluate import Evaluation, evaluate, summarize
from ..registry import method_spec
from ..run_plots import write_contour_plots, write_grid_plots, write_pose_plots
from .continuous_evaluation import ContourEvaluation, evaluate_contour, summarize_contour
from .puma_evaluation import PoseEvaluation, evaluate_pose, summarize_pose


class Evaluator(NamedTuple):
    """A method's evaluation of a trained run (a leading run axis on ``params``)."""

    evaluate: Callable  # (model, params, prepared, config, *, grid, grid_steps, threshold) -> result
    summarize: Callable  # (result) -> the entries of metrics.json
    result: type  # what ``evaluate`` returns
    write_plots: Callable  # (plots_dir, model, params, prepared, result, logs, run, steps) -> files written


def _grid(model, params, prepared, config: Config, *, grid, grid_steps, threshold):
    return evaluate(model, params, prepared.demos, prepared.lengths, grid=grid, grid_steps=grid_steps,
                    threshold=threshold, grid_batch=config.grid_batch, run_axes=1)


def _poses(model, params, prepared, config: Config, *, grid, grid_steps, threshold):
    # Random start poses instead of a grid; their count and threshold come from the config.
    return evaluate_pose(model, params, prepared.demos, prepared.lengths, config, steps=grid_steps)


def _contour(model, params, prepared, config: Config, *, grid, grid_steps, threshold):
    return evaluate_contour(model, params, prepared.contour.theta, grid=grid, grid_steps=grid_steps,
                            threshold=threshold, grid_batch=config.grid_batch, run_axes=1)


GRID = Evaluator(_grid, summarize, Evaluation, write_grid_plots)
POSES = Evaluator(_poses, summarize_pose, PoseEvaluation, write_pose_plots)
CONTOUR = Evaluator(_contour, summarize_contour, ContourEvaluation, write_contour_plots)


def evaluator(config: Config) -> Evaluator:
    """The evaluation of ``config.method`` on ``config.space``."""
    if method_spec(config.method).goals == "contour":
        return CONTOUR
    if config.space != "euclidean":  # sphere parts (the PUMA methods only: Config checks it)
        return POSES
    return GRID


def summarize_result(result) -> dict:
    """The ``metrics.json`` entries of any evaluator's result."""
    for candidate in (CONTOUR, POSES, GRID):
        if isinstance(result, candidate.result):
            return candidate.summarize(result)
    raise TypeError(f"no evaluator returns a {type(result).__name__}")


__all__ = ["CONTOUR", "GRID", "POSES", "Evaluator", "evaluator", "summarize_result"]
