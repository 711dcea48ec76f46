"""A data spec made ready for a run: the normalised dataset for training, the demonstrations in data units for
evaluation, and for the contour methods the contour of goals."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .config import Config
from .data import Dataset, denormalize, load_spec, prepare
from .registry import method_spec
from .report import data_unit


class Prepared(NamedTuple):
    dataset: Dataset  # normalised, for training (a ContinuousData for the continuous case)
    demos: np.ndarray  # (n_demos, T, dim) the same demonstrations in data units, edge-padded
    lengths: np.ndarray  # (n_demos,)
    name: str
    contour: Any = None  # the Contour of the continuous case, else None
    unit: str = "data units"  # the states' length unit, for the figures (mamp_jax.report.data_unit)


def prepare_spec(spec: str, config: Config) -> Prepared:
    """Loads a data spec (``lasa:NAME``, ``synthetic:NAME``, ``files:GLOB``; for the continuous method
    ``image:PATH``, ``image:builtin/NAME`` or ``shape:NAME``) and preprocesses it."""
    if not method_spec(config.method).demonstrations:  # a contour of goals
        return _prepare_contour(spec, config)
    raw, name = load_spec(spec)
    dataset = prepare(raw, n_goals=config.n_goals, window=config.window, margin=config.workspace_margin,
                      resample=config.resample or None, smoothing=config.smoothing, source=spec, space=config.space,
                      max_points=config.max_points or None, end_at_goal=config.end_at_goal)
    demos = np.asarray(denormalize(dataset.demos, dataset.x_min[None, None], dataset.x_max[None, None]))
    return Prepared(dataset, demos, np.asarray(dataset.lengths), name, unit=data_unit(spec))


CONTOUR_PREFIXES = ("image:", "shape:")


def _prepare_contour(spec: str, config: Config) -> Prepared:
    """A contour spec (``image:``/``shape:``), or demonstrations: then the goal curve is the circle through
    their ``n_goals`` goals (the thesis' Fig. 31) and the demonstrations are imitated too."""
    from .data.contour_data import circle_through_goals, continuous_data
    from .data.shapes import load_contour_spec

    if spec.startswith(CONTOUR_PREFIXES):
        contour, name = load_contour_spec(spec, n_points=config.contour_points)
        empty = np.zeros((0, 2, 2), np.float32)
        return Prepared(continuous_data(contour, config.contour_speed), empty, np.zeros(0, np.int32), name, contour,
                        data_unit(spec))
    raw, name = load_spec(spec)
    dataset = prepare(raw, n_goals=config.n_goals, window=config.window, margin=config.workspace_margin,
                      resample=config.resample or None, smoothing=config.smoothing, source=spec,
                      max_points=config.max_points or None, end_at_goal=config.end_at_goal)
    contour, dataset = circle_through_goals(dataset, config.contour_points, config.workspace_margin, source=spec)
    demos = np.asarray(denormalize(dataset.demos, dataset.x_min[None, None], dataset.x_max[None, None]))
    return Prepared(continuous_data(contour, config.contour_speed, dataset), demos, np.asarray(dataset.lengths),
                    f"{name} (circle through {config.n_goals} goals)", contour, data_unit(spec))


__all__ = ["CONTOUR_PREFIXES", "Prepared", "prepare_spec"]
