"""Tests for mamp_jax.metrics.curves against the similaritymeasures reference."""

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import similaritymeasures as sm
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax.metrics import (
    chamfer,
    curve_metrics,
    dtw,
    dtw_batch,
    frechet,
    frechet_batch,
    rmse,
    rmse_batch,
)

TOL = dict(rtol=1e-5, atol=1e-5)

# (Ta, Tb, dim): equal and unequal lengths, 2-D and 3-D, T in [2, 60].
SHAPES = [(2, 2, 2), (2, 9, 3), (7, 13, 2), (17, 4, 3), (31, 60, 2), (60, 60, 3)]


def _curve(rng, t, dim, walk=True):
    """Random float32 curve, either a random walk or i.i.d. points."""
    x = rng.normal(size=(t, dim))
    x = np.cumsum(0.3 * x, axis=0) if walk else 2.0 * x
    return x.astype(np.float32)


def _pair(seed, ta, tb, dim):
    rng = np.random.default_rng(seed)
    return _curve(rng, ta, dim, walk=seed % 2 == 0), _curve(rng, tb, dim, walk=seed % 2 == 0)


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("ta,tb,dim", SHAPES)
def test_dtw_matches_similaritymeasures(ta, tb, dim, seed):
    a, b = _pair(seed, ta, tb, dim)
    np.testing.assert_allclose(float(dtw(a, b)), sm.dtw(a, b)[0], **TOL)


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("ta,tb,dim", SHAPES)
def test_frechet_matches_similaritymeasures(ta, tb, dim, seed):
    a, b = _pair(seed, ta, tb, dim)
    np.testing.assert_allclose(float(frechet(a, b)), sm.frechet_dist(a, b), **TOL)


_jit_dtw = jax.jit(dtw)
_jit_frechet = jax.jit(frechet)


@settings(max_examples=25, deadline=None)
@given(
    a=hnp.arrays(np.float32, (8, 2), elements=st.floats(-10, 10, width=32)),
    b=hnp.arrays(np.float32, (11, 2), elements=st.floats(-10, 10, width=32)),
)
def test_dtw_frechet_property_based(a, b):
    np.testing.assert_allclose(float(_jit_dtw(a, b)), sm.dtw(a, b)[0], **TOL)
    np.testing.assert_allclose(float(_jit_frechet(a, b)), sm.frechet_dist(a, b), **TOL)


@pytest.mark.parametrize("t,dim", [(2, 2), (25, 3), (60, 2)])
def test_rmse_matches_similaritymeasures_mse(t, dim):
    rng = np.random.default_rng(t)
    a, b = _curve(rng, t, dim), _curve(rng, t, dim)
    np.testing.assert_allclose(float(rmse(a, b)), np.sqrt(dim * sm.mse(a, b)), **TOL)


def test_chamfer_matches_bruteforce():
    rng = np.random.default_rng(3)
    a, b = _curve(rng, 13, 2, walk=False), _curve(rng, 21, 2, walk=False)
    d = np.linalg.norm(a[:, None].astype(np.float64) - b[None], axis=-1)
    expected = 0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean())
    np.testing.assert_allclose(float(chamfer(a, b)), expected, **TOL)
    np.testing.assert_allclose(float(chamfer(a, b)), float(chamfer(b, a)), **TOL)


def test_identical_curves_give_zero():
    a = _curve(np.random.default_rng(4), 23, 3)
    for metric in (rmse, dtw, frechet, chamfer):
        assert float(metric(a, a)) == 0.0, metric.__name__


def test_gradients_finite_on_identical_curves():
    a = _curve(np.random.default_rng(5), 9, 2)
    for metric in (dtw, frechet, chamfer):
        g = jax.grad(metric)(jnp.asarray(a), jnp.asarray(a))
        assert np.all(np.isfinite(np.asarray(g))), metric.__name__


def test_frechet_bounds_and_dtw_symmetry():
    rng = np.random.default_rng(6)
    for t in (3, 17, 40):
        a, b = _curve(rng, t, 2), _curve(rng, t, 2)
        pointwise = np.linalg.norm(a - b, axis=-1)
        f, d = float(frechet(a, b)), float(dtw(a, b))
        # The diagonal coupling bounds Fréchet by the max and DTW by the sum of pointwise errors.
        assert f <= pointwise.max() * (1 + 1e-6)
        assert d <= pointwise.sum() * (1 + 1e-6)
        # Every coupling contains both end pairs; a sum along a path is >= its max.
        assert f >= max(pointwise[0], pointwise[-1]) * (1 - 1e-6)
        assert d >= f * (1 - 1e-6)
    a, b = _curve(rng, 12, 3), _curve(rng, 29, 3)
    np.testing.assert_allclose(float(dtw(a, b)), float(dtw(b, a)), **TOL)
    np.testing.assert_allclose(float(frechet(a, b)), float(frechet(b, a)), **TOL)


