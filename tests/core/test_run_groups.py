"""Config.run_groups: the vmapped runs split into groups traced side by side train the same models."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numerics import assert_close_to_scale

from mamp_jax.training import chunk_program, fit, make_trainer, seed_keys


def _assert_same_fit(a, b):
    # The same models, computed by programs that fuse and sum differently: equal to float32 rounding
    # grown over the training's iterations, judged against each tensor's scale.
    assert_close_to_scale(b.params.net, a.params.net, rel=1e-4)
    assert a.logs.keys() == b.logs.keys()
    for k in a.logs:
        assert a.logs[k].shape == b.logs[k].shape
        assert_close_to_scale(b.logs[k], a.logs[k], rel=1e-4, err_msg=k)
    np.testing.assert_array_equal(a.selected_step, b.selected_step)


@pytest.mark.slow
@pytest.mark.parametrize("n_runs, groups", [(3, 2), (2, 5)])
def test_grouped_runs_train_the_models_of_one_vmapped_group(tiny_config, two_goal_data, n_runs, groups):
    config = tiny_config.replace(iterations=40, chunk=20, select_every=20, select_grid=4, select_steps=20)
    keys = seed_keys(0, n_runs)
    one = fit(config, two_goal_data.dataset, keys, progress=False)
    grouped = fit(config.replace(run_groups=groups), two_goal_data.dataset, keys, progress=False)
    _assert_same_fit(one, grouped)
    assert one.params.net["encoder"]["Dense_0"]["kernel"].shape[0] == n_runs


@pytest.mark.slow
def test_grouped_runs_split_stacked_datasets_with_their_runs(tiny_config):
    from mamp_jax.data.preprocess import stack_datasets
    from mamp_jax.prepared import prepare_spec

    config = tiny_config.replace(iterations=20, chunk=20, select_every=0)
    sets = [prepare_spec(f"synthetic:two_goals?n_points=60&seed={s}", config).dataset for s in range(3)]
    data = stack_datasets(sets)
    keys = seed_keys(0, 3)
    one = fit(config, data, keys, data_axis=0, progress=False)
    grouped = fit(config.replace(run_groups=2), data, keys, data_axis=0, progress=False)
    _assert_same_fit(one, grouped)


def test_the_grouped_program_has_one_step_copy_per_group(tiny_config, two_goal_data):
    trainer = make_trainer(tiny_config, 2, runs=4)
    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    states = jax.vmap(trainer.init, in_axes=(0, None))(seed_keys(0, 4), data)

    def dots(groups):
        text = jax.jit(chunk_program(trainer, 3, groups=groups)).lower(states, data).as_text()
        return text.count("dot_general")

    assert dots(2) > 1.5 * dots(1)  # two traced copies of the step (and of selection)
