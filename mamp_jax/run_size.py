"""Sizes that cannot fit: a run whose loss log or evaluation grid needs more memory than the machine has is
refused before anything is written, with the option to lower, instead of failing with a MemoryError
after minutes (or at once, once the previous run's files are gone)."""

from __future__ import annotations

import os

from .config import Config

# Loss terms logged per iteration and run (the Multi-Condor family logs 5; a margin for the others).
LOGGED_TERMS = 8
# float32 numbers kept per grid start during evaluation: start, end, next end (dim each) and flags.
GRID_FLOATS_PER_DIM = 4


def physical_memory() -> int | None:
    """This machine's memory in bytes, or None where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n_bytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def check_run_size(config: Config, n_seeds: int, dim: int, memory: int | None = None) -> None:
    """Raises ``ValueError`` naming the option when the loss log (``iterations`` x seeds x loss terms) or
    the evaluation grid (``grid`` ** dim starts per seed) would need more than ``memory`` bytes (default:
    :func:`physical_memory`)."""
    memory = physical_memory() if memory is None else memory
    if not memory:
        return
    seeds = f"{n_seeds} seed{'s' * (n_seeds != 1)}"
    log = 4 * LOGGED_TERMS * config.iterations * n_seeds
    if log > memory:
        raise ValueError(f"--iterations {config.iterations}: the loss log of {seeds} would need {_size(log)}, more "
                         f"than this machine's {_size(memory)} of memory; lower --iterations or --seeds")
    if config.space == "euclidean":
        grid = 4 * GRID_FLOATS_PER_DIM * dim * float(config.grid) ** dim * n_seeds
        if grid > memory:
            raise ValueError(f"grid={config.grid}: {config.grid}^{dim} evaluation starts for {seeds} would need "
                             f"{_size(grid)}, more than this machine's {_size(memory)} of memory; lower --set grid")
