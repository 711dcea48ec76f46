"""mamp_jax: multistable motion primitives from demonstration, in JAX.

A model is an encoder psi, a decoder phi and a designed latent dynamical system; everything is a
pure function of arrays, so it composes with ``jax.jit``, ``jax.vmap`` and ``jax.grad``.

``mamp_jax.train(...)`` trains, evaluates and saves a run and returns its :class:`Policy`;
``mamp_jax.load("runs/NAME")`` loads one. The names below are imported on first use, so ``import mamp_jax``
(and ``mamp --help``) does not load JAX until something needs it.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    "Config": "config", "PRESETS": "config", "preset": "config",
    "Contour": "data", "Dataset": "data", "load_contour_spec": "data", "load_spec": "data", "prepare": "data",
    "ContinuousData": "data.contour_data", "continuous_data": "data.contour_data",
    "evaluate": "evaluate", "summarize": "evaluate",
    "evaluate_contour": "methods.continuous_evaluation", "summarize_contour": "methods.continuous_evaluation",
    "Model": "model", "Params": "model", "Stats": "model", "make_model": "model",
    "Policy": "policy", "load": "policy",
    "train": "api", "resolve_preset": "api",
    "load_run": "checkpoint", "save_run": "checkpoint",
    "use_compilation_cache": "compile_cache", "use_gpu_defaults": "xla_options",
    "rollout": "rollout",
    "fit": "training", "make_train": "training", "make_trainer": "training", "seed_keys": "training",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mamp_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


class _Package(types.ModuleType):
    """The package's module type: importing the submodules ``rollout`` and ``evaluate`` (which any use of the
    library does) would bind those names to the modules; they stay the public functions of the same names."""

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and _EXPORTS.get(name) == name:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .api import resolve_preset, train
    from .checkpoint import load_run, save_run
    from .compile_cache import use_compilation_cache
    from .config import PRESETS, Config, preset
    from .data import Contour, Dataset, load_contour_spec, load_spec, prepare
    from .data.contour_data import ContinuousData, continuous_data
    from .evaluate import evaluate, summarize
    from .methods.continuous_evaluation import evaluate_contour, summarize_contour
    from .model import Model, Params, Stats, make_model
    from .policy import Policy, load
    from .rollout import rollout
    from .training import fit, make_train, make_trainer, seed_keys
    from .xla_options import use_gpu_defaults
