"""Learning methods: each assembles a model and its loss from the shared pieces."""

from ..config import Config
from .condor import Method as Method
from .condor import make_condor as make_condor

_FACTORIES = {"condor": make_condor}


def make_method(config: Config, dim: int) -> Method:
    """The :class:`Method` named by ``config.method`` for ``dim``-dimensional states."""
    return _FACTORIES[config.method](config, dim)


__all__ = ["Method", "make_condor", "make_method"]
