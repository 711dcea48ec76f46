"""StableNODE baseline: invertible coupling map, exact Lyapunov decrease, goals as stable equilibria."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax.config import preset
from mamp_jax.methods import make_method
from mamp_jax.methods.stable_node import corrected_field
from mamp_jax.model import Params, stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import fit_method, seed_keys


@pytest.fixture(scope="module")
def setup():
    config = preset("tiny", "stable_node").replace(n_goals=2, iterations=30, chunk=30)
    prepared = prepare_spec("synthetic:two_goals?n_points=60", config)
    method = make_method(config, 2)
    stats = stats_from_dataset(jax.tree.map(jnp.asarray, prepared.dataset))
    params = method.model.init(jax.random.key(0), stats)
    # Randomise every weight so the bijection is far from the identity it starts as.
    leaves, tree = jax.tree.flatten(params.net)
    keys = jax.random.split(jax.random.key(1), len(leaves))
    net = jax.tree.unflatten(tree, [leaf + 0.3 * jax.random.normal(k, leaf.shape) for leaf, k in zip(leaves, keys)])
    return config, method, prepared, Params(net, stats)


def test_coupling_map_is_a_bijection(setup, rng):
    config, _, _, params = setup
    from mamp_jax.methods.stable_node import Coupling

    flow = Coupling(2, config.flow_layers, config.flow_hidden)
    variables = {"params": params.net["flow"]}
    z = jnp.asarray(rng.uniform(-1, 1, (256, 2)), jnp.float32)
    x = flow.apply(variables, z)
    assert float(jnp.max(jnp.abs(x - z))) > 1e-2  # far from the identity it starts as
    # A float32 round trip through the flow's layers (|x| up to ~4): about 1e-5, a wrong inverse 1e-1.
    np.testing.assert_allclose(flow.apply(variables, x, method=Coupling.inverse), z, atol=5e-5)
    jac = jax.vmap(jax.jacobian(lambda v: flow.apply(variables, v)))(z)
    assert np.all(np.linalg.det(np.asarray(jac)) > 0)  # orientation-preserving, never singular


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), alpha=st.floats(1e-3, 1.0))
def test_correction_enforces_exponential_decrease(seed, alpha):
    rng = np.random.default_rng(seed)
    f, grad_v = (jnp.asarray(rng.normal(size=3), jnp.float32) for _ in range(2))
    v = jnp.float32(abs(rng.normal()) + 0.1)
    out = corrected_field(f, grad_v, v, alpha=alpha, s=1e-3, eps=0.0, delta=0.0)
    lyapunov = float(jnp.dot(grad_v, f) + alpha * v)
    if lyapunov <= 0:
        np.testing.assert_allclose(out, f)  # the nominal field already decreases V fast enough
    else:
        np.testing.assert_allclose(float(jnp.dot(grad_v, out)), -alpha * float(v), rtol=1e-4, atol=1e-5)


def test_goals_are_equilibria_and_v_decreases_exponentially_everywhere(setup, rng):
    config, method, _, params = setup
    model = method.model
    from mamp_jax.methods.stable_node import make_lyapunov

    lyapunov = make_lyapunov(config, 2)
    goals = model.latent_goals(params)
    for goal in goals:
        np.testing.assert_allclose(model.latent_field(params, goal[None])[0], 0.0, atol=1e-7)
        assert float(lyapunov(params, goal, goals)) == 0.0
    # Along the corrected field, dV/dt <= -alpha V at every state (not only near the goals).
    x = jnp.concatenate([jnp.asarray(rng.uniform(-1.5, 1.5, (300, 2)), jnp.float32),
                         goals[0] + jnp.asarray(rng.normal(size=(100, 2)) * 1e-2, jnp.float32)])
    velocity = model.latent_field(params, x)
    v, grad_v = jax.vmap(jax.value_and_grad(lyapunov, argnums=1), in_axes=(None, 0, None))(params, x, goals)
    rate = jnp.sum(grad_v * velocity, axis=-1)
    assert np.all(np.asarray(rate) <= -config.lyapunov_rate * np.asarray(v) * (1 - 1e-3) + 1e-7)
    assert np.all(np.asarray(v) >= 0)


@pytest.mark.slow
def test_stable_node_trains_as_a_neural_ode_and_evaluates(setup):
    config, _, prepared, _ = setup
    result = fit_method(config, prepared.dataset, seed_keys(0, 2), progress=False)
    loss = result.logs["imitation"]
    assert loss.shape == (2, 30) and np.all(np.isfinite(loss))
    assert np.mean(loss[:, -5:]) < np.mean(loss[:, :5])  # it learns


@pytest.mark.slow
def test_fixed_step_solve_matches_diffeqsolve_and_its_gradient(setup):
    """The training ODE's fixed scan of Tsit5 steps gives diffrax.diffeqsolve's states at t = 1..n (dt0 = 1)
    and the same gradient, unrolled or not, and compiles to no loop of unknown trip count."""
    import re

    import diffrax

    from mamp_jax.methods.stable_node import fixed_step_solve

    _, method, _, params32 = setup
    model = method.model
    n = 6

    def ours(p, unroll=1):
        y0 = model.encode_normalized(p, jnp.array([[0.3, -0.5], [-0.8, 0.1], [0.6, 0.7]], p.stats.goals.dtype))
        return fixed_step_solve(lambda x: model.latent_field(p, x), y0, n, unroll=unroll)

    def reference(p):
        y0 = model.encode_normalized(p, jnp.array([[0.3, -0.5], [-0.8, 0.1], [0.6, 0.7]], p.stats.goals.dtype))
        term = diffrax.ODETerm(lambda t, x, args: model.latent_field(p, x))
        return diffrax.diffeqsolve(term, diffrax.Tsit5(), t0=0.0, t1=float(n), dt0=1.0, y0=y0,
                                   saveat=diffrax.SaveAt(ts=jnp.arange(1, n + 1, dtype=y0.dtype)),
                                   max_steps=n + 1).ys

    # In float64: the gradient through these randomised maps (far from the identity, near the correction's
    # singular saddles) is so ill-conditioned that float32 rounding alone moves it by a few %.
    with jax.enable_x64(True):
        params = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating)
                              else a, params32)
        # Jitted: op by op, diffrax's solve and its gradient dispatch thousands of small programs.
        want = jax.jit(reference)(params)
        assert want.shape == (n, 3, 2) and want.dtype == jnp.float64
        assert float(jnp.max(jnp.abs(want[-1] - want[0]))) > 1e-3  # it moves
        np.testing.assert_allclose(jax.jit(ours)(params), want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(jax.jit(lambda p: ours(p, True))(params), want, rtol=1e-12, atol=1e-12)
        grad = lambda f: jax.jit(jax.grad(lambda net: jnp.sum(f(Params(net, params.stats)) ** 2)))(params.net)
        for a, b in zip(jax.tree.leaves(grad(ours)), jax.tree.leaves(grad(reference))):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(b))))
    params = params32
    np.testing.assert_allclose(jax.jit(ours)(params), jax.jit(reference)(params), rtol=1e-5, atol=1e-6)  # float32

    def loops(f):  # trip counts of the compiled program's while loops (None: unknown)
        text = jax.jit(f).lower(params).compile().as_text()
        return [(re.findall(r'known_trip_count":\{"n":"(\d+)"', line) or [None])[0]
                for line in text.splitlines() if " while(" in line]

    assert None in loops(reference)  # diffeqsolve's step loop
    assert loops(ours) == [str(n)] and loops(lambda p: ours(p, True)) == []
