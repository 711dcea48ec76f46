"""The continuous case (the thesis' section 3.2): a whole closed curve of goals, e.g. an object's contour.

The encoder maps the contour onto the latent unit circle of the first two components (contrastive
norm, eq. 13), each contour point to its own angle (orientation mapping), and the latent field
(:func:`mamp_jax.dynamics.circle`) makes the circle attracting with no angular drift. CONDOR's
stability loss, from random workspace starts, ties the task-space policy to that latent system, so
every start ends on the contour. Demonstrations ending on the curve can be imitated as well.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import losses, nn
from ..config import Config
from ..data.types import Contour, Dataset, denormalize, normalize
from ..model import Params, make_model
from ..rollout import rollout
from .condor import Method, sample_windows


class ContinuousData(NamedTuple):
    """Training data of the continuous case (a pytree of arrays, normalised units).

    Attributes:
        goals: ``(n_points, 2)`` the ordered contour: every point is a goal.
        theta: ``(n_points,)`` the orientation assigned to each contour point.
        negatives: ``(n_negatives, 2)`` hard negatives near the contour.
        negative_ring: ``(n_negatives,)`` +k for the k-th outer ring, -k for the k-th inner ring.
        x_min, x_max: ``(2,)`` workspace bounds in data units.
        vel_min, vel_max: ``(2,)`` the decoder's output range per step (``-/+ config.contour_speed``).
        demos: optional :class:`~mamp_jax.data.Dataset` of demonstrations ending on the curve (same
            workspace), for the imitation term; ``None`` without.
    """

    goals: jnp.ndarray
    theta: jnp.ndarray
    negatives: jnp.ndarray
    negative_ring: jnp.ndarray
    x_min: jnp.ndarray
    x_max: jnp.ndarray
    vel_min: jnp.ndarray
    vel_max: jnp.ndarray
    demos: Dataset | None = None

    @property
    def dim(self) -> int:
        return self.goals.shape[-1]


def continuous_data(contour: Contour, config: Config, demos: Dataset | None = None) -> ContinuousData:
    """:class:`ContinuousData` of a :class:`~mamp_jax.data.Contour` (and optional demonstrations)."""
    points = np.asarray(contour.points, np.float32)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 8:
        raise ValueError(f"contour: points must be (n_points >= 8, 2), got {points.shape}")
    if demos is not None and demos.dim != 2:
        raise ValueError(f"demos for a contour must be 2-D, got dim {demos.dim}")
    speed = np.full(2, config.contour_speed, np.float32)
    low, high = -speed, speed
    if demos is not None:  # the decoder must also reach the demonstrations' speeds
        low = np.minimum(low, np.asarray(demos.vel_min, np.float32))
        high = np.maximum(high, np.asarray(demos.vel_max, np.float32))
        demos = jax.tree.map(jnp.asarray, demos)
    return ContinuousData(jnp.asarray(points), jnp.asarray(contour.theta, jnp.float32),
                          jnp.asarray(contour.negatives, jnp.float32), jnp.asarray(contour.negative_ring, jnp.int32),
                          jnp.asarray(contour.x_min, jnp.float32),
                          jnp.asarray(contour.x_max, jnp.float32), jnp.asarray(low), jnp.asarray(high), demos)


def _fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the circle through ``points`` ``(n, 2)``: the midpoint circle for two, the
    algebraic least-squares (Kasa) fit for three or more (exact through three points)."""
    if len(points) == 2:
        return points.mean(axis=0), float(np.linalg.norm(points[1] - points[0]) / 2)
    A = np.c_[2 * points, np.ones(len(points))]
    b = np.sum(points**2, axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = np.array([cx, cy])
    return centre, float(np.sqrt(max(c + centre @ centre, 0.0)))


def _renormalize(z, old_lo, old_hi, lo, hi):
    """Normalised states of the box ``[old_lo, old_hi]`` expressed in the box ``[lo, hi]`` (data units)."""
    return normalize(denormalize(np.asarray(z), old_lo, old_hi), lo, hi)


def _rebox(data: Dataset, lo, hi) -> Dataset:
    """``data`` re-normalised to the box ``[lo, hi]`` (data units) instead of its own."""
    old_lo, old_hi = np.asarray(data.x_min), np.asarray(data.x_max)
    to_new = lambda z: _renormalize(z, old_lo, old_hi, lo, hi)
    scale = (old_hi - old_lo) / (hi - lo)  # displacements
    return data._replace(demos=to_new(data.demos), windows=to_new(data.windows), goals=to_new(data.goals),
                         x_min=np.asarray(lo, np.float32), x_max=np.asarray(hi, np.float32),
                         vel_min=np.asarray(data.vel_min) * scale, vel_max=np.asarray(data.vel_max) * scale)


def circle_through_goals(data: Dataset, config: Config, source: str = "demos") -> tuple[Contour, Dataset]:
    """The goal curve of demonstrations: the circle through their goals (thesis Fig. 31), as a
    :class:`~mamp_jax.data.Contour`, and the demonstrations re-normalised to the common workspace."""
    from ..data.shapes import contour_from_points

    goals = np.asarray(denormalize(data.goals, data.x_min, data.x_max), np.float64)
    if data.dim != 2:
        raise ValueError(f"{source}: the continuous case needs 2-D demonstrations, got dim {data.dim}")
    if len(goals) < 2:
        raise ValueError(f"{source}: a circle through the goals needs at least 2 goals (--goals N), got "
                         f"{len(goals)}")
    spread = np.linalg.svd(goals - goals.mean(axis=0), compute_uv=False)
    collinear = len(goals) > 2 and spread[-1] < 1e-3 * spread[0]
    centre, radius = _fit_circle(goals)
    if collinear or not radius > 0 or not np.isfinite(radius):
        raise ValueError(f"{source}: the {len(goals)} goals are collinear or equal; no circle passes through "
                         "them")
    t = np.linspace(0.0, 2.0 * np.pi, 4 * config.contour_points, endpoint=False)
    circle = centre + radius * np.stack([np.cos(t), np.sin(t)], axis=-1)
    contour = contour_from_points(circle, ordered=True, n_points=config.contour_points,
                                  margin=config.workspace_margin, name=f"{source} (circle through the goals)")
    lo = np.minimum(np.asarray(contour.x_min), np.asarray(data.x_min))
    hi = np.maximum(np.asarray(contour.x_max), np.asarray(data.x_max))
    c_lo, c_hi = np.asarray(contour.x_min), np.asarray(contour.x_max)
    moved = lambda z: _renormalize(z, c_lo, c_hi, lo, hi)
    contour = contour._replace(points=moved(contour.points).astype(np.float32),
                               negatives=moved(contour.negatives).astype(np.float32),
                               x_min=lo.astype(np.float32), x_max=hi.astype(np.float32))
    return contour, _rebox(data, lo, hi)


def make_continuous(config: Config, dim: int = 2, layers: nn.Layers | None = None) -> Method:
    """The continuous-case method: stability + contrastive norm + orientation (+ imitation) losses;
    ``layers``: how its networks compute (default float32)."""
    if dim != 2:
        raise ValueError(f"the continuous case is defined for 2-D contours, got dim {dim}")
    model = make_model(config, dim, layers)
    horizon = config.stability_window - 1
    batch = config.batch_size

    def loss(net, stats, key, data: ContinuousData, step=0):
        params = Params(net, stats)
        k_curve, k_negative, k_space, k_demo = jax.random.split(key, 4)
        on_curve = jax.random.randint(k_curve, (batch,), 0, data.goals.shape[0])
        curve, theta = data.goals[on_curve], data.theta[on_curve]
        x0 = jax.random.uniform(k_space, (batch, dim), minval=-1.0, maxval=1.0)
        # (horizon + 1, B, 2)
        states = rollout(lambda z: model.step_normalized(params, z), x0, horizon, unroll=model.unroll())
        points = [states.reshape(-1, dim), curve]
        ring = None
        if config.hard_negatives:
            picked = jax.random.randint(k_negative, (batch,), 0, data.negatives.shape[0])
            points.append(data.negatives[picked])
            ring = data.negative_ring[picked]
        y = model.encode_normalized(params, jnp.concatenate(points))  # one encoder pass for every set
        y_task = y[: (horizon + 1) * batch].reshape(horizon + 1, batch, -1)
        y_curve = y[(horizon + 1) * batch:(horizon + 2) * batch]
        # Negatives: hard ones near the curve and the random workspace starts.
        y_negative = jnp.concatenate([y[(horizon + 2) * batch:], y_task[0]])

        y_latent = rollout(lambda v: v + model.latent_field(params, v, y_curve), y_task[0], horizon,
                           unroll=model.unroll())
        stability = losses.stability(y_task, y_latent, config.stability_loss, config.margin,
                                     config.latent_step_margin)
        # The remaining components' equilibrium: 0, or the contour's mean latent goal ("circle_mean").
        rest = 0.0 if config.latent_dynamics == "circle" else jnp.mean(y_curve[:, 2:], axis=0)
        if config.norm_sides == "signed":
            outside = ~losses.inside_closed_curve(x0, data.goals)
            side = jnp.where(outside, 1.0, -1.0)
            if config.hard_negatives:
                side = jnp.concatenate([jnp.where(ring > 0, 1.0, -1.0), side])
            norm = losses.signed_norm(y_curve, y_negative, side, config.norm_margin, rest)
        else:
            norm = losses.contrastive_norm(y_curve, y_negative, config.norm_margin, rest)
        orientation = losses.orientation(y_curve, theta, config.orientation_loss, config.orientation_margin)
        total = config.stability_weight * stability + config.norm_weight * norm + \
            config.orientation_weight * orientation
        logs = {"stability": stability, "norm": norm, "orientation": orientation}
        if data.demos is not None and config.imitation_weight > 0:
            windows = sample_windows(k_demo, data.demos, batch)
            predicted = losses.imitation_rollout(lambda z: model.step_normalized(params, z), windows,
                                                 unroll=model.unroll(config.unroll))
            imitation = losses.window_mse(predicted, windows)
            total = total + config.imitation_weight * imitation
            logs["imitation"] = imitation
        return total, {"loss": total, **logs}

    return Method(model, loss)
