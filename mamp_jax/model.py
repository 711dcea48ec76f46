"""A model = encoder psi, decoder phi and a designed latent field, as pure functions of params.

States come in two units: *data units* (what the user recorded, e.g. mm) and *normalised units*
(the box ``[-1, 1]^dim`` the networks see). The public ``policy``/``velocity``/``encode`` take data
units; the ``*_normalized`` variants are what training uses.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import dynamics, manifolds, nn, polyline
from .config import Config
from .data.types import denormalize, normalize
from .rollout import PYTHON


class Stats(NamedTuple):
    """Fixed (non-trained) arrays a model needs, taken from the training data.

    Attributes:
        x_min, x_max: ``(dim,)`` workspace bounds in data units.
        vel_min, vel_max: ``(dim,)`` per-step displacement bounds in normalised units; the decoder's
            output in ``[-1, 1]`` is mapped affinely onto this range (CONDOR's convention).
        goals: ``(n_goals, dim)`` goals in normalised units.
    """

    x_min: jnp.ndarray
    x_max: jnp.ndarray
    vel_min: jnp.ndarray
    vel_max: jnp.ndarray
    goals: jnp.ndarray


class Params(NamedTuple):
    """Trainable network variables plus the fixed :class:`Stats`."""

    net: Any
    stats: Stats


class Model(NamedTuple):
    """Pure functions of a CONDOR-style model; build one with :func:`make_model`.

    Every function broadcasts over leading axes of ``x``/``y`` (``(..., dim)``/``(..., latent_dim)``).
    """

    init: Callable  # (key, stats) -> Params
    encode_normalized: Callable  # (params, z) -> y
    velocity_normalized: Callable  # (params, z, anchors=None) -> dz, one Euler step of the task system
    step_normalized: Callable  # (params, z, anchors=None) -> z_next, saturated to stay in the box
    step_with_latent: Callable  # (params, z, anchors=None) -> (psi(z), z_next): the latent state comes for free
    latent_field: Callable  # (params, y, latent_goals=None) -> ydot, the designed latent system
    latent_goals: Callable  # (params) -> (n_goals, latent_dim), psi of the goals
    # (params) -> (n_goals, dim) the velocities decoded at the goals that the anchored step subtracts, or None
    # (goal_equilibria="learned"). A rollout computes them once and passes them to every step (``anchors``);
    # a step called without them computes them itself.
    anchors: Callable
    encode: Callable  # (params, x) -> y, x in data units
    velocity: Callable  # (params, x) -> per-step displacement in data units
    policy: Callable  # (params, x) -> next state in data units
    config: Config
    dim: int
    layers: nn.Layers  # how the networks compute (float32 unless a trainer asks otherwise)

    def stepper(self, params) -> Callable:
        """``z -> z_next`` of ``params`` for a rollout: the anchors computed once, not at every step."""
        anchors = self.anchors(params)
        if anchors is None:
            return lambda z: self.step_normalized(params, z)
        return lambda z: self.step_normalized(params, z, anchors)

    def unroll(self, unroll: int | bool = 1) -> int | bool | str:
        """The ``unroll`` of a rollout of this model's step: ``"python"`` when its layers are tapped."""
        return PYTHON if self.layers.tape is not None else unroll


def config_layers(config: Config, dtype=None, output_dtype=None) -> nn.Layers:
    """The :class:`~mamp_jax.nn.Layers` of ``config``'s layer options (``align_layers``, ``fold_bias``,
    ``lean_norm_gelu="on"``) at ``dtype`` (``None``: float32 Flax modules, where those options do nothing)."""
    if dtype is None:
        return nn.FLOAT32
    return nn.Layers(dtype, output_dtype, config.align_layers, config.fold_bias, config.lean_norm_gelu == "on")


def make_model(config: Config, dim: int, layers: nn.Layers | None = None) -> Model:
    """Builds the model functions for ``dim``-dimensional states; ``layers``: how the networks compute
    (default: float32, :func:`config_layers`)."""
    layers = config_layers(config) if layers is None else layers
    curve = config.latent_dynamics in dynamics.CURVE_FIELDS
    net_init, encode_net, decode_net, gains_net, beta_net = nn.build(
        config.hidden, config.n_layers, config.latent_dim, dim, config.adaptive_gains,
        linear_output=config.encoder_output == "linear", beta_net=curve, layers=layers,
    )
    field = (dynamics.CURVE_FIELDS if curve else dynamics.FIELDS)[config.latent_dynamics]
    # States with sphere parts (PUMA's R^3 x S^3 poses): the box holds the Euclidean coordinates only, and the
    # sphere parts move along the sphere (exponential map or projected step, mamp_jax.manifolds).
    space = manifolds.space_for(config.space, dim)
    in_box = manifolds.euclidean_mask(space)

    def init(key, stats: Stats) -> Params:
        return Params(net=net_init(key), stats=stats)

    def encode_normalized(params, z):
        return encode_net(params.net, z)

    def decode_velocity(params, y):
        out = decode_net(params.net, y)
        s = params.stats
        return (out + 1.0) * 0.5 * (s.vel_max - s.vel_min) + s.vel_min

    anchored = config.goal_equilibria == "anchored" and not curve
    # The continuous case anchors its whole contour: each state's nearest contour point, not a few goals.
    contour_anchored = config.goal_equilibria == "anchored" and curve

    def anchors(params):
        if not anchored:
            return None
        return decode_velocity(params, encode_net(params.net, params.stats.goals))

    def task_velocity(params, z, y, anchors_):
        dz = decode_velocity(params, y)
        if contour_anchored:
            return dz - contour_correction(params, z)
        if not anchored:
            return dz
        at_goals = anchors(params) if anchors_ is None else anchors_
        weights = anchor_weights(z, params.stats.goals, config.anchor_radius)  # (..., n_goals)
        # A sum over a few goals, elementwise: fused with its neighbours rather than a matmul kernel of its own.
        return dz - jnp.sum(weights[..., :, None] * at_goals, axis=-2)

    def contour_correction(params, z):
        # The velocity decoded at the contour point nearest to z, times a bump of the distance to it: the
        # step is exactly zero on the contour (a curve of equilibria), unchanged farther than anchor_radius.
        on = polyline.project(z, params.stats.goals)
        at_contour = decode_velocity(params, encode_net(params.net, on.point))
        r2 = jnp.sum((z - on.point) ** 2, axis=-1)  # not distance**2: sqrt has no derivative on the contour
        return bump(r2, config.anchor_radius)[..., None] * at_contour

    def velocity_normalized(params, z, anchors_=None):
        return task_velocity(params, z, encode_net(params.net, z), anchors_)

    def step_with_latent(params, z, anchors_=None):
        y = encode_net(params.net, z)
        dz = task_velocity(params, z, y, anchors_)
        if config.saturate:
            # Clip the displacement so the state never leaves the box (a positively invariant set).
            clipped = jnp.clip(dz, -1.0 - z, 1.0 - z)
            dz = clipped if in_box.all() else jnp.where(in_box, clipped, dz)
        return y, space.step(z, dz, config.sphere_step)  # z + dz on R^dim

    def step_normalized(params, z, anchors_=None):
        return step_with_latent(params, z, anchors_)[1]

    def latent_goals(params):
        return encode_net(params.net, params.stats.goals)

    def latent_field(params, y, latent_goals_=None):
        # With goal_gradient off the latent goals are fixed targets for the step, refreshed after each update.
        goals = latent_goals(params) if latent_goals_ is None else latent_goals_
        if not config.goal_gradient:
            goals = jax.lax.stop_gradient(goals)
        if config.adaptive_gains:
            gains = dynamics.bounded_gains(gains_net(params.net, y), config.gain_min, config.gain_max)
        else:
            gains = config.fixed_gain
        if curve:
            beta = config.circle_beta_min + beta_net(params.net, y) * (config.circle_beta_max - config.circle_beta_min)
            return field(y, goals, dynamics.CircleParams(beta, gains), radial=config.circle_radial)
        if config.latent_dynamics == "single":
            return field(y, goals, gains)
        if config.latent_dynamics == "partitioned":
            return field(y, goals, dynamics.PartitionedParams(gains, config.double_well))
        return field(y, goals, dynamics.MixtureParams(gains, config.sigma))

    encode, velocity, policy = data_unit_functions(encode_normalized, step_normalized)

    return Model(init, encode_normalized, velocity_normalized, step_normalized, step_with_latent, latent_field,
                 latent_goals, anchors, encode, velocity, policy, config, dim, layers)


def anchor_weights(z, goals, radius: float):
    """``(..., n_goals)`` weights of the goal anchoring at states ``z`` ``(..., dim)``: the bump
    ``(1 - r^2 / rho^2)^2`` of each state's distance ``r`` to each goal ``(n_goals, dim)``, 0 from ``r >= rho``.

    ``rho`` is ``radius``, capped at half the smallest distance between two goals: each weight is exactly 1 at
    its own goal and 0 at every other, so subtracting the weighted velocities decoded at the goals makes each
    goal an exact equilibrium. The bump is flat at its goal (zero gradient), so the corrected step's Jacobian
    there is the learned one: the goal's stability still comes from the latent system and the loss. Away from
    every goal the velocity is unchanged."""
    n_goals = goals.shape[0]
    rho = jnp.asarray(radius, jnp.float32)
    if n_goals > 1:
        gap = jnp.linalg.norm(goals[:, None, :] - goals[None, :, :], axis=-1)
        gap = jnp.where(jnp.eye(n_goals, dtype=bool), jnp.inf, gap)
        rho = jnp.minimum(rho, 0.5 * jnp.min(gap))
    return bump(jnp.sum((z[..., None, :] - goals) ** 2, axis=-1), rho)


def bump(r2, radius):
    """``(1 - r^2 / rho^2)^2`` of squared distances ``r2``, 0 from ``r >= rho``: exactly 1 with zero slope at
    ``r = 0``, so a correction weighted by it leaves the learned step's Jacobian at its centre unchanged."""
    inside = jnp.maximum(1.0 - r2 / jnp.asarray(radius, jnp.float32) ** 2, 0.0)
    return inside * inside


def stepper(model, params) -> Callable:
    """``z -> z_next`` of ``model`` at ``params`` for a rollout (:meth:`Model.stepper`); a model object of
    one's own that has only ``step_normalized(params, z)`` is stepped through that."""
    if hasattr(model, "stepper"):
        return model.stepper(params)
    return lambda z: model.step_normalized(params, z)


def data_unit_functions(encode_normalized: Callable, step_normalized: Callable):
    """``(encode, velocity, policy)`` in data units from a model's normalised ``encode``/``step``."""

    def encode(params, x):
        s = params.stats
        return encode_normalized(params, normalize(x, s.x_min, s.x_max))

    def policy(params, x):
        s = params.stats
        return denormalize(step_normalized(params, normalize(x, s.x_min, s.x_max)), s.x_min, s.x_max)

    def velocity(params, x):
        return policy(params, x) - x

    return encode, velocity, policy


def stats_from_dataset(data) -> Stats:
    """The :class:`Stats` of a preprocessed :class:`~mamp_jax.data.Dataset`."""
    return Stats(jnp.asarray(data.x_min), jnp.asarray(data.x_max), jnp.asarray(data.vel_min),
                 jnp.asarray(data.vel_max), jnp.asarray(data.goals))


def goals_data_units(stats: Stats):
    """``(n_goals, dim)`` goals in data units."""
    return denormalize(stats.goals, stats.x_min, stats.x_max)


__all__ = ["Model", "Params", "Stats", "anchor_weights", "bump", "config_layers", "data_unit_functions",
           "goals_data_units", "make_model", "stats_from_dataset", "stepper"]
