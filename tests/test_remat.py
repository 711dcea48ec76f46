"""Rematerialised rollout steps (Config.remat): the same loss and gradient, fewer stored activations."""

import jax
import jax.numpy as jnp
import pytest

from mamp_jax.config import preset
from mamp_jax.methods import make_method
from mamp_jax.model import stats_from_dataset
from mamp_jax.pipeline import prepare_spec
from mamp_jax.train import uses_deferred_grads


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
    ("multi_condor", 2, {}),
    ("multi_condor", 2, {"shared_rollout": False}),
    ("multi_condor_bc", 2, {}),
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


def test_remat_turns_the_tape_off_and_refuses_it_on():
    config = preset("tiny", "multi_condor").replace(remat="step")
    assert not uses_deferred_grads(config, runs=1)
    with pytest.raises(ValueError, match="remat='step' with defer_weight_grads='on'"):
        config.replace(defer_weight_grads="on")
    with pytest.raises(ValueError, match="remat='every'"):
        config.replace(remat="every")
