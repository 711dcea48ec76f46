"""Evaluation of continuous-case models (a closed curve of goals): grid, coverage, Chamfer, drift, orientation.

Data units throughout (pixels for image contours). Parameters may carry leading run axes (seeds): the
evaluation is vmapped over them and compiled once per model and settings.

A contour is held when a state that reaches it stops there: the grid's ends then spread over the whole
curve (coverage), stay where they are once there (the Chamfer distance is the same at any later step), and
a state placed on the contour does not slide along it (tangential drift).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import polyline
from ..data.types import denormalize
from ..losses import latent_angle, wrapped_angle_error
from ..metrics.contour import arc_entropy, largest_gap, nearest_distances
from ..metrics.grid import GridResult, end_states, grid_points, map_batched
from ..model import Model, Params, goals_data_units
from ..rollout import final_state

CONVERGE_CHUNK = 100  # steps between two convergence checks of a grid end
# How far above 1 the step map's spectral radius must be for a stopped end to count as repelled: well above the
# float32 Jacobian's rounding (about 1e-6), well below the weakest saddles seen on trained fields (1e-3).
UNSTABLE_MARGIN = 1e-4


class ContourSettings(NamedTuple):
    """What a contour evaluation measures (hashable: one compiled program per settings).

    Attributes:
        grid: starts per axis of the uniform grid over the workspace.
        grid_steps: Euler steps of the grid rollout (the spurious share and the Chamfer distance there).
        threshold: a grid end farther than this from the contour is spurious (data units).
        coverage_fraction: a contour sample is covered when an end lies within this fraction of the size.
        hold_steps: steps of the rollout from states placed on the contour (how far they drift).
        converge_steps: the most steps, in all, the grid is rolled out until each end moves less than
            ``threshold / 1000`` per step (0: no rollout past ``grid_steps``).
        grid_batch: starts rolled out at once (``None``: the whole grid).
        converge_batch: ends rolled on together until the slowest of them stops (``None``: the whole grid):
            smaller batches let those without a slow end stop early, larger ones keep an accelerator busy.
    """

    grid: int
    grid_steps: int
    threshold: float
    coverage_fraction: float
    hold_steps: int
    converge_steps: int
    grid_batch: int | None
    converge_batch: int | None


class ContourEvaluation(NamedTuple):
    """Per-run results (run axes in front).

    Attributes:
        grid: the grid starts and ends after ``grid_steps`` (data units); ``goal_distance`` is each end's
            distance to the contour's polyline, ``nearest_goal`` the contour sample nearest to where it lands
            on it, ``spurious`` marks ends farther than the threshold from the polyline.
        chamfer: the thesis' Chamfer distance between the contour's samples and the grid ends as point sets
            (squared data units).
        chamfer_mean: the Chamfer distance with plain distances, the ends' half to the polyline (data units),
            as ``chamfer_converged``.
        size: the contour's bounding-box diagonal (data units), to express distances as a fraction.
        orientation_error: ``(n_points,)`` wrapped angle between ``atan2(psi(x)[1], psi(x)[0])`` and the
            assigned ``theta`` per contour point (radians).
        latent_radius: ``(n_points,)`` ``|psi(x)[:2]|`` per contour point (1 when the norm loss holds).
        converged_ends: ``(n_grid,)`` the grid ends rolled on until they stop (data units).
        converged_steps: ``(n_grid,)`` the steps each end took to stop (``converge_steps`` if it did not).
        converged_moving: ``(n_grid,)`` ends still moving more than ``threshold / 1000`` per step when the
            rollout stopped at ``converge_steps``.
        converged_spurious: ``(n_grid,)`` converged ends farther than the threshold from the contour.
        converged_unstable: ``(n_grid,)`` of those, the ends that stopped (not still moving) where the step
            map repels along some direction (spectral radius of its Jacobian above ``1 + UNSTABLE_MARGIN``): a
            saddle or a source, which starts on its stable manifold approach and leave only slowly, not a
            spurious attractor.
        chamfer_converged: the plain Chamfer distance at convergence (data units).
        covered_distance: ``(n_points,)`` distance from each contour sample to the nearest converged end
            that is not spurious (data units).
        coverage_radius: how near an end must be to cover a sample (``coverage_fraction`` times the size).
        arc_fraction: ``(n_grid,)`` where each converged end sits along the contour, as a fraction of its
            length from the first sample (NaN for spurious ends).
        approach_speed: mean per-step displacement of the grid starts (data units per step).
        tangential_speed: ``(n_points,)`` the step's component along the contour at the middle of each
            segment (absolute, data units per step).
        hold_distance: ``(n_points,)`` how far a state placed at the middle of each segment is after
            ``hold_steps`` steps (data units).
        normal_rate: ``(n_points,)`` ``n . (dv/dn)`` of the per-step displacement at each contour sample,
            ``n`` its unit normal: ``1 + normal_rate`` is the step map's factor across the contour, which
            attracts from both sides when it lies in ``(-1, 1)``.
    """

    grid: GridResult
    chamfer: jnp.ndarray
    chamfer_mean: jnp.ndarray
    size: jnp.ndarray
    orientation_error: jnp.ndarray
    latent_radius: jnp.ndarray
    converged_ends: jnp.ndarray
    converged_steps: jnp.ndarray
    converged_moving: jnp.ndarray
    converged_spurious: jnp.ndarray
    converged_unstable: jnp.ndarray
    chamfer_converged: jnp.ndarray
    covered_distance: jnp.ndarray
    coverage_radius: jnp.ndarray
    arc_fraction: jnp.ndarray
    approach_speed: jnp.ndarray
    tangential_speed: jnp.ndarray
    hold_distance: jnp.ndarray
    normal_rate: jnp.ndarray


def _converge(step, to_data, end, settings: ContourSettings):
    """One grid end after ``grid_steps``, rolled on in chunks until it moves less than ``threshold / 1000``
    in a step (at most ``converge_steps`` in all): where it stops, after how many steps, and whether it was
    still moving then."""
    tolerance = settings.threshold / 1000.0

    def moving(x):  # NaN (diverged) compares False: a diverged state stops the loop
        return jnp.linalg.norm(to_data(step(x)) - to_data(x)) > tolerance

    def go_on(carry):
        steps, x = carry
        return (steps < settings.converge_steps) & moving(x)

    def chunk(carry):
        steps, x = carry
        n = jnp.minimum(CONVERGE_CHUNK, settings.converge_steps - steps)  # never past converge_steps
        return steps + n, jax.lax.fori_loop(0, n, lambda _, z: step(z), x)

    steps, converged = jax.lax.while_loop(go_on, chunk, (jnp.asarray(settings.grid_steps), end))
    return converged, steps, moving(converged)


def _spectral_radius(step, states, batch: int | None):
    """``(n,)`` the largest eigenvalue magnitude of the step map's 2 x 2 Jacobian at each state."""

    def radius(z):
        jac = jax.jacfwd(step)(z)
        half_trace, det = 0.5 * (jac[0, 0] + jac[1, 1]), jnp.linalg.det(jac)
        disc = half_trace**2 - det
        real = jnp.abs(half_trace) + jnp.sqrt(jnp.maximum(disc, 0.0))
        return jnp.where(disc >= 0.0, real, jnp.sqrt(jnp.maximum(det, 0.0)))  # complex pair: |lambda|^2 = det

    return map_batched(radius, states, batch or 4096)


