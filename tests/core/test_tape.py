"""Deferred weight gradients (mamp_jax.tape): the same gradient as jax.grad, on every CONDOR-family loss."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numerics import assert_close_to_scale, relative_error

from mamp_jax import nn, tape
from mamp_jax.config import preset
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.rollout import rollout
from mamp_jax.training import make_trainer, seed_keys, uses_deferred_grads


def _setup(method, spec, n_goals=1, **overrides):
    # 3-step windows: the tape's multi-step case at fewer unrolled kernels to compile than the preset's 5.
    config = preset("tiny", method).replace(n_goals=n_goals, **{"window": 3, **overrides})
    data = jax.tree.map(jnp.asarray, prepare_spec(spec, config).dataset)
    m = make_method(config, data.demos.shape[-1])
    net = m.model.init(jax.random.key(0), stats_from_dataset(data)).net
    return m, net, (stats_from_dataset(data), jax.random.key(1), data, 7)


def _tapped(m):
    """The loss of method ``m`` with its networks recording on a given tape."""
    return lambda t: make_method(m.model.config, m.model.dim, nn.Layers(tape=t)).loss


def _assert_same_gradient(got, ref):
    # The two backward passes sum in different orders: float32 rounding, amplified where the loss's
    # terms cancel (multi_condor_no_tf's gradient is ~1e-5 with entries near 5e-8), so the error is judged
    # against the whole gradient's norm, and each weight's against its own tensor's.
    assert relative_error(got, ref) < 5e-4
    assert_close_to_scale(got, ref, rel=1e-2)


@pytest.mark.parametrize("method,spec,n_goals,overrides", [
    ("condor", "synthetic:two_goals", 1, {}),
    ("multi_condor", "synthetic:two_goals", 2, {}),
    ("multi_condor", "synthetic:two_goals", 2, {"goal_equilibria": "anchored"}),
    pytest.param("multi_condor", "synthetic:three_goals", 3, {"shared_rollout": False, "stability_window": 3},
                 marks=pytest.mark.slow),
    ("multi_condor_stability_tf", "synthetic:two_goals", 2, {}),
    ("multi_condor_bc", "synthetic:two_goals", 2, {}),
    pytest.param("multi_condor_no_tf", "synthetic:two_goals", 2, {"adaptive_gains": False, "unroll": False},
                 marks=pytest.mark.slow),
])
def test_deferred_gradient_equals_autodiff(method, spec, n_goals, overrides):
    m, net, args = _setup(method, spec, n_goals, **overrides)
    g_ref, aux_ref = jax.jit(jax.grad(m.loss, has_aux=True))(net, *args)
    g_def, aux_def = jax.jit(tape.deferred_grad(_tapped(m)))(net, *args)
    assert jax.tree.structure(g_ref) == jax.tree.structure(g_def)
    _assert_same_gradient(g_def, g_ref)
    assert float(aux_ref["loss"]) == pytest.approx(float(aux_def["loss"]), rel=1e-5)  # summation order
    # Not vacuous: every weight has a non-zero gradient that the deferred pass had to supply.
    assert all(float(jnp.max(jnp.abs(g))) > 0 for g in jax.tree.leaves(g_def["encoder"]))


def test_deferred_gradient_under_vmap_over_seeds():
    m, net, (stats, _, data, step) = _setup("multi_condor", "synthetic:two_goals", 2)
    keys = seed_keys(0, 2)
    nets = jax.vmap(lambda k: m.model.init(k, stats).net)(keys)
    ref = jax.jit(jax.vmap(lambda n, k: jax.grad(m.loss, has_aux=True)(n, stats, k, data, step)[0]))(nets, keys)
    got = jax.jit(jax.vmap(lambda n, k: tape.deferred_grad(_tapped(m))(n, stats, k, data, step)[0]))(nets, keys)
    _assert_same_gradient(got, ref)


def test_tapped_networks_match_flax_modules():
    init, encode, decode, gains, _ = nn.build(32, 3, 16, 2, adaptive_gains=True)
    _, *tapped = nn.build(32, 3, 16, 2, adaptive_gains=True, layers=nn.Layers(tape=tape.Tape()))
    net = init(jax.random.key(3))
    x = jax.random.uniform(jax.random.key(4), (5, 2), minval=-1, maxval=1)
    y = encode(net, x)
    for fn, tapped_fn, arg in ((encode, tapped[0], x), (decode, tapped[1], y), (gains, tapped[2], y)):
        np.testing.assert_allclose(tapped_fn(net, arg), fn(net, arg), rtol=1e-5, atol=1e-6)


def test_a_tape_takes_no_low_precision_layers():
    with pytest.raises(ValueError, match="tape records float32 layers"):
        nn.Layers(jnp.bfloat16, tape=tape.Tape())


def test_tapped_layer_inside_lax_loop_is_an_error():
    init = nn.build(8, 2, 4, 4, adaptive_gains=False)[0]
    net = init(jax.random.key(0))

    def tapped_loss(t):
        encode = nn.build(8, 2, 4, 4, adaptive_gains=False, layers=nn.Layers(tape=t))[1]

        def loss(net, x):  # a scan over the encoder: its tap would be shared by all iterations
            def body(c, _):
                return encode(net, c), None
            return jnp.sum(jax.lax.scan(body, x, None, length=3)[0]), {}

        return loss

    with pytest.raises(Exception, match="(?i)tracer|tape"):
        tape.deferred_grad(tapped_loss)(net, jnp.ones((2, 4)))


def test_a_python_rollout_equals_the_scan():
    step = lambda x: 0.5 * x + 1.0
    x0 = jnp.array([[2.0, -2.0]])
    np.testing.assert_allclose(rollout(step, x0, 4, unroll="python"), rollout(step, x0, 4))
    text = str(jax.make_jaxpr(lambda x: rollout(step, x, 4, unroll="python"))(x0))
    assert "scan" not in text and "scan" in str(jax.make_jaxpr(lambda x: rollout(step, x, 4))(x0))


def test_a_tapped_model_rolls_out_in_python():
    config = preset("tiny", "multi_condor").replace(n_goals=2)
    assert make_method(config, 2).model.unroll(3) == 3
    assert make_method(config, 2, nn.Layers(tape=tape.Tape())).model.unroll(3) == "python"


def test_when_deferred_grads_are_used():
    base = preset("tiny", "multi_condor").replace(n_goals=2)
    assert uses_deferred_grads(base.replace(defer_weight_grads="on"))
    assert not uses_deferred_grads(base.replace(defer_weight_grads="off"))
    assert uses_deferred_grads(base) == (jax.default_backend() != "cpu")
    # auto: one model per device only (vmapped models are bandwidth-bound); "on" forces it for any count
    assert not uses_deferred_grads(base, runs=64)
    assert uses_deferred_grads(base.replace(defer_weight_grads="on"), runs=64)
    with pytest.raises(ValueError, match="runs"):
        uses_deferred_grads(base, runs=0)
    assert not uses_deferred_grads(preset("tiny", "stable_node").replace(n_goals=2, defer_weight_grads="on"))
    with pytest.raises(ValueError, match="defer_weight_grads"):
        base.replace(defer_weight_grads="always")


@pytest.mark.slow
def test_training_with_deferred_grads_follows_the_same_path():
    config = preset("tiny", "multi_condor").replace(n_goals=2, iterations=30, select_every=0, chunk=30)
    data = jax.tree.map(jnp.asarray, prepare_spec("synthetic:two_goals", config).dataset)
    nets = {}
    for mode in ("off", "on"):
        trainer = make_trainer(config.replace(defer_weight_grads=mode), 2)
        state = trainer.init(jax.random.key(0), data)
        state, logs = jax.jit(lambda s, t=trainer: t.run(s, data, 30))(state)
        nets[mode] = (state.net, np.asarray(logs["loss"]))
    assert relative_error(nets["on"][0], nets["off"][0]) < 1e-3
    np.testing.assert_allclose(nets["off"][1], nets["on"][1], rtol=1e-3)
    assert nets["on"][1][-1] < nets["on"][1][0]  # it trains


@pytest.mark.parametrize("shape", [(2, 300), (3, 64), (300, 2), (64, 4), (32, 32)])
def test_narrow_dense_equals_matmul_with_its_gradient(shape):
    """The elementwise form of 2-4-wide layers is the same function as ``x @ W``, forward and backward."""
    x = jax.random.normal(jax.random.key(0), (7, 5, shape[0]))
    w = jax.random.normal(jax.random.key(1), shape)
    g = jax.random.normal(jax.random.key(2), (7, 5, shape[1]))
    np.testing.assert_allclose(tape.narrow_matmul(x, w), x @ w, rtol=1e-5, atol=1e-5)
    vjp_ref = jax.vjp(lambda a, b: a @ b, x, w)[1](g)
    vjp_got = jax.vjp(tape.narrow_matmul, x, w)[1](g)
    for ref, got in zip(vjp_ref, vjp_got):
        np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)


def test_narrow_dense_leaves_no_matmul_in_the_program():
    """Not vacuous: a (.., 2) @ (2, 300) layer compiles without a dot, a 32 x 32 one with one."""
    x = jnp.ones((4, 2))
    hlo = lambda w: jax.jit(tape.narrow_matmul).lower(x if w.shape[0] == 2 else jnp.ones((4, 32)), w).as_text()
    assert "dot_general" not in hlo(jnp.ones((2, 300)))
    assert "dot_general" in hlo(jnp.ones((32, 32)))


def test_fit_tells_the_trainer_how_many_models_share_a_device(monkeypatch, tiny_config, two_goal_data):
    import mamp_jax.training as train_module

    seen = []

    class Stop(Exception):
        pass

    def spy(config, dim, *, runs=1):
        seen.append(runs)
        raise Stop

    monkeypatch.setattr(train_module, "make_trainer", spy)
    for n_runs in (1, 3):
        with pytest.raises(Stop):
            train_module.fit(tiny_config, two_goal_data.dataset, seed_keys(0, n_runs), progress=False)
    assert seen == [1, 3]
