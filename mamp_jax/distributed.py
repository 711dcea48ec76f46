"""Several processes (machines) training one sweep: ``jax.distributed`` set-up and host copies of results.

The program is the same on every process: each one calls :func:`initialize` first, then runs the same
``mamp train ... --devices all``; ``jax.devices()`` then lists the devices of every process, the run axis of
:func:`mamp_jax.training.fit` is sharded over all of them, and each process computes its share of the seeds.
:func:`to_host` gathers the results so every process holds all of them; only process 0 writes files.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> None:
    """``jax.distributed.initialize`` (before any JAX computation), with CPU collectives where the processes
    are CPU-only (gloo: the CPU backend has none by default).

    Args:
        coordinator: ``host:port`` of process 0, reachable from every process; ``None`` with the two
            others ``None`` lets JAX detect a cluster (SLURM, Open MPI, Kubernetes).
        num_processes: how many processes take part (one per machine, usually).
        process_id: this process's index, ``0 .. num_processes - 1``.
    """
    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if any(given) and not all(given):
        raise ValueError("distributed training needs --coordinator HOST:PORT, --num-processes N and "
                         "--process-id I together (or none of them, to let JAX detect a cluster)")
    if all(given):
        if num_processes < 1 or not 0 <= process_id < num_processes:
            raise ValueError(f"--process-id {process_id} with --num-processes {num_processes}: need "
                             "0 <= process-id < num-processes")
        if ":" not in coordinator:
            raise ValueError(f"--coordinator {coordinator!r}: expected HOST:PORT (e.g. 10.0.0.1:1234)")
    if jax.config.jax_platforms in (None, "", "cpu") or jax.config.jax_platforms.startswith("cpu"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes, process_id)


def is_main_process() -> bool:
    """True on the process that writes results (process 0; always in a single-process run)."""
    return jax.process_index() == 0


def to_host(tree):
    """NumPy copies of ``tree``'s arrays; arrays split over other processes' devices are gathered first."""
    from jax.experimental import multihost_utils

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(one, tree)


RUN_AXIS = "runs"


def run_mesh(devices=None):
    """A one-axis :class:`jax.sharding.Mesh` (axis ``"runs"``) over ``devices`` (a list, a count of
    ``jax.devices()``, or ``"all"``), or None for one device / None."""
    from jax.sharding import Mesh

    if devices is None:
        return None
    if devices == "all":
        devices = jax.devices()
    elif isinstance(devices, int):
        available = jax.devices()
        if not 1 <= devices <= len(available):
            raise ValueError(f"devices={devices}: this process has {len(available)} device(s) "
                             f"({available[0].platform}); on the CPU, simulate more with "
                             "JAX_NUM_CPU_DEVICES=N (set before JAX starts)")
        devices = available[:devices]
    devices = list(devices)
    return Mesh(np.array(devices), (RUN_AXIS,)) if len(devices) > 1 else None


def run_sharding(mesh, ndim: int):
    """The sharding of an array whose leading axis is the run axis: split over the mesh, the rest whole."""
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec(RUN_AXIS, *([None] * (ndim - 1))))


def shard_runs(mesh, keys, data, data_axis=None):
    """``keys`` (and ``data`` when batched over runs) padded to a multiple of the mesh size and placed with the
    run axis split over the mesh; unbatched data is replicated."""
    from jax.sharding import NamedSharding, PartitionSpec

    n_devices = mesh.devices.size
    pad = -keys.shape[0] % n_devices
    if pad:
        keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)])
        if data_axis is not None:
            data = jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), data)
    keys = _place(keys, run_sharding(mesh, keys.ndim))
    if data_axis is None:
        data = jax.tree.map(lambda a: _place(a, NamedSharding(mesh, PartitionSpec())), data)
    else:
        data = jax.tree.map(lambda a: _place(a, run_sharding(mesh, a.ndim)), data)
    return keys, data


def _place(x, sharding):
    """``x`` laid out by ``sharding``; over several processes the same host value on each one becomes one
    global array (device_put takes host values there, not arrays already on a device)."""
    if jax.process_count() == 1:
        return jax.device_put(x, sharding)
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        raw = jax.device_put(np.asarray(jax.random.key_data(x)), sharding)
        return jax.random.wrap_key_data(raw, impl=jax.random.key_impl(x))
    return jax.device_put(np.asarray(x), sharding)
