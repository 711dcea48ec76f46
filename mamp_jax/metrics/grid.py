"""The spurious-attractor grid: many starts rolled out as one vectorised batch."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..rollout import final_state


class GridResult(NamedTuple):
    """Where a uniform grid of starts ends up.

    Attributes:
        starts: ``(n_points, dim)`` initial states.
        ends: ``(n_points, dim)`` states after the rollout.
        nearest_goal: ``(n_points,)`` index of the goal closest to each end state.
        goal_distance: ``(n_points,)`` distance from each end state to its nearest goal.
        spurious: ``(n_points,)`` True where that distance exceeds the threshold.
        still_moving: ``(n_points,)`` True where a spurious end state was still moving: one more step
            carries it farther than ``moving_tolerance`` (see :func:`classify_ends`). Such a start is
            late, not trapped: a longer rollout may yet bring it to a goal. ``None`` when not measured.
        at_edge: ``(n_points,)`` True where a spurious end that is not still moving lies on the edge of the
            workspace box: the field there points out of the box and the saturated step holds the state on
            the edge (a trap of the box, not an equilibrium of the field). ``None`` when no box was given.
        at_displaced_goal: ``(n_points,)`` True where a spurious end that is not still moving lies within the
            threshold of a goal's own equilibrium, found beside the goal but farther than the threshold from
            it: the start is in that goal's basin, and the goal is displaced (its distance is the goal
            report's ``offset``). ``None`` when no equilibria were given.
    """

    starts: jnp.ndarray
    ends: jnp.ndarray
    nearest_goal: jnp.ndarray
    goal_distance: jnp.ndarray
    spurious: jnp.ndarray
    still_moving: jnp.ndarray | None = None
    at_edge: jnp.ndarray | None = None
    at_displaced_goal: jnp.ndarray | None = None

    @property
    def spurious_pct(self):
        return 100.0 * jnp.mean(self.spurious, axis=-1)

    @property
    def still_moving_pct(self):
        """Percentage of all starts that are spurious but still moving (NaN when not measured)."""
        if self.still_moving is None:
            return jnp.full(self.spurious.shape[:-1], jnp.nan)
        return 100.0 * jnp.mean(self.still_moving, axis=-1)

    @property
    def at_edge_pct(self):
        """Percentage of all starts trapped on the workspace box's edge (NaN when not measured)."""
        if self.at_edge is None:
            return jnp.full(self.spurious.shape[:-1], jnp.nan)
        return 100.0 * jnp.mean(self.at_edge, axis=-1)

    @property
    def at_displaced_goal_pct(self):
        """Percentage of all starts trapped at a displaced goal's equilibrium (NaN when not measured)."""
        if self.at_displaced_goal is None:
            return jnp.full(self.spurious.shape[:-1], jnp.nan)
        return 100.0 * jnp.mean(self.at_displaced_goal, axis=-1)

    @property
    def mean_goal_distance(self):
        return jnp.mean(self.goal_distance, axis=-1)

    def basin_pct(self, n_goals: int):
        """``(..., n_goals)`` percentage of all starts ending within the threshold of each goal.

        The spurious percentage says whether starts end *at some goal*; this says whether every goal is
        reached at all: a goal that the field flows past (to a neighbouring goal) has a basin near 0 % while
        nothing is spurious.
        """
        at_goal = jax.nn.one_hot(self.nearest_goal, n_goals, dtype=jnp.float32) * ~self.spurious[..., None]
        return 100.0 * jnp.mean(at_goal, axis=-2)


def grid_points(n_per_axis: int, dim: int, low=-1.0, high=1.0):
    """``(n_per_axis ** dim, dim)`` points of a uniform grid over the box ``[low, high]^dim``."""
    low = jnp.broadcast_to(jnp.asarray(low, jnp.float32), (dim,))
    high = jnp.broadcast_to(jnp.asarray(high, jnp.float32), (dim,))
    axes = [jnp.linspace(low[i], high[i], n_per_axis) for i in range(dim)]
    mesh = jnp.meshgrid(*axes, indexing="ij")
    return jnp.stack([m.reshape(-1) for m in mesh], axis=-1)


def end_states(step: Callable, starts, n_steps: int, batch_size: int | None = None):
    """``(n_points, dim)`` states after ``n_steps`` of ``step`` from each start.

    The whole grid is one program: ``lax.map`` runs vmapped batches of ``batch_size`` starts, so the
    memory is bounded by the batch, never by a Python loop.
    """
    return map_batched(lambda x: final_state(step, x, n_steps), starts, batch_size)


