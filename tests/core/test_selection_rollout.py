"""Checkpoint selection rolls the grid and the demonstrations out as one batch: the same score as
rolling each set out alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.methods import build_model
from mamp_jax.model import stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.rollout import final_state, rollout
from mamp_jax.selection import _score_grid_apart, joint_rollout, score


def _spiral_step(x):
    """A contracting spiral, different per row, so that a mixed-up row or step count shows."""
    rotation = jnp.array([[0.99, -0.05], [0.05, 0.99]])
    return x @ rotation.T * 0.995


@pytest.mark.parametrize("grid_steps, record_steps, demo_steps", [(40, 10, 25), (10, 10, 40), (0, 5, 5), (10, 25, 40),
                                                                   (30, 0, 30)])
def test_joint_rollout_equals_each_set_rolled_out_alone(grid_steps, record_steps, demo_steps):
    grid = jax.random.uniform(jax.random.key(0), (9, 2), minval=-1, maxval=1)
    demo_starts = jax.random.uniform(jax.random.key(1), (3, 2), minval=-1, maxval=1)
    grid_end, recorded, demo_end = joint_rollout(_spiral_step, grid, demo_starts, grid_steps, record_steps,
                                                 demo_steps)
    np.testing.assert_allclose(grid_end, final_state(_spiral_step, grid, grid_steps), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(recorded, rollout(_spiral_step, demo_starts, record_steps)[1:], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(demo_end, final_state(_spiral_step, demo_starts, demo_steps), rtol=1e-6, atol=1e-7)
    assert recorded.shape == (record_steps, 3, 2)


def test_joint_rollout_refuses_more_recorded_than_rolled_out_steps():
    with pytest.raises(ValueError, match="record_steps=6"):
        joint_rollout(_spiral_step, jnp.zeros((2, 2)), jnp.zeros((1, 2)), 3, 6, 5)


@pytest.mark.parametrize("method, spec", [("condor", "lasa:Sshape"),
                                          ("multi_condor", "synthetic:two_goals?n_points=60")])
def test_selection_score_equals_the_score_of_separate_rollouts(tiny_config, method, spec):
    extra = dict(n_goals=2, latent_dynamics="gaussian") if method == "multi_condor" else {}
    config = tiny_config.replace(method=method, select_grid=5, select_steps=80, select_points=20, **extra)
    data = prepare_spec(spec, config)
    model = build_model(config, 2)
    params = model.init(jax.random.key(3), stats_from_dataset(data.dataset))
    step = lambda z: model.step_normalized(params, z)
    joint = jax.jit(lambda p: score(model, p, data, config))(params)
    apart = jax.jit(lambda p: _score_grid_apart(model, p, data, config, step))(params)
    assert float(joint.failures) == float(apart.failures)
    np.testing.assert_allclose(float(joint.error), float(apart.error), rtol=1e-5)
    assert float(joint.error) > 0.0
