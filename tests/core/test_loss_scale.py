"""float16 layers (Config.activation_dtype="float16") and their dynamic loss scale (mamp_jax.loss_scale)."""

import jax
import jax.numpy as jnp
import pytest

from mamp_jax import loss_scale, nn
from mamp_jax.config import Config, preset
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import make_trainer


def test_the_scale_halves_on_an_overflow_and_doubles_after_a_good_period():
    state = loss_scale.init(8.0)
    for _ in range(2):
        state = loss_scale.update(state, jnp.bool_(True), period=3)
    assert float(state.scale) == 8.0 and int(state.good_steps) == 2
    state = loss_scale.update(state, jnp.bool_(True), period=3)  # the third good step in a row
    assert float(state.scale) == 16.0 and int(state.good_steps) == 0
    state = loss_scale.update(state, jnp.bool_(False), period=3)
    assert float(state.scale) == 8.0 and int(state.good_steps) == 0 and int(state.skipped) == 1
    for _ in range(5):  # never below 1
        state = loss_scale.update(state, jnp.bool_(False), period=3)
    assert float(state.scale) == 1.0 and int(state.skipped) == 6


def test_scaling_and_unscaling_give_the_gradient_back_and_flag_an_overflow():
    loss = lambda w, x: (jnp.sum((w * x) ** 2), {"n": x.size})  # noqa: E731
    w, x = jnp.linspace(-1.0, 1.0, 5), jnp.arange(5.0)
    ref, _ = jax.grad(loss, has_aux=True)(w, x)
    grads, aux = jax.grad(loss_scale.scaled(loss), has_aux=True)(w, jnp.float32(1024.0), x)
    assert aux == {"n": 5}
    unscaled, finite = loss_scale.unscale(grads, jnp.float32(1024.0))
    assert bool(finite) and jnp.array_equal(unscaled, ref)  # a power of two: exact
    _, finite = loss_scale.unscale({"a": grads, "b": jnp.array([jnp.inf])}, jnp.float32(2.0))
    assert not bool(finite)


def _gradient_error(method, spec, dtype, scale):
    config = preset("tiny", method).replace(n_goals=1 if method == "condor" else 2)
    data = jax.tree.map(jnp.asarray, prepare_spec(spec, config).dataset)
    m = make_method(config, data.demos.shape[-1])
    stats = stats_from_dataset(data)
    net = m.model.init(jax.random.key(0), stats).net

    def grad(dtype, scale):
        loss = make_method(config, data.demos.shape[-1], nn.Layers(dtype)).loss

        def f(net):
            return loss(net, stats, jax.random.key(1), data, 3)[0] * scale
        return jax.jit(jax.grad(f))(net)

    flat = lambda t: jnp.concatenate([x.ravel() for x in jax.tree.leaves(t)])  # noqa: E731
    ref = flat(grad(None, 1.0))
    return float(jnp.linalg.norm(flat(grad(dtype, scale)) / scale - ref) / jnp.linalg.norm(ref))


@pytest.mark.slow
def test_float16_layers_with_a_loss_scale_are_closer_to_float32_than_bfloat16_layers():
    # float16 keeps 11 significant bits, bfloat16 8; without the scale the loss's small cotangents fall into
    # float16's subnormals (measured at the tiny size: 1.6 % with 2^15, 2.5 % unscaled, bf16 layers 10.8 %).
    scaled = _gradient_error("condor", "lasa:Sshape", jnp.float16, 2.0**15)
    unscaled = _gradient_error("condor", "lasa:Sshape", jnp.float16, 1.0)
    bf16 = _gradient_error("condor", "lasa:Sshape", jnp.bfloat16, 1.0)
    assert 0 < scaled < 0.8 * unscaled and scaled < 0.3 * bf16, (scaled, unscaled, bf16)


def _train(overrides, iterations=20):
    config = preset("tiny", "condor").replace(iterations=iterations, select_every=0, **overrides)
    data = jax.tree.map(jnp.asarray, prepare_spec("lasa:Sshape", config).dataset)
    trainer = make_trainer(config, 2)
    state = trainer.init(jax.random.key(0), data)
    return state, jax.jit(lambda s: trainer.run(s, data, iterations))(state)


def test_an_overflowing_step_is_skipped_and_the_scale_comes_down():
    start, (state, logs) = _train({"activation_dtype": "float16", "loss_scale": 2.0**40}, iterations=40)
    # 2^40 overflows float16 at once: those steps change nothing and halve the scale, until it fits.
    skipped = int(state.loss_scale.skipped)
    assert 5 < skipped < 35 and float(state.loss_scale.scale) == 2.0 ** (40 - skipped)
    assert int(state.step) == 40 and bool(jnp.all(jnp.isfinite(logs["loss"])))
    trained = jax.tree.leaves(state.net)
    assert any(not jnp.array_equal(a, b) for a, b in zip(trained, jax.tree.leaves(start.net)))  # later steps train


def test_float16_training_tracks_float32():
    _, (half, logs) = _train({"activation_dtype": "float16"}, iterations=40)
    _, (_, ref_logs) = _train({}, iterations=40)
    assert int(half.loss_scale.skipped) == 0 and float(half.loss_scale.scale) == 2.0**15
    first, last = float(ref_logs["loss"][0]), float(ref_logs["loss"][-1])
    assert last < 0.5 * first  # it trains, and float16 follows it closely
    assert abs(float(logs["loss"][-1]) - last) < 0.05 * last, (float(logs["loss"][-1]), last)


@pytest.mark.slow  # two trainings; float16 against float32 runs by default
def test_other_precisions_keep_their_state_and_float16_validates():
    float32_state, _ = _train({}, iterations=1)
    assert float32_state.loss_scale is None  # no new arrays: older training checkpoints still resume
    half_state, _ = _train({"activation_dtype": "float16_hidden"}, iterations=1)
    assert len(jax.tree.leaves(half_state)) == len(jax.tree.leaves(float32_state)) + 3
    with pytest.raises(ValueError, match="loss_scale=1000.0"):
        Config(activation_dtype="float16", loss_scale=1000.0)
    with pytest.raises(ValueError, match="remat='bfloat16'"):
        Config(activation_dtype="float16", remat="bfloat16")
    with pytest.raises(ValueError, match="matmul_precision='bfloat16'"):
        Config(activation_dtype="float16", matmul_precision="bfloat16")
    with pytest.raises(ValueError, match="loss_scale_period=0"):
        Config(loss_scale_period=0)


@pytest.mark.slow
def test_fit_reports_the_skipped_steps_of_each_run():
    from mamp_jax.training import fit, seed_keys

    config = preset("tiny", "condor").replace(iterations=40, chunk=20, select_every=0)
    data = prepare_spec("lasa:Sshape", config).dataset
    half = fit(config.replace(activation_dtype="float16", loss_scale=2.0**40), data, seed_keys(0, 2), progress=False)
    assert half.skipped_steps.shape == (2,) and all(5 < int(n) < 35 for n in half.skipped_steps)
    assert fit(config, data, seed_keys(0, 2), progress=False).skipped_steps is None