def end_and_next_states(step: Callable, starts, n_steps: int, batch_size: int | None = None):
    """``(ends, next_ends)``, each ``(n_points, dim)``: the states after ``n_steps`` and after one step more,
    computed in the same ``lax.map`` batches as :func:`end_states` (the extra step never runs on the whole
    grid at once, so memory stays bounded by the batch)."""

    def one(x):
        end = final_state(step, x, n_steps)
        return end, step(end)

    return map_batched(one, starts, batch_size)


def map_batched(fn: Callable, starts, batch_size: int | None):
    """``fn`` of one row vmapped over the leading axis of ``starts``, ``batch_size`` rows at a time (``lax.map``
    of vmapped batches; ``None`` or a batch at least as large: one vmap)."""
    if batch_size is None or batch_size >= starts.shape[0]:
        return jax.vmap(fn)(starts)
    return jax.lax.map(fn, starts, batch_size=batch_size)


EDGE_TOLERANCE = 1e-4
"""How near the box's edge (a fraction of its width per axis) an end counts as on it: the saturated step
puts a state pushed out of the box on the edge up to float rounding."""


def classify_ends(starts, ends, goals, threshold: float, next_ends=None,
                  moving_tolerance: float | None = None, box=None, equilibria=None) -> GridResult:
    """Distances of ``ends`` to the nearest of ``goals`` ``(n_goals, dim)``, same units as ``threshold``.

    With ``next_ends`` (the states one step after ``ends``), each spurious end is also told apart as
    trapped (it moved at most ``moving_tolerance`` in that step: at or near an equilibrium away from the
    goals) or still moving. The default tolerance is ``threshold / 1000``: a state that slow needs more
    than a thousand further steps to cover the threshold.

    With ``box`` (``(low, high)``, each ``(dim,)``, the workspace the policy saturates to), the spurious ends
    that are not still moving and lie on its edge (within ``EDGE_TOLERANCE`` of its width) are marked
    ``at_edge``; an infinite bound (a coordinate the box does not hold) has no edge.

    With ``equilibria`` (``(n_goals, dim)``, each goal's fixed point found beside it, NaN where none was
    found), the spurious ends that are not still moving and lie within ``threshold`` of one are marked
    ``at_displaced_goal``: attributed to that goal (``nearest_goal``), and told apart from traps at no goal.
    """
    distances = jnp.linalg.norm(ends[:, None, :] - goals[None, :, :], axis=-1)
    nearest = jnp.argmin(distances, axis=-1)
    goal_distance = jnp.min(distances, axis=-1)
    # A state that diverged (inf/NaN) is spurious too: test 'not within the threshold'.
    spurious = ~(goal_distance <= threshold)
    still_moving = None
    if next_ends is not None:
        tolerance = threshold / 1000.0 if moving_tolerance is None else moving_tolerance
        # NaN speed (diverged) compares False: a diverged start is never 'still moving'.
        still_moving = spurious & (jnp.linalg.norm(next_ends - ends, axis=-1) > tolerance)
    at_edge = None
    if box is not None:
        low, high = (jnp.asarray(b, ends.dtype) for b in box)
        width = high - low
        margin = jnp.where(jnp.isfinite(width), EDGE_TOLERANCE * width, 0.0)  # infinite bounds: no edge
        # On the boundary from either side: an end far outside the box (a model without saturation) is not.
        on_edge = jnp.any((jnp.abs(ends - low) <= margin) | (jnp.abs(ends - high) <= margin), axis=-1)
        at_edge = spurious & on_edge if still_moving is None else spurious & ~still_moving & on_edge
    at_displaced = None
    if equilibria is not None:
        to_equilibria = jnp.linalg.norm(ends[:, None, :] - jnp.asarray(equilibria, ends.dtype)[None], axis=-1)
        to_equilibria = jnp.where(jnp.isnan(to_equilibria), jnp.inf, to_equilibria)  # NaN: no equilibrium
        near = jnp.min(to_equilibria, axis=-1) <= threshold
        at_displaced = spurious & near if still_moving is None else spurious & ~still_moving & near
        # A start trapped at a goal's displaced equilibrium is in that goal's basin.
        nearest = jnp.where(at_displaced, jnp.argmin(to_equilibria, axis=-1), nearest)
    return GridResult(starts, ends, nearest, goal_distance, spurious, still_moving, at_edge, at_displaced)
