"""The spurious-attractor threshold in data units: a fraction of the workspace by default, so that the same
demonstrations in mm, m or km give the same metrics.

``Config.threshold`` > 0 is an absolute distance in data units (CONDOR's 2 mm on LASA, say); 0 (the default)
means ``Config.threshold_pct`` percent of the workspace diagonal, the diagonal of the normalisation box
``x_min``/``x_max`` over the Euclidean coordinates (the position part of a pose). An absolute threshold far
from the workspace's size makes every metric that uses it meaningless (10x the workspace: nothing is ever
spurious; far below the float32 resolution of the data: everything is), so :func:`threshold_warning` says
when one is outside [:data:`WARN_BELOW_PCT`, :data:`WARN_ABOVE_PCT`] % of the diagonal.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..manifolds import euclidean_mask, space_for

WARN_ABOVE_PCT = 5.0
WARN_BELOW_PCT = 0.01


class ThresholdWarning(UserWarning):
    """An absolute spurious threshold that is implausibly large or small for the data's workspace."""


def workspace_diagonal(x_min, x_max, space: str = "euclidean"):
    """The length of the workspace box's diagonal over its Euclidean coordinates (``x_min``/``x_max``
    ``(..., dim)``, data units; traced arrays give a traced value)."""
    x_min, x_max = jnp.asarray(x_min), jnp.asarray(x_max)
    mask = euclidean_mask(space_for(space, x_min.shape[-1]))
    return jnp.linalg.norm(jnp.where(mask, x_max - x_min, 0.0), axis=-1)


def spurious_threshold(config, x_min, x_max):
    """The threshold in data units for the workspace ``x_min``/``x_max``: ``config.threshold`` where it is
    set (> 0), else ``config.threshold_pct`` % of :func:`workspace_diagonal` (``inf`` where the space has no
    Euclidean coordinates, so that only its angles are judged)."""
    if config.threshold > 0:
        return config.threshold
    diagonal = workspace_diagonal(x_min, x_max, config.space)
    # A space of spheres only (directions on S2, say) has no position to be near: no position threshold.
    return jnp.where(diagonal > 0, config.threshold_pct / 100.0 * diagonal, jnp.inf)


def threshold_value(config, x_min, x_max) -> float:
    """:func:`spurious_threshold` as a Python float (concrete ``x_min``/``x_max`` of one workspace)."""
    return float(np.asarray(spurious_threshold(config, x_min, x_max)))


def threshold_pct(config, x_min, x_max) -> float:
    """The threshold as a percentage of the workspace diagonal."""
    diagonal = float(np.asarray(workspace_diagonal(x_min, x_max, config.space)))
    return 100.0 * threshold_value(config, x_min, x_max) / diagonal if diagonal > 0 else float("nan")


def threshold_warning(config, x_min, x_max) -> str | None:
    """Why an absolute ``config.threshold`` does not fit the workspace ``x_min``/``x_max``, or None (also
    for a relative threshold)."""
    if not config.threshold > 0:
        return None
    diagonal = float(np.asarray(workspace_diagonal(x_min, x_max, config.space)))
    pct = 100.0 * config.threshold / diagonal if diagonal > 0 else float("inf")
    if WARN_BELOW_PCT <= pct <= WARN_ABOVE_PCT:
        return None
    what = ("every start will count as reaching a goal" if pct > WARN_ABOVE_PCT
            else "float32 rounding alone can make a start spurious")
    return (f"threshold={config.threshold:g} data units is {pct:.3g} % of the workspace diagonal ({diagonal:.4g}): "
            f"{what}; drop it to use threshold_pct={config.threshold_pct:g} % of the diagonal, or give a threshold "
            f"between {WARN_BELOW_PCT:g} % and {WARN_ABOVE_PCT:g} % of it")
