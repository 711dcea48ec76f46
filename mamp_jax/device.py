"""The one-line description of the machine a run used, recorded in every result."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import jax


def cpu_model(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The host CPU's model name (Linux ``/proc/cpuinfo``, else :func:`platform.processor`), or ``"unknown"``.

    Records name it because XLA compiles for the host's instruction set: the same seed trains to a
    different model on another CPU model (bit-identical only on the same one)."""
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def device_description() -> str:
    """``platform:kind xN (host)``, e.g. ``gpu:NVIDIA H200 x1 (vm)``; on CPU the kind is the CPU model and its
    core count, e.g. ``cpu:AMD EPYC (2 cores) x1 (vm)``."""
    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", dev.platform)
    if dev.platform == "cpu":
        kind = f"{cpu_model()} ({os.cpu_count()} cores)"
    where = f"{jax.process_count()} processes" if jax.process_count() > 1 else platform.node()
    return f"{dev.platform}:{kind} x{jax.device_count()} ({where})"


__all__ = ["cpu_model", "device_description"]
