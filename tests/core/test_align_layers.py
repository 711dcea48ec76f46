"""Config.align_layers: the networks on rows and widths padded to multiples of 8 compute the same function,
with the same parameter gradients, and every GEMM they trace has dimensions that are multiples of 8."""

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax import nn
from mamp_jax.config import Config, preset
from mamp_jax.model import config_layers, make_model, stats_from_dataset

WIDTH, LATENT = 20, 12  # neither a multiple of 8


def _networks(align, fold_bias=False, lean_norm_gelu=False, hidden=WIDTH, latent_dim=LATENT):
    """``at(dtype)``: the networks' ``(init, encode, decode, gains, beta)`` with these layer options at
    ``dtype`` (``None``: the float32 Flax modules)."""
    options = nn.Layers(align=align, fold_bias=fold_bias, lean_norm_gelu=lean_norm_gelu)
    return lambda dtype: nn.build(hidden=hidden, n_layers=3, latent_dim=latent_dim, dim=2, adaptive_gains=True,
                                  layers=options.replace(dtype=dtype))


def _forward(networks, dtype):
    _, encode, decode, gains, _ = networks(dtype)

    def run(net, x):
        y = encode(net, x)
        return y, decode(net, y), gains(net, y)

    return run


@pytest.mark.parametrize("fold_bias", [False, True])
@pytest.mark.parametrize("shape", [(13, 2), (3, 5, 2), pytest.param((2,), marks=pytest.mark.slow)])
def test_aligned_networks_compute_the_same_function_and_gradients(shape, fold_bias):
    plain, aligned = _networks(1), _networks(8, fold_bias)
    net = plain(None)[0](jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), shape)
    want = _forward(plain, jnp.float32)(net, x)
    got = _forward(aligned, jnp.float32)(net, x)
    for a, b in zip(want, got):
        assert a.shape == b.shape and b.dtype == jnp.float32
        assert float(jnp.max(jnp.abs(a))) > 0.05  # not a function of zeros
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)

    def summed(forward):
        return lambda net: sum(jnp.sum(jnp.sin(out)) for out in forward(net, x))

    grads_want = jax.grad(summed(_forward(plain, jnp.float32)))(net)
    grads_got = jax.grad(summed(_forward(aligned, jnp.float32)))(net)
    flat_want, flat_got = jax.tree.leaves(grads_want), jax.tree.leaves(grads_got)
    assert jax.tree.structure(grads_want) == jax.tree.structure(grads_got)
    for a, b in zip(flat_want, flat_got):
        assert a.shape == b.shape  # the gradients are of the unpadded parameters
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5 * float(jnp.max(jnp.abs(a))) + 1e-7)


def _dot_shapes(fn, *args):
    """The operand shapes of every dot_general in ``fn``'s jaxpr (sub-jaxprs included)."""
    shapes = []

    def visit(jaxpr):
        for eqn in jaxpr.eqns:
            if eqn.primitive.name == "dot_general":
                shapes.append(tuple(v.aval.shape for v in eqn.invars))
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                visit(sub)

    visit(jax.make_jaxpr(fn)(*args).jaxpr)
    return shapes


def test_aligned_float16_gemms_have_dimensions_that_are_multiples_of_8():
    plain, aligned = _networks(1), _networks(8)
    net = plain(None)[0](jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (250, 2))
    want = _forward(plain, jnp.float16)(net, x)
    got = _forward(aligned, jnp.float16)(net, x)
    for a, b in zip(want, got):  # float16 rounding, summed in another order: close, not equal
        np.testing.assert_allclose(b, a, rtol=2e-2, atol=2e-2 * float(jnp.max(jnp.abs(a))))
    loss = lambda net: sum(jnp.sum(out) for out in _forward(aligned, jnp.float16)(net, x))  # noqa: E731
    shapes = _dot_shapes(jax.grad(loss), net)
    assert len(shapes) >= 3 * 7  # 7 Dense layers forward, and two GEMMs each backward
    assert all(d % 8 == 0 for pair in shapes for shape in pair for d in shape), shapes
    plain_loss = lambda net: sum(jnp.sum(out) for out in _forward(plain, jnp.float16)(net, x))  # noqa: E731
    assert any(d % 8 for pair in _dot_shapes(jax.grad(plain_loss), net) for shape in pair for d in shape)


def _row_sums(fn, *args):
    """How many reduce_sum equations in ``fn``'s jaxpr (sub-jaxprs included) sum over leading (row) axes."""
    count = 0

    def visit(jaxpr):
        nonlocal count
        for eqn in jaxpr.eqns:
            if eqn.primitive.name == "reduce_sum" and 0 in eqn.params["axes"] and eqn.invars[0].aval.ndim > 1:
                count += 1
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                visit(sub)

    visit(jax.make_jaxpr(fn)(*args).jaxpr)
    return count


