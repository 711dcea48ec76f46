"""Training as pure functions: ``lax.scan`` over iterations, ``vmap`` over seeds (and datasets).

``make_train(config, data)`` returns a pure ``train(key) -> (params, logs)``; ``jax.vmap(train)(keys)``
trains many seeds in one compiled call. :func:`fit` runs the same step function in jitted chunks
under a host loop that shows a progress bar.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import loss_scale as loss_scaling
from . import nn, tape
from .config import MATMUL_ALGORITHMS, Config
from .distributed import to_host
from .emulate import round_dot_operands
from .methods import CONDOR_FAMILY, Method, make_method
from .model import Params, stats_from_dataset
from .selection import Score, better, score, worst

# Losses whose networks run through mamp_jax.nn with only Python-unrolled rollouts inside (mamp_jax.tape).
DEFERRED_METHODS = CONDOR_FAMILY


class TrainState(NamedTuple):
    net: Any
    opt_state: Any
    key: jax.Array
    step: jax.Array
    best_net: Any  # the selected model so far (``net`` itself when selection is off)
    best_score: Score
    best_step: jax.Array
    # float16 layers' dynamic loss scale (mamp_jax.loss_scale); None (no arrays) for any other precision, so
    # the state of those configs is what it was before float16 layers existed.
    loss_scale: Any = None


class Trainer(NamedTuple):
    """Pure training functions for one method; ``data`` is a :class:`~mamp_jax.data.Dataset`."""

    init: Callable  # (key, data) -> TrainState
    run: Callable  # (state, data, n_iterations) -> (state, logs): n iterations, then a selection
    select: Callable  # (state, data) -> state, keeping the better of the current and the best model
    train: Callable  # (key, data) -> (Params, logs), all ``config.iterations``
    params: Callable  # (state, data) -> Params
    method: Method
    config: Config
    step: Callable  # (state, data, low) -> (state, logs): one iteration (``low``: see ``run``)


def make_optimizer(config: Config) -> optax.GradientTransformation:
    learning_rate = config.learning_rate
    if config.lr_final_fraction < 1.0:  # cosine decay over the whole run, to lr_final_fraction of the start
        learning_rate = optax.cosine_decay_schedule(config.learning_rate, max(config.iterations, 1),
                                                    alpha=config.lr_final_fraction)
    adamw = optax.adamw(learning_rate, weight_decay=config.weight_decay)
    if config.flat_optimizer:
        adamw = optax.flatten(adamw)
    if config.grad_clip > 0:  # before AdamW, so a single huge gradient cannot dominate its moments
        return optax.chain(optax.clip_by_global_norm(config.grad_clip), adamw)
    return adamw


def uses_deferred_grads(config: Config, runs: int = 1) -> bool:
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
    return config.defer_weight_grads == "on" or (jax.default_backend() != "cpu" and runs == 1)


# The most models per device that "auto" trains with the lean LayerNorm/GELU backward pass: measured faster
# on a GPU at 1, 4 and 16 vmapped models, slower at 64 and 256 (benchmarks/RESULTS.md, "Layer options").
LEAN_NORM_GELU_MAX_RUNS = 16


def uses_lean_norm_gelu(config: Config, runs: int = 1) -> bool:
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
    return jax.default_backend() != "cpu" and runs <= LEAN_NORM_GELU_MAX_RUNS


def layer_dtypes(config: Config):
    """``(layers, last layers)`` dtypes of ``config.activation_dtype`` for :func:`mamp_jax.nn.activations`
    (``None``: float32, or the same as the other layers)."""
    kind = config.activation_dtype.removesuffix("_hidden")
    layers = None if kind == "float32" else jnp.dtype(kind)
    last = jnp.dtype(jnp.float32) if config.activation_dtype.endswith("_hidden") else None
    return layers, last


def runs_per_device(n_runs: int, n_devices: int) -> int:
    """How many of ``n_runs`` models the busiest of ``n_devices`` trains (a sharded fit pads the runs)."""
    return -(-n_runs // n_devices)


def make_trainer(config: Config, dim: int, *, runs: int = 1) -> Trainer:
    """The training functions of ``config`` for ``dim``-dimensional data; ``runs``: how many models one
    device trains at once (only the ``"auto"`` choices of ``defer_weight_grads`` and ``lean_norm_gelu``
    depend on it)."""
    # "auto" settings resolved for this many models per device; the Trainer keeps the config as given.
    method = make_method(config.replace(lean_norm_gelu="on" if uses_lean_norm_gelu(config, runs) else "off"), dim)
    optimizer = make_optimizer(config)
    deferred = uses_deferred_grads(config, runs)
    grad_fn = (tape.deferred_grad if deferred else functools.partial(jax.grad, has_aux=True))(method.loss)
    half = config.activation_dtype.startswith("float16")
    scaled_grad_fn = jax.grad(loss_scaling.scaled(method.loss), has_aux=True)

    def init(key, data) -> TrainState:
        k_init, k_train = jax.random.split(key)
        net = method.model.init(k_init, stats_from_dataset(data)).net
        zero = jnp.zeros((), jnp.int32)
        scale = loss_scaling.init(config.loss_scale) if half else None
        return TrainState(net, optimizer.init(net), k_train, zero, net, worst(), zero, scale)

    algorithm = MATMUL_ALGORITHMS[config.matmul_precision]
    if config.matmul_precision == "bfloat16_emulated":
        grad_fn = round_dot_operands(grad_fn)
    layers_dtype, last_layer_dtype = layer_dtypes(config)

    def one_step(state: TrainState, data, low: bool):
        # low: a step at config.activation_dtype (its float32 tail, see low_precision_chunks, has low=False).
        key, k_loss = jax.random.split(state.key)
        dtype = layers_dtype if low else None
        # bfloat16 layers already multiply bfloat16 operands (Config allows no other matmul precision with them).
        matmuls = None if dtype is not None else algorithm
        # The precision and the layers' dtype are read when the networks are traced, so the contexts cover
        # forward and backward.
        scaling = half and low  # float16 layers' loss scale (their float32 tail needs none)
        args = (stats_from_dataset(data), k_loss, data, state.step)
        with (jax.default_matmul_precision(matmuls) if matmuls else contextlib.nullcontext(),
              nn.activations(dtype, last_layer_dtype)):
            if scaling:
                grads, logs = scaled_grad_fn(state.net, state.loss_scale.scale, *args)
                grads, finite = loss_scaling.unscale(grads, state.loss_scale.scale)
            else:
                grads, logs = grad_fn(state.net, *args)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.net)
        net = optax.apply_updates(state.net, updates)
        scale = state.loss_scale
        if scaling:  # an overflowed gradient leaves the model and the optimizer as they were
            net, opt_state = jax.tree.map(lambda new, old: jnp.where(finite, new, old), (net, opt_state),
                                          (state.net, state.opt_state))
            scale = loss_scaling.update(scale, finite, config.loss_scale_period)
        return state._replace(net=net, opt_state=opt_state, key=key, step=state.step + 1, loss_scale=scale), logs

    def run(state: TrainState, data, n_iterations: int, low: bool = True):
        return jax.lax.scan(lambda s, _: one_step(s, data, low), state, None, length=n_iterations)

    def select(state: TrainState, data) -> TrainState:
        if not config.select_every:
            return state._replace(best_net=state.net, best_step=state.step)
        new = score(method.model, Params(state.net, stats_from_dataset(data)), data, config)
        keep_new = better(new, state.best_score)
        pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(keep_new, x, y), a, b)
        return state._replace(best_net=pick(state.net, state.best_net), best_score=pick(new, state.best_score),
                              best_step=jnp.where(keep_new, state.step, state.best_step))

    def params(state: TrainState, data) -> Params:
        return Params(state.best_net, stats_from_dataset(data))

    def run_and_select(state, data, n_iterations: int, low: bool = True):
        """``n_iterations`` steps, then checkpoint selection; ``low=False``: at float32 whatever
        ``config.activation_dtype`` (the tail of a mixed-precision fit, :func:`low_precision_chunks`)."""
        state, logs = run(state, data, n_iterations, low)
        return select(state, data), logs

    def train(key, data):
        # One lax.scan over the selection rounds of each precision (a traced Python loop would copy the step
        # into the graph once per round), then the remainder.
        state = init(key, data)
        chunk = config.select_every or config.chunk
        n_rounds, rest = divmod(config.iterations, chunk)
        n_low = low_precision_chunks(config)
        parts = []
        for low, rounds in ((True, min(n_low, n_rounds)), (False, n_rounds - min(n_low, n_rounds))):
            if rounds:
                state, logs = jax.lax.scan(lambda s, _, low=low: run_and_select(s, data, chunk, low), state, None,
                                           length=rounds)
                parts.append(jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), logs))
        if rest:
            state, tail = run_and_select(state, data, rest, n_low > n_rounds)
            parts.append(tail)
        logs = jax.tree.map(lambda *xs: jnp.concatenate(xs), *parts) if len(parts) > 1 else parts[0]
        return params(state, data), logs

    return Trainer(init, run_and_select, select, train, params, method, config, one_step)


def chunk_program(trainer: Trainer, n_iterations: int, low: bool = True, data_axis: int | None = None,
                  groups: int = 1) -> Callable:
    """``(states, data) -> (states, logs)``: ``trainer.run`` for ``n_iterations`` vmapped over the runs (the
    leading axis of ``states``, and of ``data`` when ``data_axis=0``); logs ``(n_runs, n_iterations)``.

    ``groups > 1`` splits the runs into that many groups (as even as the count allows) whose steps are traced
    side by side in one loop body: independent chains of kernels, each half (a third, ...) the size, that a
    GPU's CUDA graph with concurrent regions can run at once, filling the gaps between one chain's dependent
    kernels (``Config.run_groups``). Each run computes what it would in one vmapped group, up to the float
    rounding of a smaller batch.
    """
    if groups <= 1:
        return _over_runs(lambda s, d: trainer.run(s, d, n_iterations, low), data_axis)
    step = jax.vmap(lambda s, d: trainer.step(s, d, low), in_axes=(0, data_axis))
    select = jax.vmap(trainer.select, in_axes=(0, data_axis))

    def program(states, data):
        n_runs = jax.tree.leaves(states)[0].shape[0]
        bounds = np.linspace(0, n_runs, min(groups, n_runs) + 1).round().astype(int)
        part = lambda tree, g: jax.tree.map(lambda a: a[bounds[g]:bounds[g + 1]], tree)  # noqa: E731
        datas = [part(data, g) if data_axis is not None else data for g in range(len(bounds) - 1)]

        def body(parts, _):
            out = [step(s, d) for s, d in zip(parts, datas)]  # traced once per group: the point is the copies
            return [o[0] for o in out], [o[1] for o in out]

        parts, logs = jax.lax.scan(body, [part(states, g) for g in range(len(bounds) - 1)], None,
                                   length=n_iterations)
        parts = [select(s, d) for s, d in zip(parts, datas)]
        join = lambda trees, axis: jax.tree.map(lambda *xs: jnp.concatenate(xs, axis), *trees)  # noqa: E731
        return join(parts, 0), jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), join(logs, 1))

    return program


def chunk_lengths(config: Config) -> list[int]:
    """Iterations per jitted chunk; with selection on, a chunk ends at every selection point."""
    chunk = config.select_every or config.chunk
    lengths = [chunk] * (config.iterations // chunk)
    if config.iterations % chunk:
        lengths.append(config.iterations % chunk)
    return lengths


def low_precision_chunks(config: Config) -> int:
    """How many of :func:`chunk_lengths` train at ``config.activation_dtype`` (the first ones); the others
    train at float32."""
    if config.activation_dtype == "float32":
        return 0
    lengths = chunk_lengths(config)
    ends = np.cumsum(lengths)
    return int(np.sum(ends <= config.activation_dtype_until * config.iterations + 1e-9))


def make_train(config: Config, data, *, runs: int = 1) -> Callable:
    """A pure ``train(key) -> (Params, logs)`` for ``data``; jit it, vmap it over keys (``runs``: the size
    of that vmap per device, see :func:`uses_deferred_grads`)."""
    trainer = make_trainer(config, data.goals.shape[-1], runs=runs)
    data = jax.tree.map(jnp.asarray, data)
    return lambda key: trainer.train(key, data)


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


def fit(config: Config, data, keys, *, data_axis: int | None = None, progress: bool = True,
        desc: str = "train", resume: Progress | None = None,
        on_chunk: Callable[[Progress], None] | None = None, devices=None) -> FitResult:
    """Trains one model per key, all in one vmapped program, in chunks of ``config.chunk`` iterations.

    Args:
        data: a :class:`~mamp_jax.data.Dataset`; with ``data_axis=0`` a stack of datasets of equal
            shapes, one per key (e.g. all LASA shapes trained at once).
        keys: ``(n_runs,)`` PRNG keys.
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
    from tqdm.auto import tqdm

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
    with tqdm(total=config.iterations, initial=sum(chunks[:done]), desc=desc, disable=not progress,
              unit="it") as bar:
        for n in chunks[done:]:
            new_state, logs = compiled(n, done < n_low)(state, data)
            logs = to_host(logs)  # (gathered from every process in a multi-process run)
            if first is None:
                first = time.perf_counter() - start
            if not (all(np.isfinite(v).all() for v in logs.values()) and bool(_all_finite(new_state.net))):
                raise _fault(logs, Progress(state, done, history), sum(chunks[:done]))
            state, done = new_state, done + 1
            history = {name: np.concatenate([history[name], v], axis=1) if name in history else v
                       for name, v in logs.items()}
            bar.update(n)
            bar.set_postfix({k: f"{float(np.mean(v[:, -1])):.4g}" for k, v in logs.items()})
            if on_chunk is not None:
                on_chunk(Progress(state, done, history))
    seconds = time.perf_counter() - start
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