def _onto(points, contour) -> polyline.Projection:
    # In batches, like the nearest-point searches: memory is batch x n_points, never the whole grid x n_points.
    return map_batched(lambda x: polyline.project(x, contour), points, 4096)


def _nearest_vertex(on: polyline.Projection, n_points: int):
    return jnp.mod(on.segment + (on.fraction > 0.5), n_points)


def evaluate_contour_one(model: Model, params: Params, theta, settings: ContourSettings) -> ContourEvaluation:
    s = params.stats
    to_data = lambda z: denormalize(z, s.x_min, s.x_max)
    contour = goals_data_units(s)  # (n_points, 2): the goals are the contour
    n_points = contour.shape[0]
    size = jnp.linalg.norm(jnp.max(contour, axis=0) - jnp.min(contour, axis=0))
    step = model.stepper(params)
    starts = grid_points(settings.grid, model.dim)
    ends = end_states(step, starts, settings.grid_steps, settings.grid_batch)
    converged, steps, moving = map_batched(lambda e: _converge(step, to_data, e, settings), ends,
                                           settings.converge_batch)
    # The step's Jacobian has the same eigenvalues in normalised and in data units (a diagonal rescaling).
    repelling = _spectral_radius(step, converged, settings.grid_batch) > 1.0 + UNSTABLE_MARGIN
    ends, converged = to_data(ends), to_data(converged)

    # The thesis' Chamfer distance is between point sets: the ends and the contour's samples.
    sample_distance = nearest_distances(ends, contour, batch=4096)
    coverage = nearest_distances(contour, ends)
    chamfer = jnp.mean(coverage**2) + jnp.mean(sample_distance**2)  # = metrics.contour.chamfer_squared
    # Everything else measures the ends' distance to the curve itself (the polyline through the samples), at
    # grid_steps as at convergence: to the nearest sample an end on the curve can still be half a sample
    # spacing away (0.0014 of the star's size), which would make a held contour look unconverged.
    at_steps = _onto(ends, contour)
    result = GridResult(to_data(starts), ends, _nearest_vertex(at_steps, n_points), at_steps.distance,
                        ~(at_steps.distance <= settings.threshold))
    chamfer_plain = 0.5 * (jnp.mean(coverage) + jnp.mean(at_steps.distance))

    on = _onto(converged, contour)
    converged_spurious = ~(on.distance <= settings.threshold)
    converged_unstable = converged_spurious & ~moving & repelling
    # Spurious ends cover nothing: moved out of reach before the contour -> ends search.
    reaching = jnp.where(converged_spurious[:, None], jnp.inf, converged)
    covered = nearest_distances(contour, reaching)
    chamfer_converged = 0.5 * (jnp.mean(nearest_distances(contour, converged)) + jnp.mean(on.distance))
    arc = jnp.where(converged_spurious, jnp.nan, on.arc_position(n_points) / n_points)

    velocity = lambda x: model.velocity(params, x)  # data units per step
    approach = jnp.mean(jnp.linalg.norm(velocity(to_data(starts)), axis=-1))
    middles = polyline.segment_midpoints(contour)
    tangential = jnp.abs(jnp.sum(velocity(middles) * polyline.segment_directions(contour), axis=-1))
    middles_normalized = polyline.segment_midpoints(s.goals)
    held = to_data(final_state(step, middles_normalized, settings.hold_steps))
    hold_distance = jnp.linalg.norm(held - middles, axis=-1)
    tangent = polyline.tangents(contour)
    normal = jnp.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
    _, dv = jax.jvp(velocity, (contour,), (normal,))
    normal_rate = jnp.sum(dv * normal, axis=-1)

    y = model.encode_normalized(params, s.goals)
    return ContourEvaluation(result, chamfer, chamfer_plain, size, wrapped_angle_error(latent_angle(y), theta),
                             jnp.linalg.norm(y[..., :2], axis=-1), converged, steps, moving, converged_spurious,
                             converged_unstable, chamfer_converged, covered, settings.coverage_fraction * size, arc,
                             approach, tangential, hold_distance, normal_rate)


