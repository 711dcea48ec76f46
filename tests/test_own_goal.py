"""own_goal_pct: does each demonstration's reproduction end at that demonstration's goal?"""

import jax
import numpy as np

from mamp_jax.evaluate import evaluate, summarize
from mamp_jax.methods import build_model
from mamp_jax.model import goals_data_units, stats_from_dataset
from mamp_jax.pipeline import prepare_spec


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