def fit_method(config: Config, data, keys, *, data_axis: int | None = None, progress: bool = True,
               desc: str = "train", resume: Progress | None = None,
               on_chunk: Callable[[Progress], None] | None = None, devices=None) -> FitResult:
    """:func:`fit` for any method: one model per key, returned as params of
    :func:`mamp_jax.methods.build_model`.

    For ``stacked_condor`` every run's per-goal models are trained together with all the others
    (vmapped over runs x goals) and regrouped: net leaves ``(n_runs, n_goals, ...)``.
    """
    if config.method != "stacked_condor":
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


def _over_runs(fn, data_axis):
    return jax.vmap(fn, in_axes=(0, data_axis))


def _single_run(fn, data_axis):
    """Like :func:`_over_runs` for one run: strips the run axis, calls ``fn``, puts the axis back."""

    def wrapped(runs, data):
        out = fn(jax.tree.map(lambda a: a[0], runs), data)
        return jax.tree.map(lambda a: a[None], out)

    return wrapped


def seed_keys(seed: int, n_seeds: int):
    """``(n_seeds,)`` keys: seed ``s`` of a sweep always gets the same key, whatever ``n_seeds`` is."""
    return jax.vmap(lambda s: jax.random.key(s))(jnp.arange(seed, seed + n_seeds))