def test_folded_biases_take_their_gradient_from_the_gemm():
    """With fold_bias the backward pass has one column sum fewer per dense layer (8 in the three networks):
    the bias gradients come out of the weight-gradient GEMMs, whose dimensions stay multiples of 8."""
    aligned, folded = _networks(8), _networks(8, fold_bias=True)
    net = aligned(None)[0](jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (250, 2))

    def loss(networks):
        return lambda net: sum(jnp.sum(out) for out in _forward(networks, jnp.float16)(net, x))

    assert _row_sums(jax.grad(loss(aligned)), net) - _row_sums(jax.grad(loss(folded)), net) == 8
    shapes = _dot_shapes(jax.grad(loss(folded)), net)
    assert all(d % 8 == 0 for pair in shapes for shape in pair for d in shape), shapes
    np.testing.assert_allclose(jax.grad(loss(folded))(net)["encoder"]["Dense_0"]["bias"],
                               jax.grad(loss(aligned))(net)["encoder"]["Dense_0"]["bias"], rtol=2e-2, atol=0.5)


def test_folding_grows_no_width():
    """Layers of widths that are multiples of 8 have no padded column to hold the ones: they add their bias
    as usual, and every GEMM keeps the shape it has without fold_bias (only the 2-wide input is folded)."""
    build = lambda fold: _networks(8, fold, hidden=24, latent_dim=16)  # noqa: E731
    aligned, folded = build(False), build(True)
    net = aligned(None)[0](jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (250, 2))
    forward = lambda networks: lambda net: _forward(networks, jnp.float16)(net, x)  # noqa: E731
    assert _dot_shapes(forward(folded), net) == _dot_shapes(forward(aligned), net)
    for a, b in zip(forward(aligned)(net), forward(folded)(net)):
        np.testing.assert_allclose(b, a, rtol=2e-2, atol=2e-2 * float(jnp.max(jnp.abs(a))))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float16])
def test_lean_norm_gelu_backward_matches_autodiff(dtype):
    """The hand-written backward pass of GELU(LayerNorm(.)) (Config.lean_norm_gelu) gives autodiff's
    gradients: to float32 rounding at float32, and within float16's rounding at float16 (its backward
    arithmetic is float32, autodiff's float16)."""
    build = lambda lean: _networks(8, lean_norm_gelu=lean)  # noqa: E731
    composed, lean = build(False), build(True)
    net = composed(None)[0](jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (13, 2))

    def summed(networks):
        return lambda net: sum(jnp.sum(jnp.sin(out)) for out in _forward(networks, dtype)(net, x))

    value, grads = jax.value_and_grad(summed(composed))(net)
    lean_value, lean_grads = jax.value_and_grad(summed(lean))(net)
    # The same forward arithmetic, fused differently: equal to rounding.
    assert float(lean_value) == pytest.approx(float(value), rel=1e-6 if dtype == jnp.float32 else 1e-3)
    tol = 1e-5 if dtype == jnp.float32 else 5e-3
    for path, a in jax.tree_util.tree_leaves_with_path(grads):
        b = dict(jax.tree_util.tree_leaves_with_path(lean_grads))[path]
        assert float(jnp.max(jnp.abs(a))) > 0 or "bias" in str(path)
        np.testing.assert_allclose(b, a, rtol=tol, atol=tol * float(jnp.max(jnp.abs(a))) + 1e-7, err_msg=str(path))


def test_lean_norm_gelu_keeps_fewer_residuals():
    """What the backward pass keeps: the layer inputs and two numbers per row instead of autodiff's float32
    intermediates and the GELU's tanh."""
    build = lambda lean: _networks(8, lean_norm_gelu=lean)  # noqa: E731
    x = jax.random.normal(jax.random.key(1), (250, 2))

    def residual_bytes(networks):
        net = networks(None)[0](jax.random.key(0))
        vjp = jax.eval_shape(lambda n: jax.vjp(lambda n: sum(jnp.sum(o) for o in _forward(networks, jnp.float16)(n, x)),
                                               n)[1], net)
        return sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(vjp))

    assert residual_bytes(build(True)) < 0.6 * residual_bytes(build(False))


