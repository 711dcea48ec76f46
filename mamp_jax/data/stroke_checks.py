"""Checks of hand-drawn multi-goal demonstrations, before training: what a drawing gets wrong.

A mouse-drawn set has strokes that end beside their goal cluster, strokes drawn the wrong way (from the goal
outwards), goals that lie closer than the strokes' own scatter, and starts shared by strokes of different
goals. None of them stops training, but each can put a k-means goal where no stroke ends or ask one field
for two directions at one point. :func:`check_strokes` names them; :func:`auto_goal_count` picks the number
of goals from the end points with the strokes drawn the wrong way kept out.

Distances are relative to the diagonal of the demonstrations' bounding box (any unit works).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .kmeans import kmeans_goals

__all__ = ["DataNote", "auto_goal_count", "check_strokes", "reversed_strokes"]

NEAR = 0.02
"""Two points are at the same place within this share of the diagonal (a stroke's start on others' ends,
two strokes' starts)."""

FAR = 0.05
"""An end point farther than this share of the diagonal from its goal (the centroid of its cluster) lies
apart from it."""

MAX_AUTO_GOALS = 8


class DataNote(NamedTuple):
    """One finding: ``kind`` (``"reversed"``, ``"far_end"``, ``"close_goals"``, ``"shared_start"``), the
    demonstrations (or goals, for ``close_goals``) it concerns, and a one-line message naming them."""

    kind: str
    items: tuple[int, ...]
    message: str


def _diagonal(demos: Sequence[np.ndarray]) -> float:
    points = np.concatenate([np.asarray(d, np.float64) for d in demos])
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0


def reversed_strokes(demos: Sequence[np.ndarray], near: float = NEAR) -> list[int]:
    """Demonstrations that start where at least two others end (within ``near`` of the diagonal) and do not
    end there themselves: drawn from a goal outwards."""
    starts = np.stack([np.asarray(d[0], np.float64) for d in demos])
    ends = np.stack([np.asarray(d[-1], np.float64) for d in demos])
    radius = near * _diagonal(demos)
    found = []
    for i in range(len(demos)):
        others = np.delete(ends, i, axis=0)
        starts_on_ends = np.sum(np.linalg.norm(others - starts[i], axis=1) <= radius) >= 2
        ends_there = np.sum(np.linalg.norm(others - ends[i], axis=1) <= radius) >= 2
        if starts_on_ends and not ends_there:
            found.append(i)
    return found


def check_strokes(demos: Sequence[np.ndarray], goals: np.ndarray, goal_ids: np.ndarray,
                  labels: Sequence[str] | None = None) -> list[DataNote]:
    """The findings of :mod:`this module <mamp_jax.data.stroke_checks>` on ``demos`` (``(T_i, dim)`` each, data
    units), with their ``goals`` ``(n_goals, dim)`` (data units) and each demonstration's goal ``goal_ids``.
    ``labels`` name the demonstrations in the messages (default ``demo 0``, ``demo 1``, ...)."""
    demos = [np.asarray(d, np.float64) for d in demos]
    goals, goal_ids = np.asarray(goals, np.float64), np.asarray(goal_ids)
    labels = list(labels) if labels is not None else [f"demo {i}" for i in range(len(demos))]
    diagonal = _diagonal(demos)
    starts = np.stack([d[0] for d in demos])
    ends = np.stack([d[-1] for d in demos])
    notes = []
    flipped = reversed_strokes(demos)
    for i in flipped:
        notes.append(DataNote("reversed", (i,), f"{labels[i]} starts where other demonstrations end: drawn the "
                              "wrong way (from its goal outwards)? Its end is taken as a goal's end point"))
    for i in range(len(demos)):
        g = int(goal_ids[i])
        distance = float(np.linalg.norm(ends[i] - goals[g]))
        if distance > FAR * diagonal:
            members = np.flatnonzero((goal_ids == g) & (np.arange(len(demos)) != i))
            moved = (f"; without it goal {g} moves {np.linalg.norm(ends[members].mean(0) - goals[g]):.3g}"
                     if len(members) else "")
            notes.append(DataNote("far_end", (i,), f"{labels[i]} ends {distance:.3g} from goal {g} "
                                  f"({100 * distance / diagonal:.1f} % of the diagonal){moved}"))
    spread = _end_spread(ends, goals, goal_ids, exclude=flipped)
    for g in range(len(goals)):
        for h in range(g + 1, len(goals)):
            gap = float(np.linalg.norm(goals[g] - goals[h]))
            if gap < max(4.0 * spread, NEAR * diagonal):
                notes.append(DataNote("close_goals", (g, h), f"goals {g} and {h} are {gap:.3g} apart, within the "
                                      f"scatter of the strokes' ends ({spread:.3g}): they may be one goal"))
    radius = NEAR * diagonal
    for i in range(len(demos)):
        for j in range(i + 1, len(demos)):
            if goal_ids[i] != goal_ids[j] and np.linalg.norm(starts[i] - starts[j]) <= radius:
                notes.append(DataNote("shared_start", (i, j), f"{labels[i]} and {labels[j]} start at the same "
                                      f"place but go to different goals ({goal_ids[i]} and {goal_ids[j]})"))
    return notes


def _end_spread(ends, goals, goal_ids, exclude=()) -> float:
    """The median distance of the end points (but ``exclude``) to their goal."""
    keep = np.setdiff1d(np.arange(len(ends)), np.asarray(exclude, int))
    if not len(keep):
        return 0.0
    return float(np.median(np.linalg.norm(ends[keep] - goals[goal_ids[keep]], axis=1)))


def auto_goal_count(demos: Sequence[np.ndarray], max_goals: int = MAX_AUTO_GOALS) -> int:
    """The number of goals of ``demos``, from their end points: the strokes drawn the wrong way left out
    (:func:`reversed_strokes`), one goal when every end lies within ``NEAR`` of the diagonal of their mean,
    else the k in ``2..max_goals`` of the best silhouette of k-means."""
    demos = [np.asarray(d, np.float64) for d in demos]
    flipped = set(reversed_strokes(demos))
    ends = np.stack([d[-1] for i, d in enumerate(demos) if i not in flipped] or [demos[0][-1]])
    diagonal = _diagonal(demos)
    if np.all(np.linalg.norm(ends - ends.mean(axis=0), axis=1) <= NEAR * diagonal):
        return 1
    distinct = len(np.unique(ends, axis=0))
    best_k, best_score = 1, -np.inf
    for k in range(2, min(max_goals, distinct - 1 if distinct > 2 else distinct) + 1):
        _, labels = kmeans_goals(ends, k)
        score = _silhouette(ends, labels)
        if score > best_score:
            best_k, best_score = k, score
    return best_k


def _silhouette(points: np.ndarray, labels: np.ndarray) -> float:
    """The mean silhouette of a clustering (0 for a point alone in its cluster)."""
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    scores = []
    for i in range(len(points)):
        own = labels == labels[i]
        if own.sum() < 2:
            scores.append(0.0)
            continue
        a = d[i, own].sum() / (own.sum() - 1)
        b = min(d[i, labels == c].mean() for c in np.unique(labels) if c != labels[i])
        scores.append((b - a) / max(a, b) if max(a, b) > 0 else 0.0)
    return float(np.mean(scores))
