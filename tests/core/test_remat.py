"""Rematerialised rollout steps (Config.remat): the same loss and gradient, fewer stored activations; or all
of them stored in bfloat16 (the same loss, a gradient within bf16 rounding)."""

import jax
import jax.numpy as jnp
import pytest

from mamp_jax.config import preset
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import uses_deferred_grads


def _loss_and_grad(method, n_goals, remat, **overrides):
    config = preset("tiny", method).replace(n_goals=n_goals, remat=remat, window=4, **overrides)
    data = jax.tree.map(jnp.asarray, prepare_spec("synthetic:two_goals", config).dataset)
    m = make_method(config, data.demos.shape[-1])
    stats = stats_from_dataset(data)
    net = m.model.init(jax.random.key(0), stats).net
    fn = jax.jit(jax.value_and_grad(m.loss, has_aux=True))
    (loss, _), grad = fn(net, stats, jax.random.key(1), data, 3)
    hlo = fn.lower(net, stats, jax.random.key(1), data, 3).as_text()
    return float(loss), grad, hlo


def _max_rel_error(a, b):
    errors = jax.tree.map(lambda x, y: float(jnp.max(jnp.abs(x - y)) / (jnp.max(jnp.abs(x)) + 1e-20)), a, b)
    return max(jax.tree.leaves(errors))


@pytest.mark.parametrize("method,n_goals,overrides", [
    ("condor", 1, {}),
    ("condor", 1, {"goal_equilibria": "anchored"}),
    pytest.param("multi_condor", 2, {}, marks=pytest.mark.slow),
    pytest.param("multi_condor", 2, {"shared_rollout": False}, marks=pytest.mark.slow),
    pytest.param("multi_condor_bc", 2, {}, marks=pytest.mark.slow),
])
@pytest.mark.parametrize("remat", ["step", "dots"])
def test_remat_gives_the_same_loss_and_gradient(method, n_goals, overrides, remat):
    loss_ref, grad_ref, hlo_ref = _loss_and_grad(method, n_goals, "off", **overrides)
    loss, grad, hlo = _loss_and_grad(method, n_goals, remat, **overrides)
    assert loss == pytest.approx(loss_ref, rel=1e-6)
    assert _max_rel_error(grad_ref, grad) < 1e-4
    # Not vacuous: the forward pass is recomputed in the backward one, behind an optimisation barrier (which
    # keeps XLA from merging the recomputation back into the stored forward values).
    assert "optimization_barrier" not in hlo_ref and "optimization_barrier" in hlo
    assert all(float(jnp.max(jnp.abs(g))) > 0 for g in jax.tree.leaves(grad["encoder"]))


@pytest.mark.parametrize("method,n_goals,overrides", [
    ("condor", 1, {}),
    ("multi_condor", 2, {}),
    pytest.param("multi_condor", 2, {"shared_rollout": False}, marks=pytest.mark.slow),
])
def test_bfloat16_storage_keeps_the_loss_and_rounds_only_the_gradient(method, n_goals, overrides):
    loss_ref, grad_ref, hlo_ref = _loss_and_grad(method, n_goals, "off", **overrides)
    loss, grad, hlo = _loss_and_grad(method, n_goals, "bfloat16", **overrides)
    assert loss == pytest.approx(loss_ref, rel=1e-6)  # the forward pass is float32 as before
    flat = lambda t: jnp.concatenate([x.ravel() for x in jax.tree.leaves(t)])  # noqa: E731
    error = float(jnp.linalg.norm(flat(grad) - flat(grad_ref)) / jnp.linalg.norm(flat(grad_ref)))
    # bf16 keeps 8 mantissa bits (relative rounding up to 2^-9 = 0.2 %); through the rollout's backward pass
    # the whole gradient moves by a few percent at most (measured: 2.9 % for condor, 0.4 % for multi_condor;
    # bfloat16 layers: 16 % and 1.2 %; without the shared rollout less, since more of the loss is outside
    # the steps), and not by nothing.
    assert 0 < error < 5e-2, error
    assert "bf16" not in hlo_ref and "bf16" in hlo  # the activations cross from one pass to the other in bf16


def test_bfloat16_storage_keeps_the_parameters_and_other_dtypes_as_they_are():
    from mamp_jax.methods.condor import stored_in_bfloat16

    def fn(params, z):
        return jnp.tanh(z @ params["w"]) * params["scale"] + z.astype(jnp.float16).astype(jnp.float32).sum()

    params = {"w": jnp.linspace(-1.0, 1.0, 12).reshape(3, 4), "scale": jnp.float32(2.0)}
    z = jnp.linspace(0.1, 0.9, 6).reshape(2, 3)
    out, pullback = jax.vjp(stored_in_bfloat16(fn), params, z)
    assert jnp.array_equal(out, fn(params, z))
    g_ref = jax.grad(lambda p, x: fn(p, x).sum(), argnums=(0, 1))(params, z)
    g = pullback(jnp.ones_like(out))
    assert all(a.dtype == b.dtype for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g_ref)))
    assert _max_rel_error(g_ref, g) < 1e-2
    # Under vmap (seeds) and jit, as training runs it.
    batched = jax.jit(jax.vmap(jax.grad(lambda p, x: stored_in_bfloat16(fn)(p, x).sum())))
    stacked = jax.tree.map(lambda a: jnp.stack([a, 2 * a]), params)
    grads = batched(stacked, jnp.stack([z, z]))
    assert grads["w"].shape == (2, 3, 4) and bool(jnp.all(jnp.isfinite(grads["w"])))


def test_remat_turns_the_tape_off_and_refuses_it_on(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")  # where "auto" would turn it on for one model
    assert uses_deferred_grads(preset("tiny", "multi_condor"), runs=1)
    config = preset("tiny", "multi_condor").replace(remat="step")
    assert not uses_deferred_grads(config, runs=1)
    with pytest.raises(ValueError, match="remat='step' with defer_weight_grads='on'"):
        config.replace(defer_weight_grads="on")
    with pytest.raises(ValueError, match="remat='bfloat16' with defer_weight_grads='on' .its own backward"):
        preset("tiny", "multi_condor").replace(remat="bfloat16", defer_weight_grads="on")
    assert not uses_deferred_grads(preset("tiny", "multi_condor").replace(remat="bfloat16"), runs=1)
    with pytest.raises(ValueError, match="remat='every'"):
        config.replace(remat="every")
