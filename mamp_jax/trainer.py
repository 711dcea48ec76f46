"""Training as pure functions: ``lax.scan`` over iterations, ``vmap`` over seeds (and datasets).

``make_train(config, data)`` returns a pure ``train(key) -> (params, logs)``; ``jax.vmap(train)(keys)``
trains many seeds in one compiled call. :func:`make_trainer` gives the pieces (init, a chunk of steps,
checkpoint selection) that :func:`mamp_jax.training.fit` runs in jitted chunks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import loss_scale as loss_scaling
from . import nn, tape
from .config import Config
from .emulate import round_dot_operands
from .execution import Execution, resolve, with_matmul_precision
from .methods import Method, make_method
from .model import Params, stats_from_dataset
from .selection import Score, better, score, worst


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
    layers: nn.Layers  # how the networks of the low-precision steps compute (the "auto" options resolved)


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


def make_trainer(config: Config, dim: int, *, runs: int = 1, narrow: int = tape.NARROW,
                 execution: Execution | None = None) -> Trainer:
    """The training functions of ``config`` for ``dim``-dimensional data, built as ``execution`` says (the speed
    options resolved, :func:`mamp_jax.execution.resolve`; ``None``: resolved here for ``runs`` models per
    device on JAX's default backend); ``narrow``: the deferred-gradient tape's narrow-layer width
    (:data:`mamp_jax.tape.NARROW`).

    The speed options are composed around the loss here, never switched on inside the model: the networks'
    dtype and layer path as :class:`mamp_jax.nn.Layers`, deferred weight gradients as
    :func:`mamp_jax.tape.deferred_grad`, float16's loss scale as :func:`mamp_jax.loss_scale.scaled`, the matmul
    precision as :func:`mamp_jax.execution.with_matmul_precision`."""
    execution = resolve(config, runs=runs) if execution is None else execution
    low_layers = execution.layers
    # The layer options as resolved (the "auto" lean backward pass); the Trainer keeps the config as given.
    resolved = config.replace(lean_norm_gelu="on" if low_layers.lean_norm_gelu else "off")
    method = make_method(resolved, dim)  # float32: initialisation, selection and the float32 tail
    optimizer = make_optimizer(config)
    half = execution.loss_scaling

    def gradient(layers: nn.Layers) -> Callable:
        if execution.deferred_grads:  # float32 layers only (uses_deferred_grads)
            return tape.deferred_grad(lambda t: make_method(resolved, dim, layers.replace(tape=t)).loss, narrow)
        return jax.grad(make_method(resolved, dim, layers).loss, has_aux=True)

    # 16-bit layers already multiply 16-bit operands (Config allows no other matmul precision with them).
    full_grad = gradient(method.model.layers)
    if execution.emulated_matmuls:
        full_grad = round_dot_operands(full_grad)
    full_grad = with_matmul_precision(full_grad, execution.matmul_algorithm)
    if low_layers.dtype is None:
        low_grad = full_grad
    elif half:  # float16 layers' loss scale (their float32 tail needs none)
        low_grad = jax.grad(loss_scaling.scaled(make_method(resolved, dim, low_layers).loss), has_aux=True)
    else:
        low_grad = gradient(low_layers)

    def init(key, data) -> TrainState:
        k_init, k_train = jax.random.split(key)
        net = method.model.init(k_init, stats_from_dataset(data)).net
        zero = jnp.zeros((), jnp.int32)
        scale = loss_scaling.init(config.loss_scale) if half else None
        return TrainState(net, optimizer.init(net), k_train, zero, net, worst(), zero, scale)

    def one_step(state: TrainState, data, low: bool):
        # low: a step at config.activation_dtype (its float32 tail, see low_precision_chunks, has low=False).
        key, k_loss = jax.random.split(state.key)
        scaling = half and low
        args = (stats_from_dataset(data), k_loss, data, state.step)
        if scaling:
            grads, logs = low_grad(state.net, state.loss_scale.scale, *args)
            grads, finite = loss_scaling.unscale(grads, state.loss_scale.scale)
        else:
            grads, logs = (low_grad if low else full_grad)(state.net, *args)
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
        # A later checkpoint kept on a tie carries the lowest error of the tie, so that a chain of ties cannot
        # drift (each within the tolerance of the one before) away from the best imitation.
        tie = new.failures == state.best_score.failures
        kept = new._replace(error=jnp.where(tie, jnp.minimum(new.error, state.best_score.error), new.error))
        return state._replace(best_net=pick(state.net, state.best_net), best_score=pick(kept, state.best_score),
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

    return Trainer(init, run_and_select, select, train, params, method, config, one_step, low_layers)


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
