"""Saving and loading trained runs: params (msgpack, bit-exact) next to their config (JSON).

Files are written to a temporary name and renamed into place, so an interrupted save never leaves a
half-written checkpoint behind.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from . import jsonio
from .config import Config
from .model import Params, Stats

PARAMS_FILE = "params.msgpack"
CONFIG_FILE = "config.json"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Writes ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _to_state_dict(params: Params) -> dict:
    host = jax.tree.map(np.asarray, params)
    return {"net": serialization.to_state_dict(host.net), "stats": host.stats._asdict()}


def save_params(path, params: Params) -> None:
    """Saves ``params`` (any leading run axes kept) to ``path`` as msgpack."""
    atomic_write(path, serialization.msgpack_serialize(_to_state_dict(params)))


def load_params(path) -> Params:
    """Reads params written by :func:`save_params`; arrays come back exactly as saved."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path}: file not found")
    try:
        tree = serialization.msgpack_restore(path.read_bytes())
        return Params(net=tree["net"], stats=Stats(**tree["stats"]))
    except Exception as err:  # corrupt or foreign file
        raise ValueError(f"checkpoint {path}: not a mamp_jax params file ({err})") from None


def save_run(run_dir, params: Params, config: Config, extra: dict | None = None) -> None:
    """Writes ``config.json`` (the config plus ``extra`` run information) and the params."""
    run_dir = Path(run_dir)
    save_params(run_dir / PARAMS_FILE, params)
    write_meta(run_dir, config, extra or {})


def load_run(run_dir) -> tuple[Params, Config, dict]:
    """``(params, config, meta)`` of a run folder written by :func:`save_run`."""
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG_FILE
    if not config_path.is_file():
        raise ValueError(f"run {run_dir}: no {CONFIG_FILE} (is this a folder written by 'mamp train'?)")
    try:
        meta = json.loads(config_path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"run {run_dir}: {CONFIG_FILE} is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config", {}), dict):
        raise ValueError(f"run {run_dir}: {CONFIG_FILE} has no 'config' mapping")
    try:
        config = Config.from_dict(meta.get("config", {}))
    except ValueError as err:
        raise ValueError(f"run {run_dir}: {CONFIG_FILE}: {err}") from None
    return load_params(run_dir / PARAMS_FILE), config, meta


TRAIN_STATE_FILE = "train_state.npz"


def save_progress(path, progress) -> None:
    """Writes a :class:`mamp_jax.training.Progress` (state arrays, chunks done, logs so far) atomically."""
    import io

    from .training import state_leaves

    arrays = {f"leaf_{i:04d}": a for i, a in enumerate(state_leaves(progress.state))}
    arrays.update({f"log_{k}": np.asarray(v) for k, v in progress.history.items()})
    arrays["chunks_done"] = np.asarray(progress.chunks_done)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write(path, buffer.getvalue())


def load_progress(path):
    """The :class:`mamp_jax.training.Progress` saved by :func:`save_progress`; its ``state`` is a list of
    host arrays that :func:`mamp_jax.training.fit` puts back into the shape of a fresh state."""
    from .training import Progress

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no training checkpoint (was the run started with this version, and did it "
                         "finish at least one checkpoint?)")
    try:
        with np.load(path) as f:
            leaves = [f[k] for k in sorted(k for k in f.files if k.startswith("leaf_"))]
            history = {k[4:]: f[k] for k in f.files if k.startswith("log_")}
            chunks_done = int(f["chunks_done"])
    except Exception as err:  # corrupt or foreign file
        raise ValueError(f"{path}: not a mamp_jax training checkpoint ({err})") from None
    return Progress(leaves, chunks_done, history)


def write_meta(run_dir, config: Config, extra: dict) -> None:
    """Writes (atomically replaces) ``config.json``: the config plus run information such as ``status``."""
    meta = {"config": config.to_dict(), **extra}
    jsonio.write(Path(run_dir) / CONFIG_FILE, meta, indent=2, sort_keys=True)
