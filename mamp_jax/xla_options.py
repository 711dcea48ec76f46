"""XLA options that mamp_jax's own commands set for their process: the GPU training defaults.

XLA reads ``XLA_FLAGS`` once, when JAX starts its backends (the first computation), so these have to be
in the environment before then. Per-program ``jax.jit(..., compiler_options=...)`` would be the gentler
route, but on a GPU it does not give the speed-up (benchmarks/RESULTS.md), so the commands
(``mamp``, ``experiments/``, ``benchmarks/``) set the flag for their own process; a library user calls
:func:`use_gpu_defaults` first thing, or sets ``XLA_FLAGS`` themselves.
"""

from __future__ import annotations

import os
import warnings

# Lets a CUDA graph run its independent kernels concurrently. A training step is many small kernels with
# two independent branches (imitation and stability rollouts), so the GPU idles between them otherwise.
# Measured much faster for one model on a GPU, a little for many vmapped seeds (benchmarks/RESULTS.md,
# "Training step"). The option only touches the GPU backend; XLA on the CPU parses and ignores it.
GPU_FLAGS = ("--xla_gpu_graph_enable_concurrent_region=true",)
OPT_OUT = "MAMP_JAX_XLA_DEFAULTS"  # set to 0 (or false, off, no) to leave XLA_FLAGS alone


def _flag_name(flag: str) -> str:
    return flag.lstrip("-").split("=", 1)[0]


def use_gpu_defaults(environ=None) -> tuple[str, ...]:
    """Appends :data:`GPU_FLAGS` to ``XLA_FLAGS`` in ``environ`` (default ``os.environ``); returns those added.

    A flag whose name ``XLA_FLAGS`` already names is kept as the user set it; ``MAMP_JAX_XLA_DEFAULTS=0``
    adds none. Call it before JAX's first computation: once the backends have started, XLA_FLAGS is no
    longer read, so it then adds nothing (and warns, on a GPU, when it had something to add).
    """
    environ = os.environ if environ is None else environ
    missing = missing_gpu_defaults(environ)
    if not missing:
        return ()
    if environ is os.environ and _backends_started():
        if _on_gpu():  # on a CPU the flags would do nothing anyway
            warnings.warn(f"mamp_jax.use_gpu_defaults: JAX has already started its backends, so {' '.join(missing)} "
                          "would not take effect; call it before the first JAX computation or put it in "
                          "XLA_FLAGS", stacklevel=2)
        return ()
    return add_xla_flags(missing, environ)


def add_xla_flags(flags, environ=None) -> tuple[str, ...]:
    """Appends to ``XLA_FLAGS`` in ``environ`` (default ``os.environ``) those of ``flags`` whose name it does not
    name yet (a value already set is kept); returns those added. Only a process whose JAX has not started
    reads the result."""
    environ = os.environ if environ is None else environ
    missing = _unnamed(flags, environ)
    if missing:
        environ["XLA_FLAGS"] = " ".join([environ.get("XLA_FLAGS", "").strip(), *missing]).strip()
    return missing


def missing_gpu_defaults(environ=None) -> tuple[str, ...]:
    """The flags of :data:`GPU_FLAGS` that ``XLA_FLAGS`` does not name (none when opted out)."""
    environ = os.environ if environ is None else environ
    if environ.get(OPT_OUT, "1").strip().lower() in ("0", "false", "off", "no"):
        return ()
    return _unnamed(GPU_FLAGS, environ)


def _unnamed(flags, environ) -> tuple[str, ...]:
    named = {_flag_name(token) for token in environ.get("XLA_FLAGS", "").split()}
    return tuple(flag for flag in flags if _flag_name(flag) not in named)


# Cache of the hints this process has shown (a hint about the process's environment is shown once).
_SHOWN_HINTS_CACHE: set[str] = set()


def hint_gpu_defaults() -> None:
    """Warns once per process when training runs on a GPU without :data:`GPU_FLAGS` (a library user who
    did not call :func:`use_gpu_defaults`): that leaves about a third of the one-model speed unused."""
    if "gpu_defaults" in _SHOWN_HINTS_CACHE or not _on_gpu():
        return
    missing = missing_gpu_defaults()
    if missing:
        _SHOWN_HINTS_CACHE.add("gpu_defaults")
        warnings.warn(f"mamp_jax: training on a GPU without {' '.join(missing)} in XLA_FLAGS (633 against 408 "
                      "it/s for one condor model on an H100); call mamp_jax.use_gpu_defaults() before the first "
                      f"JAX computation, or set {OPT_OUT}=0 to silence this", stacklevel=3)


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # private module moved: assume not started, setting the variable does no harm
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if started is not None else False


def _on_gpu() -> bool:
    import jax

    return jax.default_backend() == "gpu"
