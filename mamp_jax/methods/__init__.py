"""Learning methods: each assembles a model and its loss from the shared pieces, by its registered family
(:mod:`mamp_jax.registry`)."""

from ..config import Config
from ..model import Model, make_model
from ..nn import Layers
from ..registry import method_names, method_spec
from .condor import Method as Method
from .condor import make_condor as make_condor

# Multi-Condor and its ablations are CONDOR's loss around a multi-goal field with some weights at zero.
CONDOR_FAMILY = method_names(family="condor")


def _family_factory(family: str):
    if family == "condor":
        return make_condor
    if family == "stable_node":
        from .stable_node import make_stable_node

        return make_stable_node
    if family == "continuous":
        from .continuous import make_continuous

        return make_continuous
    if family == "puma":
        from .puma import make_puma

        return make_puma
    return None


def make_method(config: Config, dim: int, layers: Layers | None = None) -> Method:
    """The :class:`Method` named by ``config.method`` for ``dim``-dimensional states; ``layers``: how its
    networks compute (:class:`~mamp_jax.nn.Layers`; default float32)."""
    family = method_spec(config.method).family
    factory = _family_factory(family)
    if factory is None:
        raise ValueError(f"method {config.method!r} has no single-model loss (it is trained by fit_method)")
    if family == "stable_node":  # its networks are its own, always float32
        return factory(config, dim)
    return factory(config, dim, layers)


def build_model(config: Config, dim: int) -> Model:
    """The model a trained run of ``config.method`` is evaluated with (policy, field, encoder)."""
    family = method_spec(config.method).family
    if family == "stacked":
        from .stacked import make_stacked_model

        return make_stacked_model(config, dim)
    if family == "stable_node":
        return make_method(config, dim).model
    return make_model(config, dim)


__all__ = ["CONDOR_FAMILY", "Method", "build_model", "make_condor", "make_method"]
