"""Properties of mamp_jax.manifolds: spheres, products, distances and the quaternion helpers (all float32)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax import manifolds as M

SETTINGS = settings(max_examples=10, deadline=None)
seeds = st.integers(0, 2**32 - 1)
spheres = st.sampled_from([M.S2, M.S3])


def unit(rng, *shape):
    x = rng.normal(size=shape)
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


def tangent_of_norm(rng, x, d):
    v = rng.normal(size=x.shape)
    v = v - np.sum(v * x, axis=-1, keepdims=True) * x
    return (d * v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


# ------------------------------------------------------------------------------------------------ the spaces


def test_layout_and_names():
    assert M.POSE.names == ("R3", "S3") and M.POSE.dim == 7
    assert M.POSE.slices == (slice(0, 3), slice(3, 7))
    assert M.S2.dim == 3 and M.S3.dim == 4 and M.R3.dim == 3
    assert M.from_names(("R3", "S3")) == M.POSE
    assert M.from_names(("S3",), antipodal=True).parts[0].antipodal
    with pytest.raises(ValueError, match="coordinates"):
        M.S2.project(jnp.ones((5, 4)))
    with pytest.raises(ValueError, match="mode"):
        M.S2.step(jnp.ones(3), jnp.ones(3), mode="rk4")
    with pytest.raises(ValueError, match="component"):
        M.from_names(("Q4",))


@SETTINGS
@given(seed=seeds, space=st.sampled_from([M.S2, M.S3, M.POSE]), scale=st.floats(0.0, 10.0))
def test_exp_and_projected_step_stay_on_the_manifold(seed, space, scale):
    rng = np.random.default_rng(seed)
    x = space.project(rng.normal(size=(8, space.dim)).astype(np.float32))
    v = scale * rng.normal(size=(8, space.dim)).astype(np.float32)
    for mode in M.MODES:
        y = space.step(x, v, mode=mode)
        assert np.all(np.isfinite(y))
        for p, part in zip(space.parts, space.split(y)):
            if p.kind == "S":
                np.testing.assert_allclose(np.linalg.norm(part, axis=-1), 1.0, atol=1e-5)
    # Euclidean parts just add the displacement
    if space is M.POSE:
        np.testing.assert_allclose(M.POSE.exp(x, v)[:, :3], x[:, :3] + v[:, :3], rtol=1e-6)


@SETTINGS
@given(seed=seeds, space=spheres)
def test_exp_with_zero_velocity_is_identity(seed, space):
    x = unit(np.random.default_rng(seed), 8, space.dim)
    np.testing.assert_allclose(space.exp(x, np.zeros_like(x)), x, atol=1e-6)
    # and a purely normal velocity does not move the point either
    np.testing.assert_allclose(space.exp(x, 3.0 * x), x, atol=1e-6)


@SETTINGS
@given(seed=seeds, space=spheres, d=st.floats(0.01, np.pi - 0.05))
def test_exp_of_a_tangent_of_norm_d_moves_great_circle_distance_d(seed, space, d):
    rng = np.random.default_rng(seed)
    x = unit(rng, 8, space.dim)
    v = tangent_of_norm(rng, x, d)
    np.testing.assert_allclose(space.distance(x, space.exp(x, v)), d, atol=1e-4)


@SETTINGS
@given(seed=seeds)
def test_tangent_is_orthogonal_and_small_steps_agree(seed):
    rng = np.random.default_rng(seed)
    x = unit(rng, 8, 3)
    v = rng.normal(size=(8, 3)).astype(np.float32)
    vt = M.S2.tangent(x, v)
    np.testing.assert_allclose(np.sum(vt * x, axis=-1), 0.0, atol=1e-5)
    small = 1e-3 * vt
    np.testing.assert_allclose(M.S2.step(x, small, "exp"), M.S2.step(x, small, "projected"), atol=1e-6)


# ------------------------------------------------------------------------------------------------ distances


@SETTINGS
@given(seed=seeds, space=st.sampled_from([M.R3, M.S2, M.S3, M.POSE, M.product(M.R3, M.sphere(3, weight=0.5))]))
def test_distance_symmetric_nonnegative_and_zero_on_identical_points(seed, space):
    rng = np.random.default_rng(seed)
    a = space.project(rng.normal(size=(8, space.dim)).astype(np.float32))
    b = space.project(rng.normal(size=(8, space.dim)).astype(np.float32))
    dab, dba = space.distance(a, b), space.distance(b, a)
    np.testing.assert_allclose(dab, dba, atol=1e-6)
    assert np.all(dab >= 0)
    # zero up to the arccos clamp floor, arccos(1 - 1e-7) ~ 5e-4 rad in float32 (see the module docstring)
    assert np.all(space.distance(a, a) < 1e-3)


@SETTINGS
@given(seed=seeds)
def test_triangle_inequality_on_s2(seed):
    a, b, c = unit(np.random.default_rng(seed), 3, 16, 3)
    d = M.S2.distance
    assert np.all(d(a, c) <= d(a, b) + d(b, c) + 1e-5)


@SETTINGS
@given(seed=seeds)
def test_product_distance_is_weighted_root_sum_of_squares(seed):
    rng = np.random.default_rng(seed)
    space = M.product(M.euclidean(3, weight=2.0), M.sphere(3, weight=0.5))
    a = space.project(rng.normal(size=(8, 7)).astype(np.float32))
    b = space.project(rng.normal(size=(8, 7)).astype(np.float32))
    de = np.linalg.norm(a[:, :3] - b[:, :3], axis=-1)
    ds = M.great_circle(a[:, 3:], b[:, 3:])
    np.testing.assert_allclose(space.distance(a, b), np.sqrt((2 * de) ** 2 + (0.5 * ds) ** 2), rtol=1e-5)


@SETTINGS
@given(seed=seeds)
def test_quaternion_sign_invariance_with_antipodal(seed):
    rng = np.random.default_rng(seed)
    q1, q2 = unit(rng, 2, 8, 4)
    quat = M.sphere(3, antipodal=True)
    np.testing.assert_allclose(quat.distance(q1, -q2), quat.distance(q1, q2), atol=1e-6)
    assert np.all(quat.distance(q1, -q1) < 1e-3)
    assert np.all(quat.distance(q1, q2) <= np.pi / 2 + 1e-6)
    # the plain sphere does tell q and -q apart (the default, see the module docstring) ...
    np.testing.assert_allclose(M.S3.distance(q1, -q2), np.pi - M.S3.distance(q1, q2), atol=1e-4)
    # ... and the antipodal distance is half the rotation angle
    np.testing.assert_allclose(2 * quat.distance(q1, q2), M.quat_angle(q1, q2), atol=2e-3)
    np.testing.assert_allclose(M.quat_angle(q1, -q2), M.quat_angle(q1, q2), atol=1e-6)


@pytest.mark.parametrize("space", [M.S2, M.S3, M.sphere(3, antipodal=True), M.POSE, M.R3])
def test_distance_gradient_is_finite_at_identical_points(space):
    x = space.project(jnp.arange(1.0, space.dim + 1.0))
    g = jax.grad(lambda a: space.distance(a, x))(x)
    assert np.all(np.isfinite(g))
    # and at antipodal sphere points (the lower clamp)
    if space.parts[-1].kind == "S":
        y = x.at[space.slices[-1]].multiply(-1.0)
        assert np.all(np.isfinite(jax.grad(lambda a: space.distance(a, y))(x)))


def test_exp_gradient_is_finite_and_exact_at_zero_velocity():
    x = M.S2.project(jnp.array([1.0, 2.0, 3.0]))
    J = jax.jacfwd(lambda v: M.S2.exp(x, v))(jnp.zeros(3))
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, np.eye(3) - np.outer(x, x), atol=1e-5)  # d exp / dv at 0: tangent projection
    assert np.all(np.isfinite(jax.grad(lambda a: M.quat_angle(a, a).sum())(jnp.array([1.0, 0.0, 0.0, 0.0]))))


# ---------------------------------------------------------------------------------------------- quaternions


@SETTINGS
@given(seed=seeds)
def test_matrix_from_quat_is_a_rotation_and_round_trips(seed):
    q = unit(np.random.default_rng(seed), 32, 4)
    R = np.asarray(M.matrix_from_quat(q))
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    q2 = np.asarray(M.quat_from_matrix(R))
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=-1)), 1.0, atol=1e-5)  # q2 = +-q
    assert np.all(q2[:, 0] >= 0)


@SETTINGS
@given(seed=seeds, w=st.sampled_from([0.0, 1e-6, 1e-4, 1e-2]))
def test_near_180_degree_rotations(seed, w):
    rng = np.random.default_rng(seed)
    axis = unit(rng, 16, 3)
    q = np.concatenate([np.full((16, 1), w), np.sqrt(1 - w * w) * axis], axis=-1).astype(np.float32)
    q2 = np.asarray(M.quat_from_matrix(M.matrix_from_quat(q)))
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=-1)), 1.0, atol=1e-5)
    np.testing.assert_allclose(M.matrix_from_quat(q2), M.matrix_from_quat(q), atol=1e-5)


def test_quat_from_matrix_exact_cases_and_gradient():
    cases = {
        (1.0, 0.0, 0.0, 0.0): np.eye(3),
        (0.0, 1.0, 0.0, 0.0): np.diag([1.0, -1.0, -1.0]),
        (0.0, 0.0, 1.0, 0.0): np.diag([-1.0, 1.0, -1.0]),
        (0.0, 0.0, 0.0, 1.0): np.diag([-1.0, -1.0, 1.0]),
        (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)): np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]),  # +90 deg about z
    }
    for q, R in cases.items():
        np.testing.assert_allclose(np.abs(M.quat_from_matrix(R)), np.abs(q), atol=1e-6)
        np.testing.assert_allclose(M.matrix_from_quat(jnp.array(q)), R, atol=1e-6)
    g = jax.grad(lambda R: M.quat_from_matrix(R).sum())(jnp.diag(jnp.array([1.0, -1.0, -1.0])))
    assert np.all(np.isfinite(g))


def np_quat_multiply(p, q):
    """Hamilton product in numpy (an independent reference for the jnp version)."""
    pw, pv, qw, qv = p[..., :1], p[..., 1:], q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([w, pw * qv + qw * pv + np.cross(pv, qv)], axis=-1)


@SETTINGS
@given(seed=seeds)
def test_quat_multiply_composes_rotations(seed):
    p, q = unit(np.random.default_rng(seed), 2, 8, 4)
    np.testing.assert_allclose(M.quat_multiply(p, q), np_quat_multiply(p, q), atol=1e-6)
    np.testing.assert_allclose(M.matrix_from_quat(M.quat_multiply(p, q)),
                               M.matrix_from_quat(p) @ M.matrix_from_quat(q), atol=1e-5)
    np.testing.assert_allclose(M.quat_angle(p, M.quat_multiply(p, q)), M.quat_angle(np.eye(4)[:1], q), atol=1e-4)


def smooth_sequence(rng, n, T):
    """Random slowly rotating quaternion sequences (n, T, 4), consecutive dots > 0."""
    q = [unit(rng, n, 4).astype(np.float64)]
    for _ in range(T - 1):
        step = np.concatenate([np.ones((n, 1)), 0.1 * rng.normal(size=(n, 3))], axis=-1)
        q.append(np_quat_multiply(q[-1], step / np.linalg.norm(step, axis=-1, keepdims=True)))
    return np.stack(q, axis=1).astype(np.float32)


@SETTINGS
@given(seed=seeds)
def test_continuous_quaternions_removes_injected_sign_flips(seed):
    rng = np.random.default_rng(seed)
    smooth = smooth_sequence(rng, 3, 40)
    flips = np.where(rng.random((3, 40)) < 0.3, -1.0, 1.0).astype(np.float32)
    noisy = smooth * flips[..., None]
    for qs, ref, first in [(noisy, smooth, flips[:, :1]), (noisy[0], smooth[0], flips[0, :1])]:  # (n,T,4), (T,4)
        fixed = np.asarray(M.continuous_quaternions(qs))
        assert np.all(np.sum(fixed[..., 1:, :] * fixed[..., :-1, :], axis=-1) >= 0)
        np.testing.assert_allclose(fixed, ref * first[..., None], atol=1e-6)  # first sign kept, rest follow
    with pytest.raises(ValueError, match="quaternions"):
        M.continuous_quaternions(np.zeros((5, 3)))


def test_space_for_canonical_quaternions_and_uniform_states():
    assert M.space_for("euclidean", 5).names == ("R5",)
    assert M.space_for("R3xS3", 7) == M.POSE
    with pytest.raises(ValueError, match="has 7 coordinates"):
        M.space_for("R3xS3", 6)
    np.testing.assert_array_equal(M.euclidean_mask(M.POSE), [True] * 3 + [False] * 4)
    x = M.uniform_states(jax.random.key(0), 4000, M.POSE, low=-1.0, high=1.0)
    np.testing.assert_allclose(np.linalg.norm(x[:, 3:], axis=1), 1.0, atol=1e-5)
    assert float(jnp.abs(x[:, :3]).max()) <= 1.0 and abs(float(jnp.mean(x[:, 3]))) < 0.05  # both hemispheres
    goals = jnp.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
    c = M.canonical_quaternions(x, goals, M.POSE)
    dots = np.asarray(c[:, 3:] @ goals[:, 3:].T)
    best = np.take_along_axis(dots, np.argmax(np.abs(dots), axis=1)[:, None], axis=1)
    assert np.all(best >= 0)  # in the hemisphere of the goal each is most aligned with
    np.testing.assert_allclose(np.asarray(M.quat_angle(c[:, 3:], x[:, 3:])), 0.0, atol=2e-3)  # same rotations
    np.testing.assert_array_equal(c[:, :3], x[:, :3])
    s2 = M.from_names(["S2"])  # a plain sphere keeps its sign: only S^3 parts are quaternions
    v = M.uniform_states(jax.random.key(1), 10, s2)
    np.testing.assert_array_equal(M.canonical_quaternions(v, -v[:1], s2), v)
