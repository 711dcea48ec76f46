"""Goals as exact equilibria (``goal_equilibria="anchored"``): the decoded velocity minus a bump-weighted copy of
the velocity decoded at each goal."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.model import anchor_weights, make_model, stats_from_dataset

GOALS = jnp.array([[-0.5, 0.0], [0.5, 0.1], [0.0, 0.8]])


def test_each_weight_is_one_at_its_goal_zero_at_the_others_and_outside_its_radius():
    w = anchor_weights(GOALS, GOALS, radius=10.0)  # capped at half the closest pair's distance
    np.testing.assert_array_equal(np.asarray(w), np.eye(3))
    rho = 0.5 * float(jnp.linalg.norm(GOALS[1] - GOALS[2]))  # the closest pair
    outside = GOALS[2] + jnp.array([rho * 1.001, 0.0])
    inside = GOALS[2] + jnp.array([rho * 0.5, 0.0])
    assert float(anchor_weights(outside, GOALS, 10.0)[2]) == 0.0
    assert float(anchor_weights(inside, GOALS, 10.0)[2]) == pytest.approx((1 - 0.25) ** 2)
    # One goal: the radius as given.
    assert float(anchor_weights(jnp.array([0.15, 0.0]), GOALS[:1] * 0, 0.2)[0]) == pytest.approx((1 - 0.5625) ** 2)
    # Flat at the goal: the weight's gradient vanishes there.
    grad = jax.grad(lambda z: anchor_weights(z, GOALS, 0.2)[1])(GOALS[1])
    np.testing.assert_array_equal(np.asarray(grad), 0.0)


@pytest.fixture(scope="module")
def models(tiny_config, two_goal_data):
    config = tiny_config.replace(method="multi_condor", n_goals=2, latent_dynamics="gaussian")
    stats = stats_from_dataset(two_goal_data.dataset)
    learned = make_model(config.replace(goal_equilibria="learned"), 2)
    anchored = make_model(config.replace(goal_equilibria="anchored", anchor_radius=0.3), 2)
    params = learned.init(jax.random.key(0), stats)  # untrained: the learned field is nowhere near 0 at a goal
    return learned, anchored, params


def test_every_goal_is_an_equilibrium_of_the_anchored_step(models):
    learned, anchored, params = models
    goals = params.stats.goals
    before = np.linalg.norm(np.asarray(learned.velocity_normalized(params, goals)), axis=-1)
    after = np.linalg.norm(np.asarray(anchored.velocity_normalized(params, goals)), axis=-1)
    assert np.all(before > 1e-3)
    assert np.all(after <= 1e-6 * np.maximum(before, 1.0))
    np.testing.assert_allclose(anchored.step_normalized(params, goals), goals, atol=1e-6)


def test_the_anchored_jacobian_at_a_goal_is_the_learned_one_and_far_away_nothing_changes(models):
    learned, anchored, params = models
    goal = params.stats.goals[0]
    jac = lambda m: jax.jacobian(lambda z: m.velocity_normalized(params, z))(goal)  # noqa: E731
    np.testing.assert_allclose(jac(anchored), jac(learned), rtol=1e-4, atol=1e-6)
    far = params.stats.goals + jnp.array([0.31, 0.0])  # beyond the 0.3 radius of every goal
    assert np.all(np.asarray(anchor_weights(far, params.stats.goals, 0.3)) == 0.0)
    np.testing.assert_array_equal(np.asarray(anchored.velocity_normalized(params, far)),
                                  np.asarray(learned.velocity_normalized(params, far)))


def test_bad_anchor_settings_are_refused(tiny_config):
    with pytest.raises(ValueError, match="goal_equilibria"):
        tiny_config.replace(goal_equilibria="exact")
    with pytest.raises(ValueError, match="anchor_radius"):
        tiny_config.replace(anchor_radius=0.0)


def test_a_run_saved_before_the_option_keeps_the_learned_field(tmp_path, tiny_config):
    import json

    from mamp_jax.config import Config

    saved = json.loads(tiny_config.replace(goal_equilibria="anchored").to_json())
    del saved["goal_equilibria"]
    assert Config.from_dict(saved).goal_equilibria == "learned"
    assert Config.from_dict({**saved, "goal_equilibria": "anchored"}).goal_equilibria == "anchored"
