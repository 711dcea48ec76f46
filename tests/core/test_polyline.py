"""The nearest point of a closed polyline, and the contour's coverage measures."""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax import polyline
from mamp_jax.metrics.contour import arc_entropy, largest_gap

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def dense(points, per_segment=400):
    """The polyline sampled finely, for a brute-force nearest point."""
    nxt = np.roll(points, -1, axis=0)
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[None, :, None]
    return (points[:, None] + t * (nxt - points)[:, None]).reshape(-1, 2)


def ellipse(n=200):
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.cos(t), 0.5 * np.sin(t)], -1)


def test_points_on_the_polyline_project_onto_themselves():
    curve = ellipse()
    on = dense(curve, 7)
    p = polyline.project(jnp.asarray(on), jnp.asarray(curve))
    np.testing.assert_allclose(np.asarray(p.point), on, atol=1e-6)
    assert float(jnp.max(p.distance)) < 1e-6
    # Positions along it increase with the traversal (one wrap at the start).
    arc = np.asarray(p.arc_position(len(curve)))
    assert np.sum(np.diff(arc) < 0) <= 1


@settings(max_examples=25, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_the_projection_is_the_nearest_point_of_the_polyline(x, y):
    z = jnp.array([x, y])
    p = polyline.project(z, jnp.asarray(SQUARE))
    brute = np.min(np.linalg.norm(dense(SQUARE) - np.array([x, y]), axis=-1))
    assert float(p.distance) == pytest.approx(brute, abs=3e-3)  # the dense sampling's own spacing
    assert float(p.distance) <= brute + 1e-6
    np.testing.assert_allclose(float(jnp.linalg.norm(p.point - z)), float(p.distance), rtol=1e-5, atol=1e-6)


def test_projection_segment_and_fraction_locate_the_point():
    p = polyline.project(jnp.array([[0.25, -0.5], [1.3, 0.75], [0.5, 0.9]]), jnp.asarray(SQUARE))
    np.testing.assert_array_equal(np.asarray(p.segment), [0, 1, 2])
    np.testing.assert_allclose(np.asarray(p.fraction), [0.25, 0.75, 0.5], atol=1e-6)
    np.testing.assert_allclose(np.asarray(p.distance), [0.5, 0.3, 0.1], atol=1e-6)


def test_the_nearest_point_moves_along_its_segment_and_the_distance_grows_along_the_normal():
    """Derivatives: off a segment's ends the nearest point moves with the state's component along the segment
    and not at all across it; beyond a corner it stays at the corner."""
    import jax

    square = jnp.asarray(SQUARE)
    point = lambda z: polyline.project(z, square).point
    distance = lambda z: polyline.project(z, square).distance
    # Below the bottom edge (segment 0), right of the right edge (segment 1): the projection onto the edge.
    np.testing.assert_allclose(np.asarray(jax.jacobian(point)(jnp.array([0.3, -0.4]))), [[1, 0], [0, 0]], atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.jacobian(point)(jnp.array([1.5, 0.6]))), [[0, 0], [0, 1]], atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.grad(distance)(jnp.array([0.3, -0.4]))), [0, -1], atol=1e-6)
    # Past the corner (1, 0): the nearest point is the corner, the distance grows radially.
    np.testing.assert_allclose(np.asarray(jax.jacobian(point)(jnp.array([1.3, -0.4]))), np.zeros((2, 2)), atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.grad(distance)(jnp.array([1.3, -0.4]))), [0.6, -0.8], atol=1e-6)
    # Inside, nearer the top edge: the distance falls towards it.
    np.testing.assert_allclose(np.asarray(jax.grad(distance)(jnp.array([0.4, 0.8]))), [0, -1], atol=1e-6)


def test_tangents_and_midpoints_of_a_closed_polyline():
    t = np.asarray(polyline.tangents(jnp.asarray(ellipse(400))))
    np.testing.assert_allclose(np.linalg.norm(t, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(t[0], [0.0, 1.0], atol=1e-3)  # at (1, 0), counter-clockwise: straight up
    np.testing.assert_allclose(np.asarray(polyline.segment_midpoints(jnp.asarray(SQUARE)))[-1], [0.0, 0.5])


def test_largest_gap_wraps_around_the_closed_contour():
    covered = np.ones(100, bool)
    assert largest_gap(covered) == 0.0
    assert largest_gap(np.zeros(100, bool)) == 1.0
    covered[:10] = False
    covered[95:] = False  # one run of 15 across the seam
    covered[40:50] = False
    assert largest_gap(covered) == pytest.approx(0.15)


def test_arc_entropy_is_one_for_even_ends_and_low_for_ends_on_a_few_points():
    even = (np.arange(5000) + 0.5) / 5000
    assert arc_entropy(even, 50) == pytest.approx(1.0, abs=1e-9)
    three_points = np.repeat([0.1, 0.4, 0.8], 1000)
    assert arc_entropy(three_points, 50) == pytest.approx(np.log(3) / np.log(50), abs=1e-9)
    assert np.isnan(arc_entropy(np.full(10, np.nan)))  # every end spurious