def evaluate_contour(model: Model, params: Params, theta, *, grid: int, grid_steps: int, threshold: float,
                     grid_batch: int | None = None, run_axes: int = 1, coverage_fraction: float | None = None,
                     hold_steps: int | None = None, converge_steps: int | None = None,
                     converge_batch: int | None = None) -> ContourEvaluation:
    """:func:`evaluate_contour_one` vmapped over ``run_axes`` leading axes of ``params``; ``theta``
    ``(n_points,)`` is the orientation assigned to the contour points (``params.stats.goals``). The coverage,
    hold and convergence settings default to the model's config (:class:`~mamp_jax.config_run.EvalConfig`)."""
    config = model.config
    settings = ContourSettings(
        grid, grid_steps, float(threshold),
        float(config.coverage_fraction if coverage_fraction is None else coverage_fraction),
        int(config.hold_steps if hold_steps is None else hold_steps),
        int(config.converge_steps if converge_steps is None else converge_steps), grid_batch,
        int(config.converge_batch if converge_batch is None else converge_batch))
    # Full float32 products: a GPU's default TF32 rounding (about 1e-3 relative) of the decoded velocities
    # jitters states on an anchored contour by more than the still-moving tolerance at every step.
    with jax.default_matmul_precision("float32"):
        return _compiled(model, settings, run_axes)(params, jnp.asarray(theta, jnp.float32))


@functools.lru_cache(maxsize=16)
def _compiled(model, settings: ContourSettings, run_axes):
    fn = lambda p, t: evaluate_contour_one(model, p, t, settings)
    for _ in range(run_axes):
        fn = jax.vmap(fn, in_axes=(0, None))
    return jax.jit(fn)


