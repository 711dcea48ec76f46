"""How training executes: the speed options of a :class:`~mamp_jax.config.Config` resolved for a backend and a
number of models per device, and composed around the loss as explicit wrappers.

Each option leaves the trained function the same (up to rounding). :func:`resolve` turns the options of a
config (its :class:`~mamp_jax.config_run.ExecConfig` part and its method) into an :class:`Execution` for a
backend and a model count, once, at the job's edge; :func:`mamp_jax.trainer.make_trainer` builds its step
from that value alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp

from . import nn
from .config import MATMUL_ALGORITHMS, Config
from .methods import CONDOR_FAMILY
from .model import config_layers

# Losses whose networks run through mamp_jax.nn with only Python-unrolled rollouts inside (mamp_jax.tape).
DEFERRED_METHODS = CONDOR_FAMILY


@dataclasses.dataclass(frozen=True)
class Execution:
    """The speed options of one trainer, resolved (:func:`resolve`).

    Attributes:
        deferred_grads: take the weight gradients after the backward pass (:mod:`mamp_jax.tape`).
        layers: how the networks of the low-precision steps compute (:class:`mamp_jax.nn.Layers`); float32
            when ``activation_dtype="float32"``, and the lean LayerNorm/GELU backward pass resolved.
        matmul_algorithm: the ``jax.default_matmul_precision`` of the float32 steps (``None``: the platform's).
        emulated_matmuls: round the float32 steps' matmul operands to bfloat16 (:mod:`mamp_jax.emulate`).
        loss_scaling: float16 layers' dynamic loss scale (:mod:`mamp_jax.loss_scale`).
    """

    deferred_grads: bool = False
    layers: nn.Layers = nn.FLOAT32
    matmul_algorithm: str | None = None
    emulated_matmuls: bool = False
    loss_scaling: bool = False


def resolve(config: Config, backend: str | None = None, runs: int = 1) -> Execution:
    """The :class:`Execution` of ``config`` for ``runs`` models per device on ``backend`` (``"cpu"``, ``"gpu"``,
    ...; ``None``: :func:`jax.default_backend`)."""
    backend = jax.default_backend() if backend is None else backend
    lean = uses_lean_norm_gelu(config, runs, backend)
    return Execution(
        deferred_grads=uses_deferred_grads(config, runs, backend),
        layers=training_layers(config.replace(lean_norm_gelu="on" if lean else "off")),
        matmul_algorithm=MATMUL_ALGORITHMS[config.matmul_precision],
        emulated_matmuls=config.matmul_precision == "bfloat16_emulated",
        loss_scaling=config.activation_dtype.startswith("float16"),
    )


def uses_deferred_grads(config: Config, runs: int = 1, backend: str | None = None) -> bool:
    """Whether training takes the weight gradients after the backward pass (:mod:`mamp_jax.tape`).

    ``runs`` is how many models one device trains at once (the vmapped seeds or datasets on it). With
    ``defer_weight_grads="auto"`` the tape is on for one model on a GPU/TPU only: there the step is
    launch-bound and fewer kernels win, while for many vmapped models it is bandwidth-bound and the tape's
    concatenated activations cost more than they save (both measured: benchmarks/RESULTS.md). Off on CPUs.
    """
    if runs < 1:
        raise ValueError(f"runs: {runs}; expected at least 1 model per device")
    if config.method not in DEFERRED_METHODS or config.defer_weight_grads == "off":
        return False
    if config.activation_dtype != "float32":  # the tape's layers are float32 (Config forbids "on" with it)
        return False
    if config.remat != "off":  # a rematerialised step would run each tapped layer twice
        return False
    backend = jax.default_backend() if backend is None else backend
    return config.defer_weight_grads == "on" or (backend != "cpu" and runs == 1)


# The most models per device that "auto" trains with the lean LayerNorm/GELU backward pass: measured faster
# on a GPU at 1, 4 and 16 vmapped models, slower at 64 and 256 (benchmarks/RESULTS.md, "Layer options").
LEAN_NORM_GELU_MAX_RUNS = 16


def uses_lean_norm_gelu(config: Config, runs: int = 1, backend: str | None = None) -> bool:
    """Whether the networks' LayerNorms and GELU(LayerNorm(.)) train with their hand-written backward pass
    (``Config.lean_norm_gelu``, :func:`mamp_jax.nn._lean_norm`; it acts only on aligned 16-bit layers).

    ``runs`` is how many models one device trains at once. ``"auto"`` turns it on for up to
    :data:`LEAN_NORM_GELU_MAX_RUNS` (16) models on a GPU/TPU, where fewer stored activations make the step
    faster (float16 layers, ``multi_condor``: 1.38x at one seed, 1.06x at 16 vmapped seeds), and off for more,
    where it was slower (0.96-0.97x at 64 seeds, 0.94-0.95x at 256 condor seeds), and on CPUs, where it was
    not timed. A sharded fit with few runs per device takes it too, so to compare such a fit with an
    unsharded one at float16's tolerance, set ``"on"`` or ``"off"`` for both.
    """
    if runs < 1:
        raise ValueError(f"runs: {runs}; expected at least 1 model per device")
    if config.lean_norm_gelu != "auto":
        return config.lean_norm_gelu == "on"
    backend = jax.default_backend() if backend is None else backend
    return backend != "cpu" and runs <= LEAN_NORM_GELU_MAX_RUNS


def layer_dtypes(config: Config):
    """``(layers, last layers)`` dtypes of ``config.activation_dtype`` for :class:`mamp_jax.nn.Layers`
    (``None``: float32, or the same as the other layers)."""
    kind = config.activation_dtype.removesuffix("_hidden")
    layers = None if kind == "float32" else jnp.dtype(kind)
    last = jnp.dtype(jnp.float32) if config.activation_dtype.endswith("_hidden") else None
    return layers, last


def training_layers(config: Config) -> nn.Layers:
    """How the networks of ``config``'s low-precision training steps compute (:class:`mamp_jax.nn.Layers`):
    ``activation_dtype`` and the layer options; float32 when ``activation_dtype="float32"``."""
    dtype, last = layer_dtypes(config)
    return config_layers(config, dtype, last if dtype is not None else None)


def with_matmul_precision(fn: Callable, algorithm) -> Callable:
    """``fn`` traced under ``jax.default_matmul_precision(algorithm)`` (``None``: unchanged); the precision is
    read when the matmuls are traced, so it covers ``fn``'s forward and backward passes."""
    if algorithm is None:
        return fn

    def wrapped(*args):
        with jax.default_matmul_precision(algorithm):
            return fn(*args)

    return wrapped


def runs_per_device(n_runs: int, n_devices: int) -> int:
    """How many of ``n_runs`` models the busiest of ``n_devices`` trains (a sharded fit pads the runs)."""
    return -(-n_runs // n_devices)
