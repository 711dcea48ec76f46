"""Are the goals stable equilibria of a learned task-space policy? A check that can fail.

A policy is a discrete map ``x_{t+1} = F(x_t)`` (one Euler step of the learned field). A goal ``g`` is
a stable equilibrium when

1. it is a fixed point, ``F(g) = g``, and
2. its linearisation contracts: every eigenvalue ``lambda`` of ``J_F(g) - I`` (the Jacobian of the
   per-step field ``F(x) - x``, i.e. the continuous field's Jacobian times the time step) has a
   negative real part, and the spectral radius of ``J_F(g)``, ``max |1 + lambda|``, is below 1.

The second condition of 2 is the exact one for the discrete map; the first is what the continuous field
needs. ``rho(J_F) < 1`` implies ``Re(lambda) < 0`` but not conversely (a step that overshoots, e.g.
``lambda = -3``, oscillates outwards), so both are reported and both are required.

A learned goal need not be an exact fixed point (unless the model anchors it), so condition 1 is checked
with a tolerance in data units on the distance from the goal to the fixed point *next to* it: damped
Newton iterations on ``F(x) - x`` from the goal (:func:`nearest_equilibrium`, each step at most
``NEWTON_STEP`` in normalised units, so a nearly singular Jacobian cannot throw the estimate across the
workspace). ``offset`` is that distance, infinite when the iterations find no fixed point (a drift, a
diverged map). The eigenvalues are those of the Jacobian *at that fixed point* (at the goal when none is
found): the stability of the equilibrium the field really has beside the goal. The raw residual
``|F(g) - g|`` (a per-step displacement, so it scales with the gains and time step) is reported as well.

Jacobians are taken in normalised coordinates ``[-1, 1]^dim``, exactly at the goal with ``jax.jacfwd``
(``radius=0``) or as central differences over ``+-radius`` (the linearisation at that scale). The
eigenvalues do not depend on the coordinates: the per-axis affine normalisation is a similarity
transform ``J_data = D J_norm D^{-1}``, so they are scale-free and the same in data units. Residuals and
offsets are converted to data units with the normalisation's per-axis half-widths ``scale``.

Why a radius: a field may be regularised into a degenerate equilibrium in a tiny ball around the goal.
StableNODE's Lyapunov correction ``-grad V L / (|grad V|^2 + delta)`` with ``V ~ |x - g|^2`` vanishes to
third order inside ``|x - g| ~ sqrt(delta)``, so its exact Jacobian there is ``I`` (eigenvalues 0, not
hyperbolic) although it contracts at ``-alpha / 2`` per step from ``1e-4`` outwards. The evaluation
report (:func:`mamp_jax.evaluate.evaluate`) uses ``radius=GOAL_RADIUS = 1e-3``; for smooth fields that is the exact
Jacobian up to ``O(radius^2)`` and float32 rounding (about ``1e-5``).

:func:`goal_linearization` is pure JAX (jit/vmap it with the rest of an evaluation, on any device);
:func:`classify` does the eigenvalues on the host with numpy (``jnp.linalg.eig`` is CPU-only) for any
leading run axes; :func:`goal_stability` is both in one call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["GoalLinearization", "GoalStability", "classify", "goal_linearization", "goal_stability",
           "nearest_equilibrium"]

NEWTON_STEPS = 40
NEWTON_STEP = 0.05
"""The longest step of :func:`nearest_equilibrium`, normalised units (the box is ``[-1, 1]``)."""
CONVERGED = 1e-5
"""``|F(x) - x|`` (normalised units per step) below which a Newton iterate is a fixed point."""


class GoalLinearization(NamedTuple):
    """The map's value and Jacobian at each goal (device arrays; any leading run axes in front).

    Attributes:
        residual: ``(..., n_goals)`` ``|F(g) - g|``, data units (per step).
        offset: ``(..., n_goals)`` distance from the goal to the fixed point found next to it
            (:func:`nearest_equilibrium`), data units; ``inf`` where none is found.
        jacobian: ``(..., n_goals, dim, dim)`` ``J_F`` at that fixed point (at the goal where none is found),
            normalised units.
        near_equilibrium: ``(..., n_goals)`` ``offset <= tolerance`` (False for NaN).
        equilibrium: ``(..., n_goals, dim)`` the fixed point found, normalised units (the last iterate where
            none is found).
    """

    residual: jax.Array
    offset: jax.Array
    jacobian: jax.Array
    near_equilibrium: jax.Array
    equilibrium: jax.Array | None = None


class GoalStability(NamedTuple):
    """The verdict per goal (numpy arrays; any leading run axes in front).

    Attributes:
        residual, offset, near_equilibrium: as in :class:`GoalLinearization`.
        eigenvalues: ``(..., n_goals, dim)`` complex eigenvalues of ``J_F(g) - I``, sorted by real part
            (largest first).
        max_real: ``(..., n_goals)`` largest real part of those (negative expected).
        spectral_radius: ``(..., n_goals)`` spectral radius of ``J_F(g)`` (below 1 expected).
        stable: ``(..., n_goals)`` ``near_equilibrium and max_real < 0 and spectral_radius < 1``.
    """

    residual: np.ndarray
    offset: np.ndarray
    eigenvalues: np.ndarray
    max_real: np.ndarray
    spectral_radius: np.ndarray
    near_equilibrium: np.ndarray
    stable: np.ndarray


def goal_linearization(step: Callable, goals, *, scale=1.0, tolerance: float = np.inf,
                       radius: float = 0.0) -> GoalLinearization:
    """Linearises the map ``step`` ``(dim,) -> (dim,)`` at each of ``goals`` ``(n_goals, dim)``.

    ``goals`` are in the map's own (normalised) coordinates; ``scale`` ``(dim,)`` converts a displacement in
    them to data units (``(x_max - x_min) / 2`` for the box normalisation), ``tolerance`` is in data units.
    ``radius``: 0 for the exact Jacobian (``jax.jacfwd``), else the half-step of central differences in the
    map's coordinates.
    """
    goals = jnp.asarray(goals)
    dim = goals.shape[-1]
    scale = jnp.broadcast_to(jnp.asarray(scale, goals.dtype), (dim,))

    def jacobian_at(goal):
        if not radius:
            return jax.jacfwd(step)(goal)
        probes = radius * jnp.eye(dim, dtype=goal.dtype)
        ahead, behind = jax.vmap(step)(goal + probes), jax.vmap(step)(goal - probes)
        return ((ahead - behind) / (2.0 * radius)).T  # column i: the derivative along axis i

    def one(goal):
        displacement = step(goal) - goal
        point, found = nearest_equilibrium(step, goal, jacobian_at)
        offset = jnp.where(found, jnp.linalg.norm((point - goal) * scale), jnp.inf)
        jacobian = jacobian_at(jnp.where(found, point, goal))
        return jnp.linalg.norm(displacement * scale), offset, jacobian, point

    residual, offset, jacobian, point = jax.vmap(one)(goals)
    return GoalLinearization(residual, offset, jacobian, offset <= tolerance, point)


def nearest_equilibrium(step: Callable, start, jacobian_at: Callable | None = None):
    """``(point, found)``: the fixed point of ``step`` that damped Newton iterations on ``step(x) - x`` reach
    from ``start`` ``(dim,)`` in :data:`NEWTON_STEPS` steps of at most :data:`NEWTON_STEP` (normalised units),
    and whether it is one (``|step(x) - x| <= CONVERGED``). ``jacobian_at(x)``: the Jacobian of ``step``
    (default ``jax.jacfwd``)."""
    jacobian_at = jax.jacfwd(step) if jacobian_at is None else jacobian_at
    eye = jnp.eye(start.shape[-1], dtype=start.dtype)

    def newton(x, _):
        dx = -jnp.linalg.solve(jacobian_at(x) - eye, step(x) - x)
        length = jnp.linalg.norm(dx)
        ok = jnp.isfinite(length)  # a singular Jacobian: stay where it is
        dx = jnp.where(ok, dx * jnp.minimum(1.0, NEWTON_STEP / jnp.maximum(length, 1e-30)), 0.0)
        return x + dx, None

    point, _ = jax.lax.scan(newton, start, None, NEWTON_STEPS)
    return point, jnp.linalg.norm(step(point) - point) <= CONVERGED


def classify(linearization: GoalLinearization) -> GoalStability:
    """Eigenvalues (host, numpy) and the verdict for a :class:`GoalLinearization` with any leading axes."""
    lin = jax.device_get(linearization)
    jacobian = np.asarray(lin.jacobian, np.float64)
    dim = jacobian.shape[-1]
    finite = np.all(np.isfinite(jacobian), axis=(-2, -1))
    # numpy raises on NaN/inf entries (a diverged model): those goals get NaN eigenvalues, hence unstable.
    eigenvalues = np.linalg.eigvals(np.where(finite[..., None, None], jacobian, 0.0) - np.eye(dim))
    eigenvalues = np.where(finite[..., None], eigenvalues, np.nan + 0j)
    order = np.argsort(-eigenvalues.real, axis=-1)
    eigenvalues = np.take_along_axis(eigenvalues, order, axis=-1)
    max_real = eigenvalues.real[..., 0]
    spectral_radius = np.max(np.abs(1.0 + eigenvalues), axis=-1)
    near = np.asarray(lin.near_equilibrium, bool)
    stable = near & (max_real < 0) & (spectral_radius < 1)
    return GoalStability(np.asarray(lin.residual, np.float64), np.asarray(lin.offset, np.float64), eigenvalues,
                         max_real, spectral_radius, near, stable)


def goal_stability(step: Callable, goals, *, scale=1.0, tolerance: float = np.inf,
                   radius: float = 0.0) -> GoalStability:
    """:func:`goal_linearization` (jitted) followed by :func:`classify`."""
    lin = jax.jit(lambda g: goal_linearization(step, g, scale=scale, tolerance=tolerance, radius=radius))(
        jnp.asarray(goals))
    return classify(lin)