def test_batch_equals_per_pair_loop():
    rng = np.random.default_rng(7)
    n, ta, tb, dim = 5, 14, 19, 2
    a = np.stack([_curve(rng, ta, dim) for _ in range(n)])
    b = np.stack([_curve(rng, tb, dim) for _ in range(n)])
    c = np.stack([_curve(rng, ta, dim) for _ in range(n)])
    np.testing.assert_allclose(dtw_batch(a, b), [dtw(x, y) for x, y in zip(a, b)], **TOL)
    np.testing.assert_allclose(frechet_batch(a, b), [frechet(x, y) for x, y in zip(a, b)], **TOL)
    np.testing.assert_allclose(rmse_batch(a, c), [rmse(x, y) for x, y in zip(a, c)], **TOL)
    out = curve_metrics(a, c)
    assert set(out) == {"rmse", "dtw", "frechet"}
    assert all(v.shape == (n,) for v in out.values())
    np.testing.assert_allclose(out["dtw"], [sm.dtw(x, y)[0] for x, y in zip(a, c)], **TOL)


def _edge_pad(x, t):
    return np.concatenate([x, np.repeat(x[-1:], t - len(x), axis=0)])


def test_masked_lengths_equal_truncated_curves():
    rng = np.random.default_rng(8)
    ta, tb, dim = 20, 26, 2
    cases = [(20, 26), (5, 26), (20, 3), (1, 7), (9, 14), (2, 2)]
    a = np.stack([_curve(rng, ta, dim) for _ in cases])
    # Garbage beyond the valid lengths must not leak into the result.
    b = np.stack([_curve(rng, tb, dim) for _ in cases])
    la = np.array([c[0] for c in cases])
    lb = np.array([c[1] for c in cases])
    for i, (na, nb) in enumerate(cases):
        a[i, na:] = 1e3
        b[i, nb:] = -1e3
    got_dtw = dtw_batch(a, b, la, lb)
    got_fr = frechet_batch(a, b, la, lb)
    for i, (na, nb) in enumerate(cases):
        np.testing.assert_allclose(got_dtw[i], sm.dtw(a[i, :na], b[i, :nb])[0], **TOL)
        np.testing.assert_allclose(got_fr[i], sm.frechet_dist(a[i, :na], b[i, :nb]), **TOL)
        np.testing.assert_allclose(float(dtw(a[i], b[i], na, nb)), got_dtw[i], **TOL)


def test_curve_metrics_with_lengths():
    rng = np.random.default_rng(9)
    t, dim = 30, 3
    lengths = np.array([30, 12, 4, 21])
    demos = np.stack([_edge_pad(_curve(rng, n, dim), t) for n in lengths])
    reps = np.stack([_curve(rng, t, dim) for _ in lengths])
    out = jax.jit(curve_metrics)(reps, demos, lengths)
    for i, n in enumerate(lengths):
        r, d = reps[i, :n], demos[i, :n]
        np.testing.assert_allclose(out["rmse"][i], np.sqrt(dim * sm.mse(r, d)), **TOL)
        np.testing.assert_allclose(out["dtw"][i], sm.dtw(r, d)[0], **TOL)
        np.testing.assert_allclose(out["frechet"][i], sm.frechet_dist(r, d), **TOL)
    # Padding matters: unmasked RMSE differs for the truncated demos.
    full = curve_metrics(reps, demos)
    assert not np.allclose(full["rmse"][1:], out["rmse"][1:])


def test_jit_compiles_once_per_shape():
    traces = []

    def f(a, b):
        traces.append(a.shape)  # Python side effect: runs only while tracing.
        return dtw(a, b) + frechet(a, b)

    jf = jax.jit(f)
    rng = np.random.default_rng(10)
    for _ in range(3):
        jf(_curve(rng, 10, 2), _curve(rng, 15, 2)).block_until_ready()
    assert len(traces) == 1
    jf(_curve(rng, 11, 2), _curve(rng, 15, 2)).block_until_ready()
    assert len(traces) == 2


def test_dp_is_a_single_scan_independent_of_length():
    """No Python loop over time: the traced program size does not grow with T."""

    def n_eqns(t):
        x = jnp.zeros((t, 2))
        return len(jax.make_jaxpr(dtw)(x, x).jaxpr.eqns)

    jaxpr = jax.make_jaxpr(frechet)(jnp.zeros((6, 2)), jnp.zeros((9, 2)))
    scans = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == "scan"]
    assert len(scans) == 1 and scans[0].params["length"] == 6 + 9 - 1
    assert n_eqns(5) == n_eqns(50)
