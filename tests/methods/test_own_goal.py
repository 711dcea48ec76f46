"""own_goal_pct: does each demonstration's reproduction end at that demonstration's goal? held_own_goal_pct
and basin_pct: does that goal keep it, and does any grid start end there?"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mamp_jax.evaluate import evaluate, evaluate_one, summarize
from mamp_jax.methods import build_model
from mamp_jax.metrics.grid import classify_ends
from mamp_jax.model import Params, Stats, goals_data_units, stats_from_dataset
from mamp_jax.prepared import prepare_spec


def _nearest(points, goals):
    return np.argmin(np.linalg.norm(points[:, None] - goals[None], axis=-1), axis=-1)


def test_reproductions_are_scored_against_their_own_demos_goal(tiny_config):
    config = tiny_config.replace(n_goals=2, method="multi_condor", latent_dynamics="gaussian")
    two_goal_data = prepare_spec("synthetic:two_goals?n_points=60", config)
    model = build_model(config, 2)
    stats = stats_from_dataset(two_goal_data.dataset)
    params = jax.vmap(lambda k: model.init(k, stats))(jax.random.split(jax.random.key(0), 2))
    demos = np.asarray(two_goal_data.demos, np.float32)
    settings = dict(grid=4, grid_steps=5, threshold=0.5)
    ev = evaluate(model, params, demos, two_goal_data.lengths, **settings)
    goals = np.asarray(goals_data_units(stats))
    ends = np.asarray(ev.reproductions)[:, :, -1]  # (runs, demos, dim)
    expected = np.stack([_nearest(e, goals) == _nearest(demos[:, -1], goals) for e in ends])
    np.testing.assert_array_equal(np.asarray(ev.reached_own_goal), expected)
    np.testing.assert_allclose(summarize(ev)["own_goal_pct"]["per_seed"], 100.0 * expected.mean(axis=1), rtol=1e-6)

    # Demos whose last point sits at the goal their reproduction did not reach: none reached its own goal.
    wrong = demos.copy()
    missed = 1 - _nearest(ends[0], goals)  # two goals: the other one
    wrong[:, -1] = goals[missed]
    first = jax.tree.map(lambda a: a[:1], params)
    ev_wrong = evaluate(model, first, wrong, two_goal_data.lengths, **settings)
    assert goals.shape == (2, 2) and not np.any(np.asarray(ev_wrong.reached_own_goal))
    assert summarize(ev_wrong)["own_goal_pct"]["mean"] == 0.0


class _DriftModel(NamedTuple):
    """A field that slows down near goal A = (-0.5, 0) but flows on to goal B = (0.5, 0): every start ends
    at B, so nothing is spurious while A holds nothing (normalised units = data units here)."""

    dim: int = 2

    def step_normalized(self, params, z):
        return z + 0.01 * (jnp.array([0.5, 0.0]) - z)


def test_a_goal_the_field_flows_past_is_reached_but_not_held_and_has_no_basin():
    goals = jnp.array([[-0.5, 0.0], [0.5, 0.0]])
    box = jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0])
    stats = Stats(x_min=box[0], x_max=box[1], vel_min=-jnp.ones(2), vel_max=jnp.ones(2), goals=goals)
    # Two 5-point demonstrations ending at A and at B; their reproductions move 0.01 per step at most.
    demos = jnp.stack([jnp.linspace(jnp.array([-0.52, 0.0]), goals[0], 5),
                       jnp.linspace(jnp.array([0.52, 0.0]), goals[1], 5)])
    ev = evaluate_one(_DriftModel(), Params(net=None, stats=stats), demos, jnp.array([5, 5]), grid=10,
                      grid_steps=600, threshold=0.1)
    np.testing.assert_array_equal(np.asarray(ev.reached_own_goal), [True, True])
    np.testing.assert_array_equal(np.asarray(ev.held_own_goal), [False, True])
    assert float(ev.grid.spurious_pct) == 0.0
    np.testing.assert_allclose(np.asarray(ev.grid.basin_pct(2)), [0.0, 100.0])

    metrics = summarize(jax.tree.map(lambda a: a[None], ev))
    assert metrics["own_goal_pct"]["mean"] == 100.0 and metrics["held_own_goal_pct"]["mean"] == 50.0
    assert metrics["min_basin_pct"]["per_seed"] == [0.0]
    assert metrics["basin_pct"]["per_seed"] == [[0.0, 100.0]]


def test_basin_shares_count_only_starts_that_end_at_a_goal():
    starts = jnp.zeros((4, 2))
    ends = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.05], [3.0, 3.0]])  # the last one is spurious
    result = classify_ends(starts, ends, jnp.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]), threshold=0.1)
    np.testing.assert_allclose(np.asarray(result.basin_pct(3)), [25.0, 50.0, 0.0])
    batched = jax.tree.map(lambda a: jnp.stack([a, a]), result)  # run axes in front
    assert batched.basin_pct(3).shape == (2, 3)


def test_checkpoint_selection_counts_demonstrations_a_goal_does_not_hold(tiny_config):
    from mamp_jax.selection import score

    goals = jnp.array([[-0.5, 0.0], [0.5, 0.0]])
    stats = Stats(x_min=-jnp.ones(2), x_max=jnp.ones(2), vel_min=-jnp.ones(2), vel_max=jnp.ones(2), goals=goals)
    demos = jnp.stack([jnp.linspace(jnp.array([-0.52, 0.0]), goals[0], 5),
                       jnp.linspace(jnp.array([0.52, 0.0]), goals[1], 5)])

    class Data(NamedTuple):
        demos: jnp.ndarray
        lengths: jnp.ndarray

    config = tiny_config.replace(select_grid=4, select_steps=600, select_points=5, threshold=0.1)
    params, data = Params(net=None, stats=stats), Data(demos, jnp.array([5, 5]))
    grid_only = score(_DriftModel(), params, data, config.replace(select_held=False))
    with_held = score(_DriftModel(), params, data, config)
    assert float(grid_only.failures) == 0.0  # every grid start ends at goal B: the grid sees nothing wrong
    assert float(with_held.failures) == 1.0  # the demo of goal A is not held there
    assert float(with_held.error) == float(grid_only.error)
