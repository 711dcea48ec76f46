"""Designed latent dynamical systems.

Every field has the signature ``field(y, latent_goals, params) -> ydot``: ``y`` is ``(..., latent_dim)``
(any leading batch axes), ``latent_goals`` is ``(n_goals, latent_dim)`` and ``params`` holds the field's
gains and widths (a scalar or an array broadcastable to ``y``). Training integrates them with an Euler
step of size 1, ``y_next = y + field(y, ...)``, as CONDOR does; gains are per step.

The family, from the thesis' section 3.1:

- :func:`single_attractor`: CONDOR's ``alpha (y_g - y)``, one goal.
- :func:`gaussian_mixture`: the multivariate-Gaussian field (eq. 8), any number of goals. The one
  Multi-Condor uses.
- :func:`partitioned`: a single attractor on all but the last component and a double well on the last
  ("the well-known system"), two goals.
- :func:`additive_gaussian`, :func:`additive_gravitational`: sums of one-dimensional potentials, one
  per goal and coordinate. Kept as the documented failure case: in ``d`` latent dimensions they have up
  to ``n_goals ** d`` minima (every coordinate-wise mix of goals), see :func:`mixed_goal_minima`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "CURVE_FIELDS",
    "CircleParams",
    "FIELDS",
    "circle",
    "circle_to_mean",
    "MixtureParams",
    "PartitionedParams",
    "additive_gaussian",
    "additive_gaussian_potential",
    "additive_gravitational",
    "additive_gravitational_potential",
    "bounded_gains",
    "gaussian_mixture",
    "gaussian_mixture_potential",
    "normalized_gaussian_mixture",
    "mixed_goal_minima",
    "partitioned",
    "partitioned_equilibria",
    "single_attractor",
]


class MixtureParams(NamedTuple):
    """Parameters of the Gaussian-type fields.

    Attributes:
        gain: per-step gain ``c`` (scalar or ``(..., latent_dim)``, e.g. the adaptive gains). An Euler step
            of size 1 contracts onto a goal for ``0 < c < 2``.
        sigma: width of each goal's Gaussian (latent units). The softening length for the
            gravitational field.
    """

    gain: jax.Array | float
    sigma: jax.Array | float


class PartitionedParams(NamedTuple):
    """``alpha``: gain of the single attractor on ``y[:-1]``; ``beta``: strength of the double well on ``y[-1]``."""

    alpha: jax.Array | float
    beta: jax.Array | float


def bounded_gains(raw, gain_min: float, gain_max: float):
    """Maps a gain network output in ``(0, 1)`` to ``[gain_min, gain_max]``."""
    return gain_min + raw * (gain_max - gain_min)


def single_attractor(y, latent_goals, gains):
    """CONDOR's latent system ``ydot = alpha(y) * (y_g - y)`` towards ``latent_goals[0]``.

    With every gain in ``(0, 1]`` an Euler step of size 1 is a contraction towards ``y_g``: it is the only
    equilibrium and it is globally asymptotically stable.
    """
    return gains * (jnp.asarray(latent_goals)[0] - y)


def _offsets(y, latent_goals):
    """``(..., n_goals, latent_dim)`` offsets ``y_g - y`` of every goal."""
    return jnp.asarray(latent_goals) - y[..., None, :]


def gaussian_mixture(y, latent_goals, params: MixtureParams):
    """``ydot = c * sum_g exp(-|y_g - y|^2 / sigma^2) (y_g - y)``: the thesis' eq. 8 with the attracting sign.

    It is ``-c sigma^2 / 2`` times the gradient of :func:`gaussian_mixture_potential`, a sum of radial
    (coordinate-coupled) Gaussian wells: unlike the additive fields it has one minimum per goal in any
    dimension, provided the goals are more than about ``sigma * sqrt(2)`` apart (closer wells merge). The
    exponential weights are computed once per call for all goals.

    A goal ``y_g`` is an equilibrium up to the pull of the other goals,
    ``c * sum_{h != g} exp(-|y_h - y_g|^2 / sigma^2) |y_h - y_g|`` (1e-7 relative for goals 4 sigma apart);
    the true equilibrium next to it is stable with Jacobian close to ``-c I``.
    """
    offsets = _offsets(y, latent_goals)
    weights = jnp.exp(-jnp.sum(offsets**2, axis=-1) / params.sigma**2)
    return params.gain * jnp.einsum("...g,...gd->...d", weights, offsets)


def normalized_gaussian_mixture(y, latent_goals, params: MixtureParams):
    """``ydot = c * sum_g w_g(y) (y_g - y)`` with softmax weights ``w_g ~ exp(-|y_g - y|^2 / sigma^2)``.

    The weights of :func:`gaussian_mixture` normalised to sum to 1: near a goal it is the same field up
    to a factor, but far from every goal it keeps pulling at CONDOR's full speed towards the nearest goal
    instead of fading to zero (where a stability loss has nothing left to enforce). Goals are
    equilibria up to the other goals' weights, as for :func:`gaussian_mixture`.
    """
    offsets = _offsets(y, latent_goals)
    weights = jax.nn.softmax(-jnp.sum(offsets**2, axis=-1) / params.sigma**2, axis=-1)
    return params.gain * jnp.einsum("...g,...gd->...d", weights, offsets)


def gaussian_mixture_potential(y, latent_goals, sigma):
    """``-sum_g exp(-|y - y_g|^2 / sigma^2)``: the potential whose descent :func:`gaussian_mixture` follows."""
    return -jnp.sum(jnp.exp(-jnp.sum(_offsets(y, latent_goals) ** 2, axis=-1) / sigma**2), axis=-1)


def additive_gaussian_potential(y, latent_goals, sigma):
    """``g(y) = -sum_g sum_j exp(-(y_j - y_{g,j})^2 / sigma^2)``: independent 1-D wells (thesis eq. 5)."""
    return -jnp.sum(jnp.exp(-(_offsets(y, latent_goals) ** 2) / sigma**2), axis=(-2, -1))


def additive_gaussian(y, latent_goals, params: MixtureParams):
    """``ydot = -c sigma^2 / 2 * grad g`` for :func:`additive_gaussian_potential` (the failure case).

    Every coordinate is pulled towards the nearest goal's value of that coordinate, independently of the
    others, so every coordinate-wise mix of goal values is a minimum too.
    """
    offsets = _offsets(y, latent_goals)
    return params.gain * jnp.sum(jnp.exp(-(offsets**2) / params.sigma**2) * offsets, axis=-2)


def additive_gravitational_potential(y, latent_goals, softening):
    """``g(y) = -sum_g sum_j 1 / ((y_j - y_{g,j})^2 + eps^2)`` (thesis eq. 4, softened so it is finite)."""
    return -jnp.sum(1.0 / (_offsets(y, latent_goals) ** 2 + softening**2), axis=(-2, -1))


def additive_gravitational(y, latent_goals, params: MixtureParams):
    """``ydot = -c eps^4 / 2 * grad g`` for :func:`additive_gravitational_potential`, ``eps = params.sigma``.

    Scaled so that the Jacobian at an isolated goal is ``-c I``, like the other fields. Failure case, as
    :func:`additive_gaussian`.
    """
    offsets = _offsets(y, latent_goals)
    eps2 = params.sigma**2
    return params.gain * jnp.sum(offsets * eps2**2 / (offsets**2 + eps2) ** 2, axis=-2)


def mixed_goal_minima(latent_goals, mask):
    """The coordinate-wise mix of two goals: ``y_j = goals[1, j]`` where ``mask[j]``, else ``goals[0, j]``.

    For the additive fields with goals that differ by many ``sigma`` in every coordinate, each such point is
    (up to the goals' cross-talk) a stable equilibrium: ``2 ** d - 2`` spurious minima for two goals. Their
    projections on the segment between the goals, ``mean(mask)`` of the way along it when the goals differ
    equally in every coordinate, fill the segment: what the thesis' Fig. 12 shows.
    """
    goals = jnp.asarray(latent_goals)
    return jnp.where(mask, goals[1], goals[0])


def partitioned(y, latent_goals, params: PartitionedParams):
    """The partitioned ("well-known") system for two goals.

    ``ydot[:-1] = alpha (mean_g y_g[:-1] - y[:-1])`` and ``ydot[-1] = beta y[-1] (1 - y[-1]^2)``: a single
    attractor at the goals' mean on all but the last component and a double well on the last, whose
    equilibria are ``+-1`` (stable, slope ``-2 beta``) and ``0`` (unstable). The system's two equilibria
    :func:`partitioned_equilibria` are fixed by construction; the prior loss
    (:func:`mamp_jax.losses.partitioned_prior`) pulls the encoded goals onto them. An Euler step of size 1
    is stable there for ``0 < alpha < 2`` and ``0 < beta < 1``.
    """
    centre = jnp.mean(jnp.asarray(latent_goals), axis=0)
    alpha = jnp.broadcast_to(params.alpha, y.shape)[..., :-1]
    head = alpha * (centre[:-1] - y[..., :-1])
    last = y[..., -1:]
    tail = params.beta * last * (1.0 - last**2)
    return jnp.concatenate([head, tail], axis=-1)


def partitioned_equilibria(latent_goals):
    """``(2, latent_dim)`` stable equilibria of :func:`partitioned`: the goals' mean with last component -1, +1."""
    centre = jnp.mean(jnp.asarray(latent_goals), axis=0)
    return jnp.stack([centre.at[-1].set(-1.0), centre.at[-1].set(1.0)])


class CircleParams(NamedTuple):
    """Parameters of the curve fields :func:`circle` and :func:`circle_to_mean`.

    Attributes:
        beta: radial gain of the unit circle in the first two components (scalar or ``(..., 1)``, e.g. the
            output of the beta network). ``r = 1`` is stable for an Euler step of size 1 when ``0 < beta < 2``
            (monotone for ``beta <= 1``).
        alpha: gain of the remaining components (scalar or ``(..., latent_dim)``; only ``[..., 2:]`` is used).
    """

    beta: jax.Array | float
    alpha: jax.Array | float


RADIAL = ("logistic", "squared")


def _circle_plane(y, beta, radial: str):
    """The first two components' velocity: ``rdot (cos theta, sin theta)`` with ``thetadot = 0`` (eq. 12).

    With ``thetadot = 0`` the chain rule of eq. 12 reduces to ``(rdot / r) * y[:2]``, which is smooth at
    ``r = 0`` (no atan2 needed). ``radial``: ``"logistic"`` is ``rdot = beta r (1 - r)``, attracting onto
    ``r = 1`` from both sides; ``"squared"`` is the thesis' printed ``rdot = beta r (1 - r)^2``, which is
    positive on both sides of ``r = 1``: it pulls states from inside onto the circle but pushes states
    outside it farther out (kept to show that, see ``tests/methods/test_continuous.py``).
    """
    plane = y[..., :2]
    r = jnp.sqrt(jnp.sum(plane**2, axis=-1, keepdims=True) + 1e-12)
    rate = beta * (1.0 - r) if radial == "logistic" else beta * (1.0 - r) ** 2  # rdot / r
    return rate * plane


def circle(y, latent_goals, params: CircleParams, radial: str = "logistic"):
    """Unit-circle attractor in ``y[:2]`` (every angle an equilibrium), ``ydot[2:] = -alpha y[2:]``.

    The stable set is the circle ``{r = 1, y[2:] = 0}``: only the contour attracts. ``latent_goals`` is
    unused (the curve is fixed by construction; the contrastive-norm loss maps the contour onto it).
    """
    alpha = jnp.broadcast_to(params.alpha, y.shape)[..., 2:]
    return jnp.concatenate([_circle_plane(y, params.beta, radial), -alpha * y[..., 2:]], axis=-1)


def circle_to_mean(y, latent_goals, params: CircleParams, radial: str = "logistic"):
    """:func:`circle` with ``y[2:]`` pulled towards the mean latent goal instead of 0.

    ``latent_goals`` ``(n_points, latent_dim)``: the encoded contour. Its mean's remaining components are
    where the inside of the shape also settles (the thesis' second option, section 5.2.1).
    """
    centre = jnp.mean(jnp.asarray(latent_goals), axis=0)[2:]
    alpha = jnp.broadcast_to(params.alpha, y.shape)[..., 2:]
    return jnp.concatenate([_circle_plane(y, params.beta, radial), alpha * (centre - y[..., 2:])], axis=-1)


# Curve attractors: a whole closed curve of equilibria (the continuous case, thesis section 3.2).
CURVE_FIELDS = {"circle": circle, "circle_mean": circle_to_mean}

FIELDS = {
    "single": single_attractor,
    "gaussian": gaussian_mixture,
    "gaussian_normalized": normalized_gaussian_mixture,
    "partitioned": partitioned,
    "additive_gaussian": additive_gaussian,
    "additive_gravitational": additive_gravitational,
}
