"""Designed latent dynamical systems. Each field is pure and works on ``(..., latent_dim)`` arrays."""

from __future__ import annotations

import jax.numpy as jnp


def bounded_gains(raw, gain_min: float, gain_max: float):
    """Maps a gain network output in ``(0, 1)`` to ``[gain_min, gain_max]``."""
    return gain_min + raw * (gain_max - gain_min)


def single_attractor(y, y_goal, gains):
    """CONDOR's latent system ``ydot = alpha(y) * (y_goal - y)``.

    With every gain in ``(0, 1]`` an Euler step of size 1 is a contraction towards ``y_goal``:
    ``y_goal`` is the only equilibrium and it is globally asymptotically stable.

    Args:
        y: ``(..., latent_dim)`` latent states.
        y_goal: ``(latent_dim,)`` or broadcastable latent goal.
        gains: ``(..., latent_dim)`` per-coordinate gains, or a scalar for the fixed-gain variant.
    """
    return gains * (jnp.asarray(y_goal) - y)