def summarize_contour(ev: ContourEvaluation, arc_bins: int = 50) -> dict:
    """JSON-ready metrics (mean/std/per_seed over runs).

    At ``grid_steps``: ``spurious_pct`` (grid ends farther than the threshold from the contour),
    ``goal_distance`` (mean distance of the ends to the contour's polyline), ``chamfer`` (squared data
    units, the thesis' definition on point sets), ``chamfer_mean`` (data units) and ``chamfer_fraction``
    (``chamfer_mean`` over the contour's size). At convergence (each end rolled on until it stops):
    ``chamfer_converged_fraction``, ``converged_spurious_pct``, ``still_moving_pct`` (ends that had not
    stopped at ``converge_steps``), ``converged_unstable_pct`` (spurious ends stopped at a saddle or source
    rather than an attractor; ``converged_spurious_pct - still_moving_pct - converged_unstable_pct`` are
    trapped),
    ``converged_steps`` (the most any end took), ``coverage_pct`` (the share of the contour's samples,
    uniform in arc length, within the coverage radius of some end: ``coverage_fraction`` of the size),
    ``largest_gap`` (the longest arc no end covers, a fraction of the length) and ``arc_entropy`` (how
    evenly the ends spread along the contour, 1 even, :func:`~mamp_jax.metrics.contour.arc_entropy`). On the
    contour: ``tangential_drift`` and
    ``tangential_drift_max`` (the step's speed along the contour, mean and largest over its segments, over
    the grid starts' mean speed), ``hold_max_fraction`` (the farthest a state placed on the contour gets in
    ``hold_steps``, over the size), ``attracting_pct`` (the contour samples where the step map contracts
    across the contour) and ``normal_rate_max`` (the weakest such contraction, ``n . dv/dn``; below 0
    attracts). ``orientation_error``: mean wrapped angle error per contour point (radians) and
    ``orientation_error_sum`` its sum over the contour points (the thesis' Table 2 convention, which depends
    on the number of points); ``latent_radius``: mean ``|psi(x)[:2]|`` on the contour.
    """
    from ..evaluate import _mean_std

    size = np.asarray(ev.size)
    covered = np.asarray(ev.covered_distance) <= np.asarray(ev.coverage_radius)[..., None]
    arc = np.asarray(ev.arc_fraction)
    runs = covered.reshape(-1, covered.shape[-1])
    arcs = arc.reshape(-1, arc.shape[-1])
    lead = covered.shape[:-1]
    rate = np.asarray(ev.normal_rate)
    approach = np.asarray(ev.approach_speed)[..., None]
    per_run = {
        "spurious_pct": np.asarray(ev.grid.spurious_pct),
        "goal_distance": np.asarray(ev.grid.mean_goal_distance),
        "chamfer": np.asarray(ev.chamfer),
        "chamfer_mean": np.asarray(ev.chamfer_mean),
        "chamfer_fraction": np.asarray(ev.chamfer_mean) / size,
        "chamfer_converged_fraction": np.asarray(ev.chamfer_converged) / size,
        "converged_spurious_pct": 100.0 * np.asarray(ev.converged_spurious).mean(axis=-1),
        "still_moving_pct": 100.0 * np.asarray(ev.converged_moving).mean(axis=-1),
        "converged_unstable_pct": 100.0 * np.asarray(ev.converged_unstable).mean(axis=-1),
        "converged_steps": np.asarray(ev.converged_steps).max(axis=-1),
        "coverage_pct": 100.0 * covered.mean(axis=-1),
        "largest_gap": np.array([largest_gap(r) for r in runs]).reshape(lead),
        "arc_entropy": np.array([arc_entropy(a, arc_bins) for a in arcs]).reshape(lead),
        "tangential_drift": (np.asarray(ev.tangential_speed) / approach).mean(axis=-1),
        "tangential_drift_max": (np.asarray(ev.tangential_speed) / approach).max(axis=-1),
        "hold_max_fraction": np.asarray(ev.hold_distance).max(axis=-1) / size,
        "attracting_pct": 100.0 * ((rate < 0) & (rate > -2)).mean(axis=-1),
        "normal_rate_max": np.where(np.isfinite(rate), rate, np.inf).max(axis=-1),  # NaN counts as the worst
        "orientation_error": np.asarray(ev.orientation_error).mean(axis=-1),
        "orientation_error_sum": np.asarray(ev.orientation_error).sum(axis=-1),
        "latent_radius": np.asarray(ev.latent_radius).mean(axis=-1),
    }
    out = {k: _mean_std(v) for k, v in per_run.items()}
    out["contour_size"] = float(size.reshape(-1)[0])
    out["coverage_fraction"] = float((np.asarray(ev.coverage_radius) / size).reshape(-1)[0])
    return out

