"""JAX's persistent compilation cache for mamp_jax's commands.

A ``mamp`` call compiles its training, selection and evaluation programs afresh: on a GPU about a fifth of
a one-seed ``multi_condor`` call (benchmarks/RESULTS.md, "Whole calls"), and on the project's 2-core CPU
a third of a short ``quick`` call (35 against 25 s with the cache). Scripted sweeps call ``mamp`` again and
again with the same shapes, so the commands keep JAX's compiled programs on disk and the next call with the
same program, JAX, XLA flags and device loads them instead (those that took JAX's threshold, 1 s by
default, to compile). A loaded program is the one the compilation gives, so results do not change.

``MAMP_JAX_COMPILATION_CACHE``: unset, the folder ``$XDG_CACHE_HOME/mamp_jax/jax`` (``~/.cache/...``); a
path, that folder; ``0`` / ``off`` / ``false`` / ``no``, no cache. A cache JAX already has (e.g. from
``JAX_COMPILATION_CACHE_DIR``) is used as it is. Library users are left alone: they call
:func:`use_compilation_cache` or set JAX's option themselves. The folder can be deleted at any time; JAX
keeps every program in it unless ``jax_compilation_cache_max_size`` is set (which needs ``filelock``,
not a dependency of mamp_jax: without it JAX silently stores nothing, so mamp does not set it).
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "MAMP_JAX_COMPILATION_CACHE"
_OFF = ("0", "off", "false", "no")


def default_cache_dir(environ=None) -> Path:
    """``$XDG_CACHE_HOME/mamp_jax/jax``, or ``~/.cache/mamp_jax/jax`` without it."""
    environ = os.environ if environ is None else environ
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mamp_jax" / "jax"


def cache_dir_to_use(environ=None, configured: str | None = None) -> str | None:
    """The folder the commands' cache uses: ``configured`` (the one JAX already has) if any, else the
    ``MAMP_JAX_COMPILATION_CACHE`` setting of ``environ`` (default ``os.environ``), ``None`` for off."""
    if configured:
        return configured
    environ = os.environ if environ is None else environ
    setting = environ.get(CACHE_ENV, "").strip()
    if setting.lower() in _OFF:
        return None
    return setting or str(default_cache_dir(environ))


def use_compilation_cache(environ=None) -> str | None:
    """Turns JAX's persistent compilation cache on for this process, at :func:`cache_dir_to_use`'s folder;
    returns it (``None``: off). Call it before the first compilation; programs compiled before are not
    stored."""
    import jax

    configured = jax.config.jax_compilation_cache_dir
    folder = cache_dir_to_use(environ, configured)
    if folder is not None and folder != configured:
        jax.config.update("jax_compilation_cache_dir", folder)
    return folder
