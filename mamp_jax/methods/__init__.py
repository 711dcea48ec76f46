"""Learning methods: each assembles a model and its loss from the shared pieces."""

from ..config import Config
from ..model import Model, make_model
from .condor import Method as Method
from .condor import make_condor as make_condor

# Multi-Condor and its ablations are CONDOR's loss around a multi-goal field with some weights at zero.
CONDOR_FAMILY = ("condor", "multi_condor", "multi_condor_no_tf", "multi_condor_stability_tf", "multi_condor_bc")
_FACTORIES = {name: make_condor for name in CONDOR_FAMILY}


def make_method(config: Config, dim: int) -> Method:
    """The :class:`Method` named by ``config.method`` for ``dim``-dimensional states."""
    if config.method == "stable_node":
        from .stable_node import make_stable_node

        return make_stable_node(config, dim)
    if config.method == "continuous":
        from .continuous import make_continuous

        return make_continuous(config, dim)
    if config.method in ("puma", "multi_puma"):
        from .puma import make_puma

        return make_puma(config, dim)
    if config.method not in _FACTORIES:
        raise ValueError(f"method {config.method!r} has no single-model loss (it is trained by fit_method)")
    return _FACTORIES[config.method](config, dim)


def build_model(config: Config, dim: int) -> Model:
    """The model a trained run of ``config.method`` is evaluated with (policy, field, encoder)."""
    if config.method == "stacked_condor":
        from .stacked import make_stacked_model

        return make_stacked_model(config, dim)
    if config.method == "stable_node":
        return make_method(config, dim).model
    return make_model(config, dim)


__all__ = ["CONDOR_FAMILY", "Method", "build_model", "make_condor", "make_method"]
