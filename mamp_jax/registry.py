"""The learning methods by name: what each one is and what it sets on top of a size preset.

Every ``--method`` is one :class:`MethodSpec`, registered here once; the rest of the package asks the spec
(``method_spec(config.method).multi_goal``) instead of comparing names. The specs hold no code, so
:mod:`mamp_jax.config` can validate with them; the models and losses are built by
:mod:`mamp_jax.methods` from the spec's ``family``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from .names import canonical, closest

FAMILIES = ("condor", "stacked", "stable_node", "continuous", "puma")
GOALS = ("one", "several", "contour")


@dataclass(frozen=True)
class MethodSpec:
    """A learning method.

    Attributes:
        name: the ``--method`` name.
        family: how it is built and trained (:data:`FAMILIES`): ``condor`` is CONDOR's loss around a designed
            latent field (one or several goals), ``stacked`` one CONDOR model per goal, ``stable_node`` the
            StableNODE baseline, ``continuous`` a closed curve of goals, ``puma`` PUMA's triplet loss (poses).
        goals: ``one``, ``several`` (a multistable field) or ``contour`` (every point of a closed curve).
        settings: the :class:`~mamp_jax.config.Config` fields it sets on a size preset.
        summary: one line for listings.
    """

    name: str
    family: str
    goals: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    summary: str = ""

    def __post_init__(self):
        if self.family not in FAMILIES or self.goals not in GOALS:
            raise ValueError(f"method {self.name!r}: family {self.family!r} (valid: {', '.join(FAMILIES)}), "
                             f"goals {self.goals!r} (valid: {', '.join(GOALS)})")
        object.__setattr__(self, "settings", MappingProxyType({"method": self.name, **self.settings}))

    @property
    def multi_goal(self) -> bool:
        """Several goals in one field (a preset's ``n_goals`` of 1 becomes 2)."""
        return self.goals == "several"

    @property
    def latent_goals(self) -> bool:
        """A designed multi-goal latent field whose attractors can be checked (the Multi-Condor family)."""
        return self.family == "condor" and self.multi_goal

    @property
    def demonstrations(self) -> bool:
        """Learns from demonstrations that end at goals (not from a contour alone)."""
        return self.goals != "contour"


_REGISTRY: dict[str, MethodSpec] = {}


def register(spec: MethodSpec) -> MethodSpec:
    """Adds ``spec`` to the registry (a name is registered once)."""
    if spec.name in _REGISTRY:
        raise ValueError(f"method {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def method_spec(name: str) -> MethodSpec:
    """The registered method ``name``; a ValueError naming the close matches otherwise."""
    try:
        return _REGISTRY[canonical(name, _REGISTRY) or name]
    except (KeyError, TypeError):
        close = closest(name, _REGISTRY)
        hint = f"; did you mean {close!r}?" if close else ""
        raise ValueError(f"unknown method {name!r}{hint} (valid: {', '.join(_REGISTRY)})") from None


def method_names(**traits) -> tuple[str, ...]:
    """The registered names, in registration order, whose spec has every given attribute value
    (``method_names(family="condor")``, ``method_names(multi_goal=True)``)."""
    return tuple(n for n, s in _REGISTRY.items() if all(getattr(s, k) == v for k, v in traits.items()))


register(MethodSpec("condor", "condor", "one", dict(latent_dynamics="single", mapping_weight=0.0),
                    "the single-attractor CONDOR"))
# Multi-Condor (imitation + stability + teacher forcing that fades) and its ablations (the thesis' Table 1).
register(MethodSpec("multi_condor", "condor", "several",
                    dict(latent_dynamics="gaussian", mapping_weight=1.0, mapping_decay=0.999),
                    "one network, several goals: imitation + stability + teacher forcing of the latent goals"))
register(MethodSpec("multi_condor_no_tf", "condor", "several", dict(latent_dynamics="gaussian", mapping_weight=0.0),
                    "ablation: imitation + stability, no teacher forcing"))
register(MethodSpec("multi_condor_stability_tf", "condor", "several",
                    dict(latent_dynamics="gaussian", mapping_weight=1.0, mapping_decay=0.999, imitation_weight=0.0),
                    "ablation: stability + teacher forcing, no imitation"))
register(MethodSpec("multi_condor_bc", "condor", "several",
                    dict(latent_dynamics="gaussian", mapping_weight=0.0, stability_weight=0.0),
                    "ablation: imitation only (behaviour cloning)"))
register(MethodSpec("stacked_condor", "stacked", "several", dict(latent_dynamics="single", mapping_weight=0.0),
                    "baseline: one CONDOR model per goal, the workspace split by distance to the goals"))
register(MethodSpec("stable_node", "stable_node", "several", dict(latent_dynamics="single", mapping_weight=0.0),
                    "baseline: StableNODE, a Lyapunov-corrected neural ODE through a coupling-layer bijection"))
# The encoder must reach negative latent values on the unit circle, so its output is linear. The contour is
# anchored: with the learned step the grid's ends slide along the contour into a few points (star, L and
# ellipse, quick networks, 8 000 iterations, 5 seeds, H200: 3-23 % of the contour covered, drift along it
# 25-52 % of the approach speed); anchored, 100 % covered and no drift (docs/methods.md).
register(MethodSpec("continuous", "continuous", "contour",
                    dict(latent_dynamics="circle", mapping_weight=0.0, imitation_weight=0.0, encoder_output="linear",
                         n_goals=1, goal_equilibria="anchored"),
                    "every point of a closed contour is a goal, on the latent unit circle"))
# PUMA with the PUMA paper's first-order settings (lr 1e-4 without weight decay, equal loss weights, a 2-step
# stability window, triplet margin 1.25e-4; networks and batch from the size preset) ...
register(MethodSpec("puma", "puma", "one",
                    dict(latent_dynamics="single", mapping_weight=0.0, stability_loss="triplet", stability_window=2,
                         n_goals=1, learning_rate=1e-4, weight_decay=0.0, stability_weight=1.0,
                         triplet_margin=1.25e-4),
                    "PUMA: positions and orientations, triplet stability on the task rollouts"))
# ... and with several goals, each sample pulled to the goal chosen by goal_selection (CONDOR's optimiser and
# weights otherwise, a 4-step stability window), with the boundary loss (experiments/results/orientation.md).
register(MethodSpec("multi_puma", "puma", "several",
                    dict(latent_dynamics="single", mapping_weight=0.0, stability_loss="triplet", stability_window=4,
                         boundary_weight=1.0),
                    "PUMA with several goal poses and the boundary loss"))


__all__ = ["FAMILIES", "GOALS", "MethodSpec", "method_names", "method_spec", "register"]
