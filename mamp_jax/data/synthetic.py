"""Deterministic synthetic multi-goal demonstrations in a ``[0, 100]^2`` "mm" workspace.

Each demonstration is an interpolating spline from its start through 1-3 random waypoints to its goal,
plus small smooth noise, traversed with an ease-out timing so the speed falls to zero at the goal.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.interpolate import splev, splprep

from ..names import canonical, closest

__all__ = ["SYNTHETIC_NAMES", "make_synthetic", "synthetic_goals", "synthetic_n_goals"]

SYNTHETIC_NAMES: tuple[str, ...] = ("two_goals", "three_goals", "close_goals", "overlapping_starts", "cyclic",
                                    "five_goals", "eight_goals")


class _Scenario(NamedTuple):
    goals: tuple[tuple[float, float], ...]  # sorted lexicographically, like k-means goals
    start_radius: tuple[float, float]  # starts lie this far from their goal ...
    start_spread_deg: float  # ... within +-this angle of the direction pointing away from the other goals
    loop_radius: float  # > 0: every demo makes one loop of about this radius
    start_on_previous_path: bool  # first demo of goal j starts on the first demo path of goal j - 1


_SCENARIOS: dict[str, _Scenario] = {
    "two_goals": _Scenario(((35.0, 50.0), (65.0, 50.0)), (20.0, 32.0), 65.0, 0.0, False),
    "three_goals": _Scenario(((25.0, 30.0), (50.0, 72.0), (75.0, 30.0)), (16.0, 24.0), 50.0, 0.0, False),
    "close_goals": _Scenario(((44.0, 50.0), (56.0, 50.0)), (25.0, 38.0), 70.0, 0.0, False),
    "overlapping_starts": _Scenario(
        ((30.0, 65.0), (50.0, 28.0), (70.0, 65.0)), (20.0, 30.0), 55.0, 0.0, True
    ),
    "cyclic": _Scenario(((35.0, 42.0), (65.0, 58.0)), (28.0, 36.0), 50.0, 5.0, False),
}


def _ring(n_goals: int, radius: float) -> tuple[tuple[float, float], ...]:
    """``n_goals`` goals evenly on a circle around the workspace centre, sorted lexicographically."""
    angles = np.pi / 2 + 2 * np.pi * np.arange(n_goals) / n_goals
    points = [(round(50.0 + radius * np.cos(a), 6), round(50.0 + radius * np.sin(a), 6)) for a in angles]
    return tuple(sorted(points))


# Many goals (beyond the thesis' 2 and 3): goals on a ring, demos arriving from outside it.
_SCENARIOS["five_goals"] = _Scenario(_ring(5, 28.0), (12.0, 19.0), 40.0, 0.0, False)
_SCENARIOS["eight_goals"] = _Scenario(_ring(8, 30.0), (10.0, 17.0), 30.0, 0.0, False)

_WORKSPACE = (2.0, 98.0)  # starts are clipped into this box
_END_JITTER = 0.3  # demos stop at most this far from their goal, like a human would
_NOISE_AMPLITUDE = 0.15  # per sinusoid of the smooth noise
_EASE_OUT_POWER = 2.0  # u = 1 - (1 - tau)^p: speed falls linearly to zero at the goal


def _scenario(name: str) -> _Scenario:
    name = canonical(name, _SCENARIOS) or name
    if name not in _SCENARIOS:
        close = closest(name, SYNTHETIC_NAMES)
        hint = f"; did you mean {close!r}?" if close else ""
        raise ValueError(f"unknown synthetic dataset {name!r}{hint}; valid names: {', '.join(SYNTHETIC_NAMES)}")
    return _SCENARIOS[name]


def synthetic_goals(name: str) -> np.ndarray:
    """True goal locations of a synthetic dataset.

    Returns
    -------
    np.ndarray
        ``(n_goals, 2)`` float64, sorted lexicographically (the order :func:`kmeans_goals` uses).
    """
    return np.array(_scenario(name).goals, dtype=np.float64)


def synthetic_n_goals(name: str) -> int:
    """Number of goals of a synthetic dataset."""
    return len(_scenario(name).goals)


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


def _start_points(goal: np.ndarray, away: np.ndarray, scenario: _Scenario, count: int, rng) -> np.ndarray:
    """``(count, 2)`` starts spread over a sector facing away from the other goals."""
    spread = np.deg2rad(scenario.start_spread_deg)
    angles = np.arctan2(away[1], away[0]) + np.linspace(-spread, spread, count)
    angles = angles + rng.uniform(-0.3, 0.3, count) * (2 * spread / max(count, 2))
    radii = rng.uniform(*scenario.start_radius, count)
    starts = goal + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.clip(starts, *_WORKSPACE)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _demo(start: np.ndarray, goal: np.ndarray, loop_radius: float, n_points: int, rng) -> np.ndarray:
    """One ``(n_points, 2)`` demonstration from ``start`` to (near) ``goal``."""
    end = goal + _END_JITTER * rng.uniform(0.0, 1.0) * _unit(rng.uniform(0.0, 2 * np.pi))
    chord = end - start
    length = np.linalg.norm(chord)
    along = chord / length
    across = np.array([-along[1], along[0]])

    n_waypoints = int(rng.integers(1, 4))
    # Stratified along the chord: closely spaced waypoints would make the interpolating spline ring.
    fractions = 0.15 + 0.7 * (np.arange(n_waypoints) + rng.uniform(0.25, 0.75, n_waypoints)) / n_waypoints
    # One common bend (an arc, like a relaxed hand stroke) plus a little independent scatter.
    bend = np.clip(rng.normal(0.0, 0.12), -0.25, 0.25) * np.sin(np.pi * fractions)
    lateral = (bend + rng.normal(0.0, 0.03, n_waypoints)) * length
    waypoints = start + fractions[:, None] * chord + lateral[:, None] * across
    knots = np.vstack([start, waypoints, end])
    tck, _ = splprep(list(knots.T), s=0.0, k=min(3, len(knots) - 1))

    # Ease-out timing: equal time steps, ever shorter path steps towards the goal.
    tau = np.linspace(0.0, 1.0, n_points)
    u = 1.0 - (1.0 - tau) ** _EASE_OUT_POWER
    path = np.stack(splev(u, tck), axis=1)

    # Smooth noise, zero at both ends so start and end stay exact.
    frequencies = rng.uniform(0.5, 2.0, (3, 2))
    phases = rng.uniform(0.0, 2 * np.pi, (3, 2))
    noise = _NOISE_AMPLITUDE * np.sin(2 * np.pi * frequencies[None] * u[:, None, None] + phases[None]).sum(1)
    path = path + np.sin(np.pi * u)[:, None] * noise

    if loop_radius > 0:
        # A cycloid-like excursion: one full turn while h goes 0 -> 1, no offset before or after.
        loop_start = rng.uniform(0.25, 0.35)
        h = _smoothstep((u - loop_start) / 0.4)
        radius = loop_radius * rng.uniform(0.85, 1.15)
        side = rng.choice([-1.0, 1.0])
        # Orient the loop along the path's own direction where the loop happens.
        tangent = np.array(splev(loop_start + 0.2, tck, der=1))
        forward = tangent / np.linalg.norm(tangent)
        normal = side * np.array([-forward[1], forward[0]])
        turn = 2 * np.pi * h[:, None]
        path = path + radius * (np.sin(turn) * forward + (1 - np.cos(turn)) * normal)
    return path


def make_synthetic(
    name: str, seed: int = 0, demos_per_goal: int = 4, n_points: int = 200
) -> list[np.ndarray]:
    """Generates a synthetic multi-goal dataset.

    Scenarios (:data:`SYNTHETIC_NAMES`): ``two_goals`` and ``three_goals`` (well separated goals),
    ``close_goals`` (two goals 12 units apart), ``overlapping_starts`` (three goals; the first demo of
    each goal after the first starts on a demo path of the previous goal), ``cyclic`` (two goals,
    every demo makes one loop before converging), ``five_goals`` and ``eight_goals`` (goals on a ring,
    demos coming from outside it). Demos of one goal start from different places.

    Parameters
    ----------
    name : str
        Scenario name.
    seed : int
        Non-negative seed; the same ``(name, seed, demos_per_goal, n_points)`` gives identical arrays.
    demos_per_goal : int
        Demonstrations per goal, at least 1.
    n_points : int
        Points per demonstration, at least 2.

    Returns
    -------
    list of np.ndarray
        ``n_goals * demos_per_goal`` arrays ``(n_points, 2)`` float64, grouped by goal in the order
        of :func:`synthetic_goals`; each ends within 0.3 units of its goal at (near) zero speed.
    """
    scenario = _scenario(name)
    name = canonical(name, SYNTHETIC_NAMES)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if demos_per_goal < 1:
        raise ValueError(f"demos_per_goal must be >= 1, got {demos_per_goal}")
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    # Mixing in the scenario index gives each scenario its own random stream for the same seed.
    rng = np.random.default_rng([int(seed), SYNTHETIC_NAMES.index(name)])
    goals = synthetic_goals(name)
    center = goals.mean(axis=0)
    demos: list[np.ndarray] = []
    for goal_index, goal in enumerate(goals):
        starts = _start_points(goal, goal - center, scenario, demos_per_goal, rng)
        if scenario.start_on_previous_path and goal_index > 0:
            previous_path = demos[(goal_index - 1) * demos_per_goal]
            starts[0] = previous_path[int(0.4 * (n_points - 1))]
        demos.extend(_demo(start, goal, scenario.loop_radius, n_points, rng) for start in starts)
    return demos
