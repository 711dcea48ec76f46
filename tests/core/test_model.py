"""The model's pure functions: latent field stability, saturation, composition with jax transforms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax import dynamics, losses
from mamp_jax.model import make_model, stats_from_dataset


@pytest.fixture(scope="module")
def model_and_params(tiny_config, two_goal_data):
    model = make_model(tiny_config, 2)
    params = model.init(jax.random.key(0), stats_from_dataset(two_goal_data.dataset))
    return model, params


def test_latent_goal_is_a_stable_equilibrium(model_and_params):
    model, params = model_and_params
    y_goal = model.latent_goals(params)[0]
    np.testing.assert_allclose(model.latent_field(params, y_goal), 0.0, atol=1e-6)
    # Jacobian of the Euler map y + f(y) at the goal: all eigenvalues strictly inside the unit circle.
    jac = jax.jacobian(lambda y: y + model.latent_field(params, y))(y_goal)
    radius = np.max(np.abs(np.linalg.eigvals(np.asarray(jac))))
    assert radius < 1.0


def test_single_attractor_contracts_towards_goal():
    y = jnp.array([[2.0, -1.0], [0.5, 0.5]])
    goal = jnp.array([1.0, 1.0])
    gains = jnp.full_like(y, 0.1)
    y_next = y + dynamics.single_attractor(y, goal[None], gains)
    assert np.all(np.linalg.norm(y_next - goal, axis=-1) < np.linalg.norm(y - goal, axis=-1))


def test_bounded_gains_respect_limits():
    raw = jnp.linspace(0.0, 1.0, 11)
    g = dynamics.bounded_gains(raw, 0.01, 0.0997)
    assert float(g.min()) == pytest.approx(0.01) and float(g.max()) == pytest.approx(0.0997)


def test_saturation_keeps_states_in_the_box(model_and_params, rng):
    model, params = model_and_params
    # Scale the decoder output up so unsaturated steps would leave the box.
    wild = params._replace(stats=params.stats._replace(vel_min=params.stats.vel_min * 500,
                                                      vel_max=params.stats.vel_max * 500))
    z = jnp.asarray(rng.uniform(-1, 1, (512, 2)), jnp.float32)
    unsaturated = z + model.velocity_normalized(wild, z)
    assert float(jnp.max(jnp.abs(unsaturated))) > 1.0
    z_next = model.step_normalized(wild, z)
    assert float(jnp.max(jnp.abs(z_next))) <= 1.0 + 1e-6


def test_policy_composes_with_jit_vmap_grad(model_and_params, rng):
    model, params = model_and_params
    x = jnp.asarray(rng.uniform(-10, 90, (16, 2)), jnp.float32)
    batched = model.policy(params, x)
    mapped = jax.jit(jax.vmap(model.policy, in_axes=(None, 0)))(params, x)
    np.testing.assert_allclose(batched, mapped, rtol=1e-5, atol=1e-4)
    # Gradient of a user objective through a 5-step rollout, w.r.t. the start and the weights.
    def objective(net, x0):
        p = params._replace(net=net)
        for _ in range(5):
            x0 = model.policy(p, x0)
        return jnp.sum(x0 ** 2)

    g_net, g_x = jax.jit(jax.grad(objective, argnums=(0, 1)))(params.net, x[0])
    assert np.all(np.isfinite(np.asarray(g_x))) and float(jnp.abs(g_x).sum()) > 0
    leaves = jax.tree.leaves(g_net)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in leaves)
    assert sum(float(jnp.abs(a).sum()) for a in leaves) > 0


def test_velocity_matches_policy_difference(model_and_params, rng):
    model, params = model_and_params
    x = jnp.asarray(rng.uniform(0, 100, (8, 2)), jnp.float32)
    np.testing.assert_allclose(model.velocity(params, x), model.policy(params, x) - x, rtol=1e-5, atol=1e-4)


def test_contrastive_loss_terms():
    a = jnp.zeros((4, 3))
    far = jnp.ones((4, 3))
    assert float(losses.contrastive(a, a, far, margin=0.1)) == 0.0  # matched and separated
    assert float(losses.contrastive(a, far, far, margin=0.1)) > 0.0  # not matched
    assert float(losses.contrastive(a, a, a + 0.01, margin=0.1)) > 0.0  # not separated by the margin


def test_triplet_loss_sign():
    a = jnp.zeros((4, 2))
    assert float(losses.triplet(a, a + 0.01, a + 1.0, margin=1e-4)) == 0.0
    assert float(losses.triplet(a, a + 1.0, a + 0.01, margin=1e-4)) > 0.0


def test_imitation_is_zero_for_a_perfect_step():
    t = jnp.arange(6.0)
    windows = jnp.stack([jnp.stack([t * 0.1, -t * 0.05], -1)] * 3)  # (3, 6, 2), constant velocity
    perfect = lambda x: x + jnp.array([0.1, -0.05])
    wrong = lambda x: x + jnp.array([0.1, 0.0])
    assert float(losses.imitation(perfect, windows)) == pytest.approx(0.0, abs=1e-10)
    assert float(losses.imitation(wrong, windows)) > 1e-4
    assert float(losses.imitation(wrong, windows, unroll=True)) == pytest.approx(
        float(losses.imitation(wrong, windows, unroll=1)))


def test_shared_rollout_computes_the_same_loss(tiny_config, two_goal_data):
    """Batching the stability starts into the imitation rollout changes speed, not arithmetic."""
    from mamp_jax.methods import make_method
    from mamp_jax.model import stats_from_dataset

    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    stats = stats_from_dataset(data)
    for kind in ("contrastive", "triplet"):
        config = tiny_config.replace(stability_loss=kind, stability_window=3)
        shared = make_method(config, 2)
        separate = make_method(config.replace(shared_rollout=False), 2)
        net = shared.model.init(jax.random.key(0), stats).net
        key = jax.random.key(5)
        _, a = shared.loss(net, stats, key, data)
        _, b = separate.loss(net, stats, key, data)
        for name in ("imitation", "stability"):
            np.testing.assert_allclose(a[name], b[name], rtol=1e-5, atol=1e-9)
        assert float(a["stability"]) > 0 and float(a["imitation"]) > 0


def test_latent_step_margin_fades_at_the_goal():
    """At a latent equilibrium the capped margin asks for no separation; far from it, the full margin."""
    y = jnp.zeros((2, 4, 3))  # (horizon + 1, batch, latent): a task state that does not move
    at_goal = jnp.zeros((2, 4, 3))  # the latent system does not move either
    moving = jnp.stack([jnp.zeros((4, 3)), jnp.ones((4, 3))])  # the latent system takes a large step
    assert float(losses.stability(y, at_goal, "contrastive", 0.1, latent_step_margin=False)) > 0
    assert float(losses.stability(y, at_goal, "contrastive", 0.1, latent_step_margin=True)) == pytest.approx(
        0.0, abs=1e-10)
    # Far from the goal the cap is the fixed margin: the capped and fixed losses agree.
    np.testing.assert_allclose(losses.stability(y, moving, "contrastive", 0.1, latent_step_margin=True),
                               losses.stability(y, moving, "contrastive", 0.1, latent_step_margin=False))
