"""Training runs on the host: :func:`fit` runs a trainer's jitted chunks under a progress bar, checks every
chunk for NaN/inf, saves and resumes its progress, and spreads the runs over devices.

The pure training functions are in :mod:`mamp_jax.trainer`, the speed options in :mod:`mamp_jax.execution`;
both are re-exported here.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config
from .distributed import RUN_AXIS, run_mesh, run_sharding, shard_runs, to_host
from .execution import (
    DEFERRED_METHODS,
    LEAN_NORM_GELU_MAX_RUNS,
    layer_dtypes,
    runs_per_device,
    training_layers,
    uses_deferred_grads,
    uses_lean_norm_gelu,
    with_matmul_precision,
)
from .model import Params, stats_from_dataset
from .progress import Reporter, as_reporter
from .registry import method_spec
from .trainer import (
    Trainer,
    TrainState,
    _over_runs,
    _single_run,
    chunk_lengths,
    chunk_program,
    low_precision_chunks,
    make_optimizer,
    make_train,
    make_trainer,
    seed_keys,
)


class FitResult(NamedTuple):
    params: Params  # leading axis: seeds (and datasets, when batched)
    logs: dict[str, np.ndarray]  # each (n_runs, iterations)
    seconds: float  # wall time of the training loop, compilation included
    compile_seconds: float  # wall time of the first chunk (compilation + one chunk)
    selected_step: np.ndarray  # (n_runs,) iteration at which each returned model was taken
    # (n_runs,) steps skipped for an overflowed gradient (float16 layers' loss scale); None at other precisions
    skipped_steps: np.ndarray | None = None


class Progress(NamedTuple):
    """Where a chunked training run stands: enough to continue it exactly (see :func:`fit`'s ``resume``).

    ``state`` is the :class:`TrainState` (leading run axis), ``chunks_done`` the number of finished
    chunks of :func:`chunk_lengths`, ``history`` the logs so far (each ``(n_runs, iterations_done)``).
    """

    state: TrainState
    chunks_done: int
    history: dict[str, np.ndarray]

    @property
    def iterations_done(self) -> int:
        return int(next(iter(self.history.values())).shape[1]) if self.history else 0


class NumericalFault(RuntimeError):
    """A loss or a parameter became NaN/inf. ``last_good`` is the :class:`Progress` before the faulty chunk."""

    def __init__(self, message: str, iteration: int, terms: dict[str, list[float]], runs: list[int],
                 last_good: Progress):
        super().__init__(message)
        self.iteration, self.terms, self.runs, self.last_good = iteration, terms, runs, last_good


def fit(config: Config, data, keys, *, data_axis: int | None = None, progress: bool | Reporter = True,
        desc: str = "train", resume: Progress | None = None,
        on_chunk: Callable[[Progress], None] | None = None, devices=None) -> FitResult:
    """Trains one model per key, all in one vmapped program, in chunks of ``config.chunk`` iterations.

    Args:
        data: a :class:`~mamp_jax.data.Dataset`; with ``data_axis=0`` a stack of datasets of equal
            shapes, one per key (e.g. all LASA shapes trained at once).
        keys: ``(n_runs,)`` PRNG keys.
        progress: show progress on stderr (``True``), nothing (``False``), or on this
            :class:`~mamp_jax.progress.Reporter` (a job's, which shows its later phases too).
        resume: a :class:`Progress` saved by an earlier, interrupted call with the same arguments; the
            run continues from it and ends exactly where an uninterrupted run would.
        on_chunk: called with the :class:`Progress` after every finished, finite chunk (checkpointing).
        devices: spread the runs over these devices (a list, a count of ``jax.devices()``, or ``"all"``):
            the run axis is sharded over a one-axis :class:`jax.sharding.Mesh` (``NamedSharding``, runs
            padded to a multiple of the device count by repeating the last one); each device trains its
            share of the runs, and the result equals the unsharded one (:func:`run_sharding`).

    Raises:
        NumericalFault: a loss term or a parameter is NaN/inf after a chunk; it names the first bad
            iteration and the loss terms there, and carries the last good progress.
    """
    from .xla_options import hint_gpu_defaults

    data = jax.tree.map(jnp.asarray, data)
    keys = jnp.asarray(keys)
    hint_gpu_defaults()
    n_runs = keys.shape[0]
    mesh = run_mesh(devices)
    n_devices = 1 if mesh is None else mesh.devices.size
    trainer = make_trainer(config, data.goals.shape[-1], runs=runs_per_device(n_runs, n_devices))
    # The float32 tail of a mixed-precision fit runs as another compiled program on the same state.
    n_low = low_precision_chunks(config)
    if mesh is not None:
        if n_runs % n_devices and (resume is not None or on_chunk is not None):
            raise ValueError(f"{n_runs} runs over {n_devices} devices: a checkpointed or resumed sharded "
                             "fit needs a run count divisible by the device count")
        keys, data = shard_runs(mesh, keys, data, data_axis)
    # A single run is traced without vmap: batched matmuls of batch 1 are slower on CPU.
    batch = _over_runs if keys.shape[0] > 1 or data_axis is not None else _single_run
    # Every state leaf has the run axis first: keep it split over the mesh from the start (left to XLA, the
    # leaves that do not depend on the key, e.g. LayerNorm scales, come out replicated on every device).
    init = jax.jit(batch(trainer.init, data_axis), out_shardings=None if mesh is None else run_sharding(mesh, 1))
    state = init(keys, data)
    chunks = chunk_lengths(config)
    done, history = 0, {}
    if resume is not None:
        state = _restore_like(state, resume.state)
        done, history = resume.chunks_done, {k: np.asarray(v) for k, v in resume.history.items()}
        if not 0 <= done <= len(chunks):
            raise ValueError(f"resume: {done} chunks done, but the config has {len(chunks)}")

    groups = config.run_groups if batch is _over_runs else 1
    if groups > 1 and mesh is not None:
        raise ValueError(f"run_groups={groups} with {n_devices} devices: split the runs over devices or into "
                         "groups on one device, not both")

    @functools.cache
    def compiled(n, low: bool):  # one compilation per chunk length (full, remainder) and precision
        # No buffer donation: the state before a chunk is the fallback if the chunk turns out non-finite.
        if batch is _single_run:
            return jax.jit(batch(lambda s, d: trainer.run(s, d, n, low), data_axis))
        return jax.jit(chunk_program(trainer, n, low, data_axis, groups))

    start = time.perf_counter()
    first = None
    reporter = as_reporter(progress)
    try:
        reporter.start_training(desc, config.iterations, sum(chunks[:done]))
        seen = set()
        for n in chunks[done:]:
            program = (n, done < n_low)
            if program not in seen:  # a jitted call compiles before it dispatches: the clock shows which
                seen.add(program)
                reporter.compiling("the training chunk" if len(seen) == 1 else
                                   f"a chunk of {n} iterations{' (float32 tail)' if not program[1] and n_low else ''}")
            new_state, logs = compiled(*program)(state, data)
            reporter.running()
            logs = to_host(logs)  # (gathered from every process in a multi-process run)
            if first is None:
                first = time.perf_counter() - start
            if not (all(np.isfinite(v).all() for v in logs.values()) and bool(_all_finite(new_state.net))):
                raise _fault(logs, Progress(state, done, history), sum(chunks[:done]))
            state, done = new_state, done + 1
            history = {name: np.concatenate([history[name], v], axis=1) if name in history else v
                       for name, v in logs.items()}
            reporter.chunk_done(sum(chunks[:done]), {k: float(np.mean(v[:, -1])) for k, v in logs.items()})
            if on_chunk is not None:
                on_chunk(Progress(state, done, history))
        seconds = time.perf_counter() - start
        reporter.end_training(seconds)
    finally:
        if not isinstance(progress, Reporter):  # a reporter of the caller's goes on with the caller's phases
            reporter.close()
    params = batch(trainer.params, data_axis)(state, data)
    if jax.process_count() > 1:  # every process gets every run's params, as in a single-process run
        params = jax.tree.map(jnp.asarray, to_host(params))
    best_step = to_host(state.best_step).reshape(-1)
    skipped = None if state.loss_scale is None else to_host(state.loss_scale.skipped).reshape(-1)
    if keys.shape[0] > n_runs:  # padding runs of a sharded fit
        params = jax.tree.map(lambda a: a[:n_runs], params)
        history = {k: v[:n_runs] for k, v in history.items()}
        best_step = best_step[:n_runs]
        skipped = None if skipped is None else skipped[:n_runs]
    return FitResult(params, history, seconds, first or 0.0, best_step, skipped)


@jax.jit
def _all_finite(tree) -> jax.Array:
    """True when no leaf of ``tree`` holds a NaN or inf (one compiled program per tree structure)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def _fault(logs: dict[str, np.ndarray], last_good: Progress, offset: int) -> NumericalFault:
    """The fault of a chunk: first iteration whose loss terms are non-finite (in any run), and those terms."""
    bad = np.zeros_like(next(iter(logs.values())), bool)  # (n_runs, n)
    for v in logs.values():
        bad |= ~np.isfinite(v)
    if bad.any():
        index = int(np.argmax(bad.any(axis=0)))
        runs = [int(r) for r in np.flatnonzero(bad[:, index])]
        what = "loss"
    else:  # the losses stayed finite but the update that ended the chunk was not
        index = bad.shape[1] - 1
        runs = list(range(bad.shape[0]))
        what = "parameters"
    iteration = offset + index + 1
    terms = {k: [float(x) for x in v[:, index]] for k, v in logs.items()}
    shown = ", ".join(f"{k}={v[runs[0]]:.4g}" for k, v in terms.items())
    return NumericalFault(f"training stopped: non-finite {what} at iteration {iteration} (run {runs[0]}"
                          f"{f' and {len(runs) - 1} more' if len(runs) > 1 else ''}; {shown}); the last good "
                          f"state is from iteration {offset}. Try a lower learning_rate or --set grad_clip=1.0",
                          iteration, terms, runs, last_good)


def _restore_like(template: TrainState, saved) -> TrainState:
    """``saved`` (a TrainState, or its leaves as host arrays) put into the structure of ``template``."""
    leaves, treedef = jax.tree.flatten(template)
    saved_leaves = jax.tree.leaves(saved) if isinstance(saved, TrainState) else list(saved)
    if len(saved_leaves) != len(leaves):
        raise ValueError(f"resume: the saved state has {len(saved_leaves)} arrays, this config needs {len(leaves)}")
    out = []
    for i, (t, v) in enumerate(zip(leaves, saved_leaves)):
        if jax.dtypes.issubdtype(t.dtype, jax.dtypes.prng_key):
            v = v if jax.dtypes.issubdtype(getattr(v, "dtype", None), jax.dtypes.prng_key) else \
                jax.random.wrap_key_data(jnp.asarray(v), impl=jax.random.key_impl(t))
        elif tuple(np.shape(v)) != tuple(t.shape) or np.asarray(v).dtype != t.dtype:
            raise ValueError(f"resume: saved array {i} is {np.asarray(v).dtype}{tuple(np.shape(v))}, the config "
                             f"needs {t.dtype}{tuple(t.shape)} (different config or data?)")
        out.append(jnp.asarray(v))
    return jax.tree.unflatten(treedef, out)


def state_leaves(state: TrainState) -> list[np.ndarray]:
    """Host copies of the state's arrays (PRNG keys as their raw data), in tree order, for saving."""
    return [np.asarray(jax.random.key_data(x)) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
            else np.asarray(x) for x in jax.tree.leaves(state)]


def fit_method(config: Config, data, keys, *, data_axis: int | None = None, progress: bool | Reporter = True,
               desc: str = "train", resume: Progress | None = None,
               on_chunk: Callable[[Progress], None] | None = None, devices=None) -> FitResult:
    """:func:`fit` for any method: one model per key, returned as params of
    :func:`mamp_jax.methods.build_model`.

    For ``stacked_condor`` every run's per-goal models are trained together with all the others
    (vmapped over runs x goals) and regrouped: net leaves ``(n_runs, n_goals, ...)``.
    """
    if method_spec(config.method).family != "stacked":
        return fit(config, data, keys, data_axis=data_axis, progress=progress, desc=desc, resume=resume,
                   on_chunk=on_chunk, devices=devices)
    from .data.preprocess import stack_datasets
    from .methods import stacked

    keys = jnp.asarray(keys)
    n_runs = keys.shape[0]
    runs = [data] * n_runs if data_axis is None else [jax.tree.map(lambda a, i=i: np.asarray(a)[i], data)
                                                      for i in range(n_runs)]
    n_goals = int(np.asarray(runs[0].goals).shape[0])
    per_goal = []
    for run in runs:
        split = stacked.split_by_goal(run)
        per_goal += [jax.tree.map(lambda a, k=k: np.asarray(a)[k], split) for k in range(n_goals)]
    result = fit(stacked.single_goal_config(config), stack_datasets(per_goal), stacked.goal_keys(keys, n_goals),
                 data_axis=0, progress=progress, desc=desc, resume=resume, on_chunk=on_chunk, devices=devices)
    net = jax.tree.map(lambda a: jnp.reshape(a, (n_runs, n_goals) + a.shape[1:]), result.params.net)
    stats = jax.tree.map(lambda *xs: jnp.stack(xs), *[stats_from_dataset(run) for run in runs])
    # Logs and selected iterations per run: averaged / earliest over the run's goals.
    logs = {k: v.reshape((n_runs, n_goals) + v.shape[1:]).mean(axis=1) for k, v in result.logs.items()}
    selected = result.selected_step.reshape(n_runs, n_goals).min(axis=1)
    skipped = None if result.skipped_steps is None else result.skipped_steps.reshape(n_runs, n_goals).sum(axis=1)
    return FitResult(Params(net, stats), logs, result.seconds, result.compile_seconds, selected, skipped)


__all__ = [
    "DEFERRED_METHODS", "LEAN_NORM_GELU_MAX_RUNS", "RUN_AXIS", "FitResult", "NumericalFault", "Progress",
    "TrainState", "Trainer", "chunk_lengths", "chunk_program", "fit", "fit_method", "layer_dtypes",
    "low_precision_chunks", "make_optimizer", "make_train", "make_trainer", "run_mesh", "run_sharding",
    "runs_per_device", "seed_keys", "shard_runs", "state_leaves", "training_layers", "uses_deferred_grads",
    "uses_lean_norm_gelu", "with_matmul_precision"
]
