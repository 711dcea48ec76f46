"""Latent fields: goals are stable equilibria (property tests), and the additive fields' failure case."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax import dynamics, losses

jax.config.update("jax_enable_x64", False)


def separated_goals(rng, n_goals, dim, sigma, gap=5.0):
    """Goals at least ``gap - 1`` sigma apart in *every* coordinate (so also for the additive fields):
    coordinate j of goal g is ``gap * sigma * perm_j(g)`` plus noise of at most ``sigma / 2``."""
    ranks = np.stack([rng.permutation(n_goals) for _ in range(dim)], axis=1)
    noise = rng.uniform(-0.5, 0.5, (n_goals, dim))
    return (gap * ranks + noise) * sigma + rng.normal(size=dim)


def field_and_params(name, rng, gain, sigma):
    if name == "single":
        return dynamics.single_attractor, gain
    if name == "partitioned":
        return dynamics.partitioned, dynamics.PartitionedParams(gain, 0.5 * gain)
    return dynamics.FIELDS[name], dynamics.MixtureParams(gain, sigma)


def value_and_jacobian(f):
    """``y -> (f(y), df/dy)`` compiled once (op by op, each Newton step would dispatch dozens of programs)."""
    return jax.jit(lambda y: (f(y), jax.jacobian(f)(y)))


def newton_equilibrium(f_and_jac, y, iterations=8):
    for _ in range(iterations):
        value, jac = f_and_jac(y)
        y = y - np.linalg.solve(np.asarray(jac, np.float64), np.asarray(value, np.float64))
        y = jnp.asarray(y, jnp.float32)
    return y


@pytest.mark.parametrize("name", ["single", "gaussian", "gaussian_normalized", "partitioned", "additive_gaussian",
                                  "additive_gravitational"])
@settings(max_examples=8, deadline=None)  # x 6 fields; each example compiles anew (its shapes differ)
@given(seed=st.integers(0, 10_000), dim=st.integers(2, 12), n_goals=st.integers(1, 4),
       gain=st.floats(0.02, 1.0), sigma=st.floats(0.3, 3.0))
def test_goals_are_stable_equilibria(name, seed, dim, n_goals, gain, sigma):
    rng = np.random.default_rng(seed)
    if name == "single":
        n_goals = 1
    if name == "partitioned":
        # The goals its prior loss produces: a shared head, last component -1 and +1.
        head = rng.normal(size=dim - 1)
        goals = np.stack([np.append(head, -1.0), np.append(head, 1.0)])
    else:
        goals = separated_goals(rng, n_goals, dim, sigma)
    goals = jnp.asarray(goals, jnp.float32)
    field, params = field_and_params(name, rng, gain, sigma)
    f_and_jac = value_and_jacobian(lambda y: field(y, goals, params))
    for goal in goals:
        # Gaussian-type fields feel the other goals' tails: the equilibrium sits next to the goal, not on it.
        y_star = newton_equilibrium(f_and_jac, goal)
        value, jac = f_and_jac(y_star)
        assert float(jnp.max(jnp.abs(value))) < 1e-5
        # The gravitational wells' 1/u^3 tails shift it by up to ~1.5 % of the softening length per goal.
        tolerance = 0.05 * sigma * n_goals if name == "additive_gravitational" else 1e-3 * max(sigma, 1.0)
        assert float(jnp.max(jnp.abs(y_star - goal))) < tolerance
        eigenvalues = np.linalg.eigvals(np.asarray(jac))
        assert np.all(eigenvalues.real < 0), eigenvalues
        # The Euler step of size 1 used in training contracts there too.
        assert np.max(np.abs(1.0 + eigenvalues)) < 1.0


def test_fields_are_vectorised_over_leading_axes(rng):
    goals = jnp.asarray(separated_goals(rng, 3, 6, 1.0), jnp.float32)
    y = jnp.asarray(rng.normal(size=(4, 5, 6)) * 5, jnp.float32)
    for name in ("gaussian", "gaussian_normalized", "additive_gaussian", "additive_gravitational"):
        field = dynamics.FIELDS[name]
        params = dynamics.MixtureParams(0.3, 2.0)
        batched = field(y, goals, params)
        looped = jax.vmap(jax.vmap(lambda v, f=field, p=params: f(v, goals, p)))(y)
        np.testing.assert_allclose(batched, looped, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name,potential", [
    ("gaussian", dynamics.gaussian_mixture_potential),
    ("additive_gaussian", dynamics.additive_gaussian_potential),
    ("additive_gravitational", dynamics.additive_gravitational_potential),
])
def test_fields_descend_their_potentials(name, potential, rng):
    """ydot = -k grad g with k = c sigma^2 / 2 (Gaussians) or c eps^4 / 2 (gravitational)."""
    goals = jnp.asarray(rng.normal(size=(3, 5)), jnp.float32)
    y = jnp.asarray(rng.normal(size=(7, 5)), jnp.float32)
    gain, sigma = 0.4, 1.3
    scale = gain * (sigma**4 if name == "additive_gravitational" else sigma**2) / 2
    grad = jax.vmap(jax.grad(lambda v: potential(v, goals, sigma)))(y)
    field = dynamics.FIELDS[name](y, goals, dynamics.MixtureParams(gain, sigma))
    np.testing.assert_allclose(field, -scale * grad, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("name", ["additive_gaussian", "additive_gravitational"])
def test_additive_fields_have_spurious_minima_between_the_goals(name, rng):
    """The failure case: every coordinate-wise mix of the two goals is a stable equilibrium as well."""
    dim, sigma, gain = 8, 0.5, 0.5
    goals = jnp.asarray(np.stack([np.zeros(dim), np.full(dim, 5.0)]), jnp.float32)
    params = dynamics.MixtureParams(gain, sigma)
    f = lambda y: dynamics.FIELDS[name](y, goals, params)
    f_and_jac = value_and_jacobian(f)
    fractions = []
    for _ in range(10):
        mask = jnp.asarray(rng.random(dim) < 0.5)
        if bool(mask.all()) or not bool(mask.any()):
            continue
        y_star = newton_equilibrium(f_and_jac, dynamics.mixed_goal_minima(goals, mask))
        value, jac = f_and_jac(y_star)
        eigenvalues = np.linalg.eigvals(np.asarray(jac))
        assert float(jnp.max(jnp.abs(value))) < 1e-5
        assert np.all(eigenvalues.real < -0.5 * gain)  # a genuine, strongly attracting minimum
        fractions.append(float(jnp.dot(y_star - goals[0], goals[1] - goals[0]) / jnp.sum((goals[1] - goals[0]) ** 2)))
    # They project strictly inside the segment between the goals.
    assert len(fractions) >= 5 and all(0.0 < t < 1.0 for t in fractions)

    # Euler rollouts from random starts in the goals' box end at many distinct attractors, not two.
    starts = jnp.asarray(rng.uniform(0.0, 5.0, (400, dim)), jnp.float32)
    ends = jax.lax.fori_loop(0, 400, lambda _, y: y + f(y), starts)
    distinct = np.unique(np.round(np.asarray(ends) / 5.0).astype(int), axis=0)
    assert len(distinct) > 20


def test_gaussian_mixture_has_no_minimum_at_mixed_points():
    """The coupled (radial) Gaussian field is flat there: no attracting Jacobian, unlike the additive ones."""
    dim, sigma, gain = 8, 0.5, 0.5
    goals = jnp.asarray(np.stack([np.zeros(dim), np.full(dim, 5.0)]), jnp.float32)
    params = dynamics.MixtureParams(gain, sigma)
    mask = jnp.arange(dim) < dim // 2
    y = dynamics.mixed_goal_minima(goals, mask)
    jac = jax.jacobian(lambda v: dynamics.gaussian_mixture(v, goals, params))(y)
    assert float(jnp.max(jnp.abs(jac))) < 1e-6
    # Along the segment its potential has exactly two wells (the goals) and one barrier between them.
    t = jnp.linspace(-0.2, 1.2, 701)
    line = goals[0] + t[:, None] * (goals[1] - goals[0])
    g = np.asarray(dynamics.gaussian_mixture_potential(line, goals, sigma))
    interior = np.arange(1, len(g) - 1)
    minima = interior[(g[interior] < g[interior - 1]) & (g[interior] < g[interior + 1])]
    np.testing.assert_allclose(np.sort(np.asarray(t)[minima]), [0.0, 1.0], atol=3e-3)


def test_partitioned_system_has_its_two_equilibria_and_a_saddle():
    goals = jnp.asarray([[0.3, -0.2, -0.9], [0.1, 0.4, 0.8]], jnp.float32)
    params = dynamics.PartitionedParams(0.2, 0.1)
    f = lambda y: dynamics.partitioned(y, goals, params)
    stable = dynamics.partitioned_equilibria(goals)
    np.testing.assert_allclose(stable[:, -1], [-1.0, 1.0])
    np.testing.assert_allclose(stable[:, :-1], np.repeat([[0.2, 0.1]], 2, axis=0), atol=1e-6)
    for y in stable:
        assert float(jnp.max(jnp.abs(f(y)))) < 1e-6
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(np.asarray(jax.jacobian(f)(y))).real),
                                   [-0.2, -0.2, -0.2], atol=1e-5)
    saddle = stable[0].at[-1].set(0.0)
    assert np.max(np.linalg.eigvals(np.asarray(jax.jacobian(f)(saddle))).real) > 0


def test_partitioned_prior_is_zero_exactly_at_its_equilibria():
    goals = jnp.asarray([[0.5, 0.5, -1.0], [0.5, 0.5, 1.0]], jnp.float32)
    assert float(losses.partitioned_prior(goals)) == pytest.approx(0.0, abs=1e-12)
    assert float(losses.partitioned_prior(goals.at[0, 0].set(0.0))) > 0
    assert float(losses.partitioned_prior(goals[::-1])) > 0


def test_mapping_references_are_distinct_and_separated():
    refs = np.asarray(losses.reference_points(5, 16, 3.0))
    d = np.linalg.norm(refs[:, None] - refs[None], axis=-1)
    np.testing.assert_allclose(d[~np.eye(5, dtype=bool)], 3.0, rtol=1e-6)
    assert np.all(refs >= 0)
    with pytest.raises(ValueError, match="latent_dim"):
        losses.reference_points(5, 4, 3.0)


def test_teacher_forcing_weight_decays_geometrically():
    assert float(losses.decayed_weight(2.0, 1.0, 500)) == 2.0
    np.testing.assert_allclose(float(losses.decayed_weight(2.0, 0.99, 100)), 2.0 * 0.99**100, rtol=1e-5)


def test_the_property_tests_cover_every_field():
    """A new entry in dynamics.FIELDS must be added to the goal-stability property tests."""
    for test in (test_goals_are_stable_equilibria, test_stability_check_passes_every_field_and_fails_it_reversed):
        names = [m.args[1] for m in test.pytestmark if m.name == "parametrize"][0]
        assert sorted(names) == sorted(dynamics.FIELDS), test.__name__


@pytest.mark.parametrize("name", sorted(dynamics.FIELDS))
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.integers(2, 8), n_goals=st.integers(1, 4),
       gain=st.floats(0.02, 1.0), sigma=st.floats(0.3, 3.0))
def test_stability_check_passes_every_field_and_fails_it_reversed(name, seed, dim, n_goals, gain, sigma):
    """The training discretisation ``y + field(y)`` (Euler, step 1) through the goal-stability check of
    mamp_jax.metrics.stability: every stable equilibrium passes; with the field reversed (goals become
    repellers) the same check fails. The partitioned system's goals are arbitrary here: its stable
    equilibria are :func:`dynamics.partitioned_equilibria`, not the goals."""
    from mamp_jax.metrics.stability import classify, goal_linearization

    rng = np.random.default_rng(seed)
    if name == "single":
        n_goals = 1
    goals = jnp.asarray(separated_goals(rng, n_goals if name != "partitioned" else 2, dim, sigma), jnp.float32)
    field, params = field_and_params(name, rng, gain, sigma)
    f = lambda y: field(y, goals, params)
    points = dynamics.partitioned_equilibria(goals) if name == "partitioned" else goals
    tolerance = 0.05 * sigma * n_goals if name == "additive_gravitational" else 1e-3 * max(sigma, 1.0)
    # Both maps in one compiled call (compilation dominates the test's time).
    both = jax.jit(lambda p: [goal_linearization(lambda y, s=s: y + s * f(y), p, tolerance=tolerance)
                              for s in (1.0, -1.0)])(points)
    result, reversed_ = (classify(lin) for lin in both)
    assert result.stable.all(), result
    np.testing.assert_array_less(result.max_real, 0.0)
    np.testing.assert_array_less(result.spectral_radius, 1.0)
    assert not reversed_.stable.any()
    assert np.all(reversed_.max_real > 0)
