"""mamp_jax.methods.puma_losses: goal selection (a), (b), (c), the triplet stability loss and the boundary loss."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax import manifolds as M
from mamp_jax.methods import puma_losses as puma

SETTINGS = settings(max_examples=10, deadline=None)
seeds = st.integers(0, 2**32 - 1)


# ------------------------------------------------------------------------------------------------ selection


def test_selection_picks_the_nearest_goal():
    goals = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    x = jnp.array([[0.1, 0.1], [0.8, 0.1], [0.2, 0.9], [0.45, 0.6]])
    np.testing.assert_array_equal(puma.select_goal_task(x, goals), [0, 1, 2, 2])
    np.testing.assert_array_equal(puma.select_goal_latent(x, goals), [0, 1, 2, 2])
    np.testing.assert_array_equal(puma.select_goal("task", x=x, goals=goals), [0, 1, 2, 2])


def test_selection_with_a_manifold_distance():
    # on S2 the nearest goal is by angle (cosine similarity), whatever the norms of the latents
    goals = jnp.array([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    y = jnp.array([[2.5, 2.6, 0.0], [0.1, 0.2, 0.0], [1.0, 0.1, 0.0]])  # angles to x/y: 46/44, 63/27, 6/84 deg
    np.testing.assert_array_equal(puma.select_goal_latent(y, goals, distance=M.S2), [1, 1, 0])
    np.testing.assert_array_equal(puma.select_goal_latent(y, goals), [0, 1, 1])  # Euclidean: 2.65 < 2.97, 1.35 < 2.0


# Two demonstrations; demo 1 passes close to demo 0's goal before going on to its own.
DEMO0 = np.stack([np.linspace(-1.0, 1.0, 11), np.zeros(11)], axis=1)  # along y = 0 to goal 0 = (1, 0)
DEMO1 = np.stack([np.full(11, 0.9), np.linspace(0.3, 2.0, 11)], axis=1)  # from (0.9, 0.3) up to goal 1 = (0.9, 2)
DEMOS = np.stack([DEMO0, DEMO1]).astype(np.float32)  # (n_demos, T, 2); identity encoder, latent = task space
GOAL_IDS = np.array([0, 1])
GOALS = DEMOS[:, -1]


def test_nearest_demo_selection_follows_the_demonstration_not_the_nearest_goal():
    # A state just next to demo 1's start: goal 0 is nearer (0.36 vs 1.65), but the state is on demo 1.
    y = jnp.array([[0.9, 0.35], [-0.5, 0.05], [0.9, 1.9]])
    np.testing.assert_array_equal(puma.select_goal_task(y, GOALS), [0, 0, 1])  # (a)
    np.testing.assert_array_equal(puma.select_goal_latent(y, GOALS), [0, 0, 1])  # (b)
    np.testing.assert_array_equal(puma.select_goal_demo(y, DEMOS, GOAL_IDS), [1, 0, 1])  # (c) disagrees on the first
    # flat demonstration points with per-point goal ids, and the dispatcher (c is the default)
    flat_ids = np.repeat(GOAL_IDS, DEMOS.shape[1])
    np.testing.assert_array_equal(puma.select_goal_demo(y, DEMOS.reshape(-1, 2), flat_ids), [1, 0, 1])
    np.testing.assert_array_equal(puma.select_goal(y=y, demo_latents=DEMOS, demo_goal_ids=GOAL_IDS), [1, 0, 1])
    assert puma.DEFAULT_SELECTION == "demo"
    with pytest.raises(ValueError, match="goal selection"):
        puma.select_goal("kd-tree", y=y)
    with pytest.raises(ValueError, match="demo_goal_ids"):
        puma.select_goal_demo(y, DEMOS.reshape(-1, 2), GOAL_IDS)


def test_selection_jits():
    f = jax.jit(lambda y: puma.select_goal_demo(y, DEMOS, GOAL_IDS))
    np.testing.assert_array_equal(f(jnp.array([[0.9, 0.35]])), [1])


# ------------------------------------------------------------------------------------------- triplet stability


def ray_window(rng, radii, dim, space=None):
    """A window (T, B, dim) whose distance to the goal of each sample is ``radii[t, b]``; returns (window, goal)."""
    T, B = radii.shape
    if space is None:  # Euclidean: along a random ray from a random goal
        g = rng.normal(size=(B, dim))
        u = rng.normal(size=(B, dim))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        return (g[None] + radii[..., None] * u[None]).astype(np.float32), g.astype(np.float32)
    g = np.asarray(space.project(rng.normal(size=(B, dim))))  # sphere: along a great circle from the goal
    v = rng.normal(size=(B, dim))
    v -= np.sum(v * g, -1, keepdims=True) * g
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return np.stack([np.asarray(space.exp(g, r[:, None] * v)) for r in radii]), g.astype(np.float32)


@SETTINGS
@given(seed=seeds, margin=st.floats(0.001, 0.05), spherical=st.booleans())
def test_triplet_is_zero_when_every_step_gets_closer_by_more_than_the_margin(seed, margin, spherical):
    rng = np.random.default_rng(seed)
    T, B = 6, 5
    steps = margin + 0.01 + 0.05 * rng.random((T - 1, B))  # each step closer by margin + at least 0.01
    radii = 0.05 + np.concatenate([np.cumsum(steps[::-1], axis=0)[::-1], np.zeros((1, B))])
    space = M.S3 if spherical else None
    window, g = ray_window(rng, radii, 4, space)
    loss = puma.triplet_stability(window, g, margin, distance=space or M.euclidean_distance)
    assert float(loss) == 0.0


@SETTINGS
@given(seed=seeds, margin=st.floats(0.001, 0.05), spherical=st.booleans())
def test_triplet_is_positive_otherwise_and_matches_the_formula(seed, margin, spherical):
    rng = np.random.default_rng(seed)
    T, B = 6, 5
    radii = 0.2 + 0.8 * rng.random((T, B))  # random: some steps go away from the goal
    radii[2, 0] = radii[1, 0]  # at least one step that does not get closer
    space = M.S3 if spherical else None
    window, g = ray_window(rng, radii, 4, space)
    loss = puma.triplet_stability(window, g, margin, distance=space or M.euclidean_distance)
    expected = np.mean(np.sum(np.maximum(0.0, margin + radii[1:] - radii[:-1]), axis=0))
    assert float(loss) > 0.0
    np.testing.assert_allclose(loss, expected, rtol=1e-3, atol=1e-4)
    # a per-time-step goal equal to the fixed one gives the same loss
    per_step = np.broadcast_to(g, window.shape)
    np.testing.assert_allclose(puma.triplet_stability(window, per_step, margin, space or M.euclidean_distance), loss,
                               rtol=1e-6)


def test_triplet_gradient_is_finite_at_the_goal():
    g = jnp.array([[0.0, 0.0, 1.0]])
    window = jnp.stack([g, g, g])  # already at the goal on S2 and in R3
    for d in (M.S2, M.euclidean_distance):
        grad = jax.grad(lambda w, d=d: puma.triplet_stability(w, g, 0.01, d))(window)
        assert np.all(np.isfinite(grad))


# ------------------------------------------------------------------------------------------------- boundary


@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 3, 7]), eps=st.floats(0.001, 0.1))
def test_boundary_loss_zero_inside(seed, d, eps):
    rng = np.random.default_rng(seed)
    x = (1.0 - eps) * rng.uniform(-0.999, 0.999, size=(16, d))
    v = 10.0 * rng.normal(size=(16, d))
    assert float(puma.boundary_loss(x, v, eps)) == 0.0


@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 3, 7]), face=st.integers(0, 13), speed=st.floats(0.01, 5.0))
def test_boundary_loss_at_a_face(seed, d, face, speed):
    rng = np.random.default_rng(seed)
    i, sign = (face // 2) % d, 1.0 if face % 2 == 0 else -1.0  # dimension and which face (+1 upper, -1 lower)
    eps = 0.05
    x = 0.5 * rng.uniform(-1, 1, size=(1, d))
    x[0, i] = sign * (1.0 - 0.5 * eps * rng.random())  # within eps of the face, inside the box
    v = rng.normal(size=(1, d))
    v[0, i] = sign * speed  # outward
    np.testing.assert_allclose(puma.boundary_loss(x, v, eps), speed / (2 * d), rtol=1e-5)
    np.testing.assert_allclose(puma.boundary_loss(x, v, eps, weight=3.0), 3 * speed / (2 * d), rtol=1e-5)
    v[0, i] = -sign * speed  # inward
    assert float(puma.boundary_loss(x, v, eps)) == 0.0


def test_boundary_loss_batch_mean_outside_option_and_gradient():
    x = jnp.array([[1.0, 0.0], [0.0, -1.0], [0.0, 0.0], [1.5, 0.0]])
    v = jnp.array([[2.0, 5.0], [1.0, -4.0], [9.0, 9.0], [1.0, 0.0]])
    # faces active: sample 0 upper x0 (v=2), sample 1 lower x1 (outward -v = 4); sample 3 is beyond eps
    np.testing.assert_allclose(puma.boundary_loss(x, v, 0.01), (2 / 4 + 4 / 4) / 4, rtol=1e-6)
    np.testing.assert_allclose(puma.boundary_loss(x, v, 0.01, include_outside=True), (2 / 4 + 4 / 4 + 1 / 4) / 4,
                               rtol=1e-6)
    grad = jax.grad(lambda v: puma.boundary_loss(x, v, 0.01))(v)
    np.testing.assert_allclose(grad, [[1 / 16, 0], [0, -1 / 16], [0, 0], [0, 0]], rtol=1e-6)
    with pytest.raises(ValueError, match="batch"):
        puma.boundary_loss(x[0], v[0], 0.01)
