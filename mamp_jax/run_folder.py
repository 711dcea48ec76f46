"""The folder a ``mamp train`` run is written to: a run is never overwritten silently, and the run a new one
replaces (``--overwrite``) is kept until the new one has written its parameters.

:func:`check_out_dir` only looks (it runs with the other checks, before anything is written);
:func:`claim` moves a previous run aside to ``DIR.previous-<time>`` and makes the folder; then either
:func:`release_previous` (the new parameters are saved: the previous run is removed) or :func:`give_back`
(the new run has nothing worth keeping: its folder is removed and the previous run put back).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from .checkpoint import CONFIG_FILE, PARAMS_FILE, TRAIN_STATE_FILE

# What a run writes into its folder: a folder that holds any of these is not written over without --overwrite.
RUN_FILES = (CONFIG_FILE, PARAMS_FILE, TRAIN_STATE_FILE, "metrics.json", "losses.npz", "fault.json", "plots")


@dataclass(frozen=True)
class RunFolder:
    """A claimed run folder: ``path``; where the run that was there waits (``previous``, or None); whether
    ``path`` was made for this run (``created``) or already held other files (the data, say)."""

    path: Path
    previous: Path | None = None
    created: bool = True


def run_status(path: Path) -> str | None:
    """The ``status`` in ``path/config.json`` (``"unknown"`` if unreadable), or None where there is none."""
    config = Path(path) / CONFIG_FILE
    if not config.is_file():
        return None
    try:
        return str(json.loads(config.read_text()).get("status", "unknown"))
    except (OSError, ValueError, AttributeError):
        return "unknown"


def _writable_ancestor(path: Path) -> Path:
    """The nearest folder of ``path`` (itself or a parent) that exists."""
    path = path.absolute()
    while not path.exists():
        path = path.parent
    return path


def check_out_dir(path, *, overwrite: bool = False, option: str = "--out") -> None:
    """Raises ``ValueError`` (naming ``option``) unless a new run can be written to ``path``: a new or empty
    folder, or, with ``overwrite``, a folder that holds a run. Writes nothing."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: exists and is not a folder")
    status = run_status(path) if path.is_dir() else None
    if status is not None and not overwrite:
        resume = f", --resume {path} to continue it" if status in ("interrupted", "diverged", "training") else ""
        raise ValueError(f"{option} {path}: holds a run (status {status!r}); pass --overwrite to replace it (it is "
                         f"kept until the new run has its parameters){resume}, or choose another {option}")
    clashes = [name for name in RUN_FILES if (path / name).exists()] if status is None else []
    if clashes:
        raise ValueError(f"{option} {path}: holds {', '.join(clashes)} but no run's {CONFIG_FILE}; a run would "
                         "write over them: move them away or choose another folder")
    where = path.parent if status is not None else _writable_ancestor(path)
    if not os.access(where, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: cannot write in {where} (permission denied)")


def free_default(path) -> Path:
    """``path``, or ``path-2``, ``path-3``, ... : the first that holds no run (the default ``--out`` of a
    command run again is a new folder beside the earlier run, never that run)."""
    path = Path(path)
    candidate, n = path, 1
    while candidate.exists() and (not candidate.is_dir()
                                  or any((candidate / name).exists() for name in RUN_FILES)):
        n += 1
        candidate = path.with_name(f"{path.name}-{n}")
    return candidate


def claim(path, *, overwrite: bool = False) -> RunFolder:
    """Makes ``path`` ready for a new run (after :func:`check_out_dir`): a run already there is renamed to
    ``path.previous-YYYYmmdd-HHMMSS[-N]`` beside it, and ``path`` is created."""
    path = Path(path)
    check_out_dir(path, overwrite=overwrite)
    previous, created = None, not path.exists()
    if run_status(path) is not None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        previous, n = path.with_name(f"{path.name}.previous-{stamp}"), 1
        while previous.exists():
            n += 1
            previous = path.with_name(f"{path.name}.previous-{stamp}-{n}")
        os.replace(path, previous)
        created = True
    path.mkdir(parents=True, exist_ok=True)
    return RunFolder(path, previous, created)


def release_previous(folder: RunFolder) -> RunFolder:
    """The new run has written its parameters: the run it replaces is removed."""
    if folder.previous is not None:
        shutil.rmtree(folder.previous, ignore_errors=True)
    return RunFolder(folder.path, None, folder.created)


def give_back(folder: RunFolder) -> None:
    """The new run ended before it had anything to keep: what it wrote is removed (the folder, if it made
    it) and the previous run, if any, is put back where it was."""
    if folder.created:
        shutil.rmtree(folder.path, ignore_errors=True)
    else:
        for name in RUN_FILES:
            target = folder.path / name
            shutil.rmtree(target, ignore_errors=True) if target.is_dir() else target.unlink(missing_ok=True)
    if folder.previous is not None:
        os.replace(folder.previous, folder.path)