def test_lean_norm_gelu_auto_is_on_for_few_models_on_a_gpu(monkeypatch, tiny_config, two_goal_data):
    """"auto": the lean backward pass for up to 16 models per device on a GPU (where it was measured faster),
    autodiff's for more vmapped models and on CPUs; the trainer's networks trace the one it chose."""
    from mamp_jax.training import LEAN_NORM_GELU_MAX_RUNS, make_trainer, uses_lean_norm_gelu

    with pytest.raises(ValueError, match="lean_norm_gelu='true'"):
        Config(lean_norm_gelu="true")
    assert Config().lean_norm_gelu == "auto"
    # a config saved when it was a bool still loads
    assert [Config.from_dict({"lean_norm_gelu": v}).lean_norm_gelu for v in (True, False)] == ["on", "off"]
    assert not uses_lean_norm_gelu(Config(), runs=1)  # the tests' CPU
    assert uses_lean_norm_gelu(Config(lean_norm_gelu="on"), runs=64)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert LEAN_NORM_GELU_MAX_RUNS == 16
    assert [uses_lean_norm_gelu(Config(), runs=n) for n in (1, 4, 16, 17, 64)] == [True] * 3 + [False] * 2
    assert not uses_lean_norm_gelu(Config(lean_norm_gelu="off"), runs=1)
    with pytest.raises(ValueError, match="runs: 0"):
        uses_lean_norm_gelu(Config(), runs=0)

    config = tiny_config.replace(activation_dtype="float16", hidden=20, latent_dim=12)
    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)

    def traces_lean(runs):  # the trainer's networks at its 16-bit layers (the gradient inlines custom_vjp's)
        trainer = make_trainer(config, 2, runs=runs)
        model = make_model(config, 2, trainer.layers)
        params = model.init(jax.random.key(0), stats_from_dataset(data))
        return "custom_vjp_call" in str(jax.make_jaxpr(lambda p: model.step_normalized(p, data.demos[0, :5]))(params))

    assert traces_lean(1) and traces_lean(16) and not traces_lean(17)


def test_outside_mixed_precision_the_networks_are_the_flax_modules():
    """Evaluation (float32 layers) runs the Flax modules even with align_layers: the padded path is for the
    16-bit training step only."""
    aligned = _networks(8)(None)
    net = aligned[0](jax.random.key(0))
    x = jnp.ones((13, 2))
    shapes = _dot_shapes(lambda n: aligned[1](n, x), net)
    assert shapes and all(lhs[0] == 13 for lhs, _ in shapes)  # 13 rows, not padded to 16


def test_config_passes_align_layers_to_the_model(two_goal_data):
    with pytest.raises(ValueError, match="align_layers=0"):
        Config(align_layers=0)
    config = preset("tiny").replace(align_layers=8, hidden=20, latent_dim=12)
    model = make_model(config, 2, config_layers(config, jnp.float32))
    plain = make_model(config.replace(align_layers=1), 2, config_layers(config.replace(align_layers=1), jnp.float32))
    params = plain.init(jax.random.key(0), stats_from_dataset(two_goal_data.dataset))
    z = jax.random.uniform(jax.random.key(1), (10, 2), minval=-1, maxval=1)
    np.testing.assert_allclose(model.step_normalized(params, z), plain.step_normalized(params, z), atol=1e-6)
    shapes = _dot_shapes(lambda p: model.step_normalized(p, z), params)
    assert shapes and all(d % 8 == 0 for pair in shapes for shape in pair for d in shape)



@pytest.fixture(scope="module")
def float16_fit(tiny_config, two_goal_data):
    """``fit(**changes)``: two float16 runs of a small Multi-Condor, and the unaligned baseline, trained once."""
    from mamp_jax.training import fit, seed_keys

    config = tiny_config.replace(iterations=40, chunk=20, select_every=0, activation_dtype="float16",
                                 hidden=20, latent_dim=12)
    assert config.align_layers == 8 and config.fold_bias  # the defaults
    keys, data = seed_keys(0, 2), two_goal_data.dataset
    return (lambda **changes: fit(config.replace(**changes), data, keys, progress=False),
            fit(config.replace(align_layers=1), data, keys, progress=False))


@pytest.mark.slow
@pytest.mark.parametrize("lean_norm_gelu", ["off", "on"])
def test_float16_training_with_aligned_layers_follows_the_unaligned_one(float16_fit, lean_norm_gelu):
    """The same iterations: float16 rounding in another summation order only, so the losses stay close,
    and the trained parameters keep their unpadded shapes."""
    train, plain = float16_fit
    aligned = train(align_layers=8, lean_norm_gelu=lean_norm_gelu)
    assert jax.tree.map(jnp.shape, aligned.params) == jax.tree.map(jnp.shape, plain.params)
    assert np.all(np.isfinite(aligned.logs["loss"]))
    np.testing.assert_allclose(aligned.logs["loss"][:, :5], plain.logs["loss"][:, :5], rtol=2e-2)
    np.testing.assert_allclose(aligned.logs["loss"][:, -5:].mean(), plain.logs["loss"][:, -5:].mean(), rtol=0.1)
    assert aligned.logs["loss"][:, -5:].mean() < aligned.logs["loss"][:, :5].mean()
