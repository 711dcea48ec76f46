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

A learned goal is rarely an exact fixed point, so condition 1 is checked with a tolerance in data units
on the distance to the fixed point *next to* the goal, estimated by one Newton step,
``offset = |(J_F(g) - I)^{-1} (F(g) - g)|`` (infinite when ``J_F(g) - I`` is singular). The raw
residual ``|F(g) - g|`` (a per-step displacement, so it scales with the gains and time step) is reported
as well.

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

__all__ = ["GoalLinearization", "GoalStability", "classify", "goal_linearization", "goal_stability"]


class GoalLinearization(NamedTuple):
    """The map's value and Jacobian at each goal (device arrays; any leading run axes in front).

    Attributes:
        residual: ``(..., n_goals)`` ``|F(g) - g|``, data units (per step).
        offset: ``(..., n_goals)`` distance from the goal to the Newton estimate of the nearby fixed point,
            data units; ``inf`` where ``J_F(g) - I`` is singular.
        jacobian: ``(..., n_goals, dim, dim)`` ``J_F(g)`` in normalised units.
        near_equilibrium: ``(..., n_goals)`` ``offset <= tolerance`` (False for NaN).
    """

    residual: jax.Array
    offset: jax.Array
    jacobian: jax.Array
    near_equilibrium: jax.Array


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
        jacobian = jacobian_at(goal)
        field_jacobian = jacobian - jnp.eye(dim, dtype=jacobian.dtype)
        newton = jnp.linalg.solve(field_jacobian, displacement)
        offset = jnp.linalg.norm(newton * scale)
        # An (almost) singular J - I has no isolated fixed point nearby: solve gives inf/NaN or a huge step.
        offset = jnp.where(jnp.isfinite(offset), offset, jnp.inf)
        return jnp.linalg.norm(displacement * scale), offset, jacobian

    residual, offset, jacobian = jax.vmap(one)(goals)
    return GoalLinearization(residual, offset, jacobian, offset <= tolerance)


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
