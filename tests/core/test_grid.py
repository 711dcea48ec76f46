"""The spurious-attractor grid on analytic fields whose answer is known."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.metrics.grid import classify_ends, end_and_next_states, end_states, grid_points


def test_grid_points_cover_the_box():
    pts = grid_points(5, 2)
    assert pts.shape == (25, 2)
    np.testing.assert_allclose(pts.min(0), [-1, -1])
    np.testing.assert_allclose(pts.max(0), [1, 1])
    assert len(np.unique(np.asarray(pts), axis=0)) == 25
    assert grid_points(4, 3).shape == (64, 3)


def test_contracting_field_has_no_spurious_attractor():
    step = lambda x: 0.9 * x  # converges to the origin from everywhere
    starts = grid_points(20, 2)
    ends = end_states(step, starts, 200)
    result = classify_ends(starts, ends, jnp.zeros((1, 2)), threshold=1e-3)
    assert float(result.spurious_pct) == 0.0
    assert float(result.mean_goal_distance) < 1e-6


def test_unlisted_attractor_is_reported_as_spurious():
    # Two stable points at x = +-0.5; only +0.5 is declared a goal -> the left half is spurious.
    def step(x):
        target = jnp.stack([jnp.where(x[..., 0] > 0, 0.5, -0.5), jnp.zeros_like(x[..., 1])], axis=-1)
        return x + 0.2 * (target - x)

    starts = grid_points(10, 2)  # no start on x = 0
    ends = end_states(step, starts, 300)
    goal = jnp.array([[0.5, 0.0]])
    result = classify_ends(starts, ends, goal, threshold=0.01)
    assert float(result.spurious_pct) == pytest.approx(50.0)
    np.testing.assert_array_equal(np.asarray(result.spurious), np.asarray(starts[:, 0] < 0))
    # With both goals declared, nothing is spurious and each start reaches its side's goal.
    both = classify_ends(starts, ends, jnp.array([[-0.5, 0.0], [0.5, 0.0]]), threshold=0.01)
    assert float(both.spurious_pct) == 0.0
    np.testing.assert_array_equal(np.asarray(both.nearest_goal), np.asarray(starts[:, 0] > 0).astype(int))


def test_batched_lax_map_equals_one_vmap():
    step = lambda x: x + 0.1 * jnp.tanh(-x) + 0.01 * jnp.sin(3 * x[..., ::-1])
    starts = grid_points(13, 2)  # 169 starts: not a multiple of the batch
    full = end_states(step, starts, 50)
    batched = jax.jit(lambda s: end_states(step, s, 50, batch_size=32))(starts)
    np.testing.assert_allclose(full, batched, rtol=1e-6, atol=1e-6)


def test_grid_evaluation_compiles_once_per_shape(tiny_config, two_goal_data):
    """A second evaluation of other parameters of the same shapes reuses the compiled program."""
    import jax

    from mamp_jax.evaluate import _compiled_evaluate, evaluate
    from mamp_jax.methods import build_model
    from mamp_jax.model import stats_from_dataset

    config = tiny_config.replace(n_goals=2, method="multi_condor", latent_dynamics="gaussian")
    model = build_model(config, 2)
    stats = stats_from_dataset(two_goal_data.dataset)
    params = jax.vmap(lambda k: model.init(k, stats))(jax.random.split(jax.random.key(0), 2))
    other = jax.vmap(lambda k: model.init(k, stats))(jax.random.split(jax.random.key(1), 2))
    settings = dict(grid=8, grid_steps=20, threshold=0.5)
    first = evaluate(model, params, two_goal_data.demos, two_goal_data.lengths, **settings)
    second = evaluate(model, other, two_goal_data.demos, two_goal_data.lengths, **settings)
    compiled = _compiled_evaluate(model, 8, 20, 0.5, None, 1, False)
    assert compiled._cache_size() == 1
    assert not np.allclose(np.asarray(first.grid.ends), np.asarray(second.grid.ends))  # other params, other ends
    # Starts marked at the edge are trapped spurious ones whose ends lie on the workspace box.
    g = first.grid
    at_edge, spurious = np.asarray(g.at_edge), np.asarray(g.spurious)
    assert not np.any(at_edge & ~spurious) and not np.any(at_edge & np.asarray(g.still_moving))
    lo, hi = np.asarray(stats.x_min), np.asarray(stats.x_max)
    ends = np.asarray(g.ends)
    on_box = np.any(np.isclose(ends, lo, atol=1e-3 * (hi - lo)) | np.isclose(ends, hi, atol=1e-3 * (hi - lo)), -1)
    assert np.all(on_box[at_edge])
    from mamp_jax.evaluate import summarize
    np.testing.assert_allclose(summarize(first)["spurious_edge_pct"]["per_seed"], 100.0 * at_edge.mean(-1))


def test_spurious_ends_are_told_apart_as_trapped_or_still_moving():
    # An equilibrium at x = -0.5 that is not a goal traps the left half. The right half drifts slowly to
    # the goal at +0.5 and is still on its way after 20 steps: spurious by distance, but still moving.
    def step(x):
        target = jnp.stack([jnp.where(x[..., 0] > 0, 0.5, -0.5), jnp.zeros_like(x[..., 1])], axis=-1)
        rate = jnp.where(x[..., :1] > 0, 0.01, 0.5)
        return x + rate * (target - x)

    starts = grid_points(10, 2)
    ends = end_states(step, starts, 20)
    goal = jnp.array([[0.5, 0.0]])
    result = classify_ends(starts, ends, goal, threshold=0.01, next_ends=jax.vmap(step)(ends))
    left = np.asarray(starts[:, 0] < 0)
    far_right = ~left & (np.linalg.norm(np.asarray(ends - goal), axis=-1) > 0.01)
    assert far_right.sum() > 0  # the slow half has starts that have not arrived
    np.testing.assert_array_equal(np.asarray(result.spurious), left | far_right)
    np.testing.assert_array_equal(np.asarray(result.still_moving), far_right)
    assert float(result.still_moving_pct) == pytest.approx(100.0 * far_right.mean())
    # A tolerance above the slow half's speed counts it as trapped too; without next_ends nothing is known.
    strict = classify_ends(starts, ends, goal, threshold=0.01, next_ends=jax.vmap(step)(ends),
                           moving_tolerance=1.0)
    assert not np.any(np.asarray(strict.still_moving))
    assert np.isnan(float(classify_ends(starts, ends, goal, threshold=0.01).still_moving_pct))


def test_diverged_end_is_spurious_and_not_still_moving():
    ends = jnp.array([[jnp.nan, 0.0], [0.0, 0.0]])
    result = classify_ends(ends, ends, jnp.zeros((1, 2)), threshold=0.1, next_ends=ends + 1.0)
    np.testing.assert_array_equal(np.asarray(result.spurious), [True, False])
    np.testing.assert_array_equal(np.asarray(result.still_moving), [False, False])


def test_spurious_ends_held_on_the_box_edge_are_marked_at_edge():
    # Left of x = -0.5 the field points up out of the box: the saturated step holds those starts on the top
    # edge. Between -0.5 and 0 an equilibrium at (-0.25, 0) inside the box traps them; the right half
    # reaches the goal at (0.5, 0).
    def step(x):
        up = jnp.broadcast_to(jnp.array([0.0, 0.05]), x.shape)
        inner = 0.3 * (jnp.array([-0.25, 0.0]) - x)
        to_goal = 0.3 * (jnp.array([0.5, 0.0]) - x)
        v = jnp.where(x[..., :1] < -0.5, up, jnp.where(x[..., :1] < 0, inner, to_goal))
        return x + jnp.clip(v, -1.0 - x, 1.0 - x)

    starts = grid_points(12, 2)
    ends = end_states(step, starts, 200)
    goal = jnp.array([[0.5, 0.0]])
    box = (-jnp.ones(2), jnp.ones(2))
    result = classify_ends(starts, ends, goal, threshold=0.01, next_ends=jax.vmap(step)(ends), box=box)
    x = np.asarray(starts[:, 0])
    np.testing.assert_array_equal(np.asarray(result.spurious), x < 0)
    np.testing.assert_array_equal(np.asarray(result.at_edge), x < -0.5)
    assert float(result.at_edge_pct) == pytest.approx(100.0 * np.mean(x < -0.5))
    np.testing.assert_allclose(np.asarray(result.ends)[x < -0.5, 1], 1.0)
    # A coordinate with infinite bounds has no edge; without a box nothing is known.
    free = lambda low, high: np.asarray(classify_ends(starts, ends, goal, threshold=0.01,  # noqa: E731
                                                      next_ends=jax.vmap(step)(ends), box=(low, high)).at_edge)
    np.testing.assert_array_equal(free(jnp.array([-jnp.inf, -1.0]), jnp.array([jnp.inf, 1.0])), x < -0.5)
    assert not np.any(free(jnp.array([-1.0, -jnp.inf]), jnp.array([1.0, jnp.inf])) & (x > -1))
    assert not np.any(free(jnp.full(2, -jnp.inf), jnp.full(2, jnp.inf)))
    assert np.isnan(float(classify_ends(starts, ends, goal, threshold=0.01).at_edge_pct))
    # A start still moving along the edge is late, not held there.
    moving = classify_ends(starts, ends, goal, threshold=0.01, next_ends=ends + jnp.array([0.1, 0.0]), box=box)
    assert not np.any(np.asarray(moving.at_edge))


def test_an_end_far_outside_the_box_is_not_on_its_edge():
    ends = jnp.array([[3.0, 0.0], [1.0, 0.2], [0.2, -1.0 - 5e-5]])
    result = classify_ends(ends, ends, jnp.full((1, 2), 9.0), threshold=0.1, next_ends=ends,
                           box=(-jnp.ones(2), jnp.ones(2)))
    np.testing.assert_array_equal(np.asarray(result.at_edge), [False, True, True])


def test_end_and_next_states_match_the_unbatched_step():
    step = lambda x: x + 0.1 * jnp.tanh(-x) + 0.01 * jnp.sin(3 * x[..., ::-1])
    starts = grid_points(13, 2)
    ends, next_ends = jax.jit(lambda s: end_and_next_states(step, s, 50, batch_size=32))(starts)
    np.testing.assert_allclose(ends, end_states(step, starts, 50), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(next_ends, jax.vmap(step)(ends), rtol=1e-6, atol=1e-6)


def test_grid_evaluation_memory_is_bounded_by_the_batch(tiny_config, two_goal_data):
    """The compiled evaluation's scratch memory grows by a few bytes per grid start (ends, distances), not
    by the network's activations on the whole grid: every step, the extra one included, runs in batches."""
    from mamp_jax.evaluate import _compiled_evaluate
    from mamp_jax.methods import build_model
    from mamp_jax.model import stats_from_dataset

    config = tiny_config.replace(n_goals=2, method="multi_condor", latent_dynamics="gaussian")
    model = build_model(config, 2)
    params = jax.vmap(lambda k: model.init(k, stats_from_dataset(two_goal_data.dataset)))(
        jax.random.split(jax.random.key(0), 1))
    demos, lengths = jnp.asarray(two_goal_data.demos, jnp.float32), jnp.asarray(two_goal_data.lengths)

    def scratch_bytes(grid):
        fn = _compiled_evaluate(model, grid, 20, 0.5, 1024, 1, False)
        return fn.lower(params, demos, lengths).compile().memory_analysis().temp_size_in_bytes

    extra_starts = 128**2 - 64**2
    assert (scratch_bytes(128) - scratch_bytes(64)) / extra_starts < 64
