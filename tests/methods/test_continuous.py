"""The continuous case: unit-circle latent field, contrastive norm and orientation losses, training."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax import dynamics, losses
from mamp_jax.config import preset
from mamp_jax.data.contour_data import continuous_data
from mamp_jax.data.types import Contour, denormalize, normalize
from mamp_jax.methods.continuous import make_continuous
from mamp_jax.methods.continuous_evaluation import evaluate_contour, summarize_contour
from mamp_jax.training import fit, seed_keys

PARAMS = dynamics.CircleParams(beta=0.1, alpha=0.05)


def _radius_after_step(r, radial, latent=4):
    y = jnp.zeros(latent).at[0].set(r * np.cos(0.7)).at[1].set(r * np.sin(0.7))
    y1 = y + dynamics.circle(y, None, PARAMS, radial=radial)
    return float(jnp.linalg.norm(y1[:2])), y1


@pytest.mark.parametrize("r", [0.3, 0.8, 1.2, 2.0])
def test_logistic_radius_moves_towards_the_unit_circle_from_both_sides(r):
    r1, _ = _radius_after_step(r, "logistic")
    assert abs(r1 - 1.0) < abs(r - 1.0)
    assert (r1 - 1.0) * (r - 1.0) > 0  # no overshoot for beta <= 1


@pytest.mark.parametrize("r", [1.2, 2.0])
def test_thesis_squared_form_pushes_states_outside_the_circle_farther_out(r):
    r1, _ = _radius_after_step(r, "squared")
    assert r1 > r  # rdot = beta r (1 - r)^2 > 0 outside: r = 1 is not attracting from outside
    inside, _ = _radius_after_step(0.5, "squared")
    assert 0.5 < inside < 1.0  # ... while from inside it is


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.05, 3.0), st.integers(3, 8))
def test_closed_form_equals_the_polar_chain_rule_and_keeps_the_angle(theta, r, latent):
    y = jnp.zeros(latent).at[0].set(r * np.cos(theta)).at[1].set(r * np.sin(theta)).at[2:].set(0.3)
    ydot = dynamics.circle(y, None, PARAMS)
    rdot = PARAMS.beta * r * (1 - r)  # eq. 11 (logistic form), thetadot = 0
    np.testing.assert_allclose(ydot[:2], [rdot * np.cos(theta), rdot * np.sin(theta)], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(ydot[2:], -PARAMS.alpha * 0.3, rtol=1e-5)
    y1 = y + ydot
    np.testing.assert_allclose(np.arctan2(y1[1], y1[0]), theta, atol=1e-5)  # no angular drift


@settings(max_examples=20, deadline=None)
@given(st.floats(-np.pi, np.pi), st.integers(3, 6))
def test_every_circle_point_is_an_equilibrium_attracting_radially_and_neutral_along_it(theta, latent):
    y = jnp.zeros(latent).at[0].set(np.cos(theta)).at[1].set(np.sin(theta))
    np.testing.assert_allclose(dynamics.circle(y, None, PARAMS), 0.0, atol=1e-6)
    J = jax.jacfwd(lambda v: dynamics.circle(v, None, PARAMS))(y)
    eig = np.sort(np.linalg.eigvals(np.asarray(J)).real)
    # radial -beta, the other components -alpha, and 0 along the circle (a curve of equilibria)
    np.testing.assert_allclose(eig, np.sort([-PARAMS.beta, 0.0] + [-PARAMS.alpha] * (latent - 2)), atol=1e-5)


def test_circle_to_mean_pulls_the_remaining_components_to_the_mean_latent_goal():
    goals = jnp.array([[1.0, 0.0, 2.0, -1.0], [0.0, 1.0, 4.0, 1.0]])
    y = jnp.array([0.0, 1.0, 3.0, 0.0])  # on the circle, rest at the goals' mean (3, 0)
    np.testing.assert_allclose(dynamics.circle_to_mean(y, goals, PARAMS), 0.0, atol=1e-6)
    away = dynamics.circle_to_mean(y.at[2].set(0.0), goals, PARAMS)
    assert away[2] > 0


def test_contrastive_norm_and_orientation_losses():
    angles = jnp.linspace(-np.pi + 0.05, np.pi - 0.05, 50)  # off the +-pi cut (see below)
    on = jnp.stack([jnp.cos(angles), jnp.sin(angles), jnp.zeros(50)], -1)
    far = 2.0 * on
    assert float(losses.contrastive_norm(on, far, 0.1)) == pytest.approx(0.0, abs=1e-6)
    assert float(losses.contrastive_norm(on, on, 0.1)) == pytest.approx(0.1, abs=1e-5)  # negatives on it
    assert float(losses.contrastive_norm(far, far, 0.1)) > 1.0
    for kind in ("mse_theta", "mse_z", "contrastive_theta", "contrastive_z"):
        assert float(losses.orientation(on, angles, kind, 0.01)) == pytest.approx(0.0, abs=1e-6), kind
        assert float(losses.orientation(on, angles + 1.0, kind, 0.01)) > 0.1, kind
    # Across the +-pi cut the angle MSE sees a 2 pi jump, z(theta) does not.
    near_cut = jnp.array([[np.cos(np.pi - 0.01), np.sin(np.pi - 0.01), 0.0]])
    target = jnp.array([-np.pi + 0.01])
    assert float(losses.orientation(near_cut, target, "mse_theta", 0.0)) > 30
    assert float(losses.orientation(near_cut, target, "mse_z", 0.0)) < 1e-3
    # The contrastive forms tolerate deviations below the margin.
    assert float(losses.orientation(on, angles + 0.05, "contrastive_z", 0.01)) == 0.0
    assert float(losses.orientation(on, angles + 0.05, "mse_z", 0.01)) > 0.0
    assert float(losses.orientation(on, angles, "none", 0.0)) == 0.0


def circle_contour(n=200, radius=30.0, centre=(50.0, 50.0)):
    """A hand-made circular contour (data units) with rings at 1.2x and 0.8x, in a 0..100 workspace."""
    t = np.linspace(-np.pi, np.pi, n, endpoint=False)
    ring = lambda s: np.stack([centre[0] + s * radius * np.cos(t), centre[1] + s * radius * np.sin(t)], -1)
    lo, hi = np.zeros(2), np.full(2, 100.0)
    negatives = np.concatenate([ring(1.2), ring(0.8)])
    return Contour(normalize(ring(1.0), lo, hi), t, normalize(negatives, lo, hi),
                   np.r_[np.ones(n), -np.ones(n)].astype(np.int32), lo, hi)


@pytest.mark.slow
def test_training_maps_the_contour_onto_the_latent_circle_and_the_grid_onto_the_contour():
    config = preset("tiny", "continuous").replace(iterations=3000, chunk=500, grid=12, grid_steps=300,
                                                  threshold=3.0, batch_size=64)
    contour = circle_contour()
    data = continuous_data(contour, config.contour_speed)
    result = fit(config, data, seed_keys(0, 1), progress=False)
    model = make_continuous(config).model
    ev = evaluate_contour(model, result.params, contour.theta, grid=config.grid, grid_steps=config.grid_steps,
                          threshold=config.threshold)
    report = summarize_contour(ev)
    assert report["latent_radius"]["mean"] == pytest.approx(1.0, abs=0.1)
    assert report["orientation_error"]["mean"] < 0.3  # radians
    assert report["spurious_pct"]["mean"] < 5.0  # measured 0.0 (1500 iterations: 23.6)
    assert report["chamfer_fraction"]["mean"] < 0.15  # measured 0.089: the ends do not yet cover the circle
    assert report["contour_size"] == pytest.approx(60 * np.sqrt(2), rel=0.02)


def test_inside_test_and_signed_norm_order_the_latent_radius_across_the_curve():
    t = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    square_ish = np.stack([np.cos(t), np.sin(t)], -1) * (1 + 0.3 * np.cos(4 * t))[:, None]
    points = jnp.array([[0.0, 0.0], [0.5, 0.0], [1.2, 0.0], [3.0, 3.0], [0.0, -0.6]])
    np.testing.assert_array_equal(losses.inside_closed_curve(points, jnp.asarray(square_ish)),
                                  [True, True, True, False, True])
    on = jnp.stack([jnp.cos(t), jnp.sin(t)], -1)
    side = jnp.array([1.0, -1.0])
    good = jnp.array([[1.5, 0.0], [0.3, 0.0]])  # outside beyond the circle, inside within it
    assert float(losses.signed_norm(on, good, side, 0.1)) == pytest.approx(0.0, abs=1e-6)
    swapped = jnp.array([[0.3, 0.0], [1.5, 0.0]])  # eq. 13 accepts both; the signed form does not
    assert float(losses.contrastive_norm(on, swapped, 0.1)) == pytest.approx(0.0, abs=1e-6)
    assert float(losses.signed_norm(on, swapped, side, 0.1)) > 0.5


def drawn_contours():
    """Closed curves the tests draw themselves (data units, a 0..100 workspace): an ellipse, an L and a star."""
    t = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    ellipse = np.stack([50 + 35 * np.cos(t), 50 + 20 * np.sin(t)], -1)
    ell = np.array([[20, 20], [80, 20], [80, 40], [40, 40], [40, 80], [20, 80]], float)
    angle = np.pi / 2 + np.arange(10) * np.pi / 5
    radius = np.where(np.arange(10) % 2 == 0, 35.0, 15.0)
    star = np.stack([50 + radius * np.cos(angle), 50 + radius * np.sin(angle)], -1)
    return {"ellipse": ellipse, "L": ell, "star": star}


def untrained(shape: str, equilibria: str, n_points: int = 400):
    from mamp_jax.data.shapes import contour_from_points
    from mamp_jax.model import Stats

    contour = contour_from_points(drawn_contours()[shape], ordered=True, n_points=n_points, n_per_ring=50)
    config = preset("tiny", "continuous").replace(goal_equilibria=equilibria)
    data = continuous_data(contour, config.contour_speed)
    model = make_continuous(config).model
    stats = Stats(data.x_min, data.x_max, data.vel_min, data.vel_max, data.goals)
    return model, model.init(jax.random.PRNGKey(3), stats), data


@pytest.mark.parametrize("shape", ["ellipse", "L", "star"])
def test_anchored_contour_is_a_curve_of_equilibria_whatever_the_weights(shape):
    from mamp_jax import polyline

    model, params, data = untrained(shape, "anchored")
    learned, _, _ = untrained(shape, "learned")
    on = jnp.concatenate([data.goals, polyline.segment_midpoints(data.goals)])
    assert float(jnp.max(jnp.abs(model.velocity_normalized(params, on)))) < 1e-6
    assert float(jnp.max(jnp.abs(learned.velocity_normalized(params, on)))) > 1e-3  # the random field moves
    # A state placed on the contour stays there: 1 000 steps move it by float rounding only.
    from mamp_jax.rollout import final_state

    held = final_state(model.stepper(params), on, 1000)
    assert float(jnp.max(jnp.linalg.norm(held - on, axis=-1))) < 1e-5
    # Farther than the anchor radius from the contour the step is the learned one.
    far = jnp.array([[-0.95, -0.95], [0.95, 0.95], [-0.95, 0.95]])
    assert float(jnp.min(polyline.project(far, data.goals).distance)) > model.config.anchor_radius
    np.testing.assert_allclose(model.velocity_normalized(params, far), learned.velocity_normalized(params, far),
                               atol=1e-7)


def test_anchoring_keeps_the_learned_rate_across_the_contour_and_removes_the_one_along_it():
    from mamp_jax import polyline

    model, params, data = untrained("ellipse", "anchored")
    learned, _, _ = untrained("ellipse", "learned")
    # Mid-segment, where the normal is exactly perpendicular to the polyline (at its corners it is not).
    at = polyline.segment_midpoints(data.goals)[::40]
    tangent = polyline.segment_directions(data.goals)[::40]
    normal = jnp.stack([-tangent[:, 1], tangent[:, 0]], -1)
    across = lambda m: jax.jvp(lambda z: m.velocity_normalized(params, z), (at,), (normal,))[1]
    np.testing.assert_allclose(across(model), across(learned), rtol=1e-4, atol=1e-6)
    _, along = jax.jvp(lambda z: model.velocity_normalized(params, z), (at,), (tangent,))
    assert float(jnp.max(jnp.abs(along))) < 1e-5
    assert np.all(np.isfinite(np.asarray(jax.grad(lambda z: jnp.sum(model.velocity_normalized(params, z)))(at))))


def test_contour_evaluation_tells_a_held_contour_from_one_that_slides():
    """The same random weights, anchored and learned: the anchored field holds the whole contour, the learned
    one moves states placed on it; the metrics say so."""
    reports = {}
    for equilibria in ("anchored", "learned"):
        model, params, data = untrained("ellipse", equilibria)
        batch = jax.tree.map(lambda a: a[None], params)
        ev = evaluate_contour(model, batch, jnp.zeros(data.goals.shape[0]), grid=8, grid_steps=50, threshold=1.0,
                              hold_steps=200, converge_steps=200)
        reports[equilibria] = summarize_contour(ev)
    held, slides = reports["anchored"], reports["learned"]
    assert held["tangential_drift_max"]["mean"] < 1e-4
    assert held["hold_max_fraction"]["mean"] < 1e-5
    assert slides["tangential_drift"]["mean"] > 0.01
    assert slides["hold_max_fraction"]["mean"] > 0.01
    for report in reports.values():
        for key in ("coverage_pct", "largest_gap", "arc_entropy", "chamfer_converged_fraction", "attracting_pct",
                    "converged_steps", "still_moving_pct"):
            assert key in report, key
        assert 0.0 <= report["coverage_pct"]["mean"] <= 100.0
        assert report["converged_unstable_pct"]["mean"] <= report["converged_spurious_pct"]["mean"]
        assert report["coverage_fraction"] == pytest.approx(0.02)


@pytest.mark.parametrize("shape", ["ellipse", pytest.param("L", marks=pytest.mark.slow),
                                   pytest.param("star", marks=pytest.mark.slow)])
def test_trained_anchored_contour_holds_its_states_and_the_grid_covers_it(shape):
    """Trained briefly on a contour the test draws: states placed on it stay within 0.1 % of its size for
    1 000 steps, and the ends of a uniform grid cover most of it."""
    from mamp_jax.data.shapes import contour_from_points

    contour = contour_from_points(drawn_contours()[shape], ordered=True, n_points=400, n_per_ring=100)
    config = preset("tiny", "continuous").replace(iterations=1500, chunk=500, batch_size=64, grid=16,
                                                  grid_steps=300, threshold=2.0)
    assert config.goal_equilibria == "anchored"  # the continuous method's default
    data = continuous_data(contour, config.contour_speed)
    result = fit(config, data, seed_keys(0, 1), progress=False)
    model = make_continuous(config).model
    ev = evaluate_contour(model, result.params, contour.theta, grid=config.grid, grid_steps=config.grid_steps,
                          threshold=config.threshold, hold_steps=1000, converge_steps=2000)
    report = summarize_contour(ev)
    assert report["hold_max_fraction"]["mean"] < 1e-3
    assert report["coverage_pct"]["mean"] > 80.0
    assert report["converged_spurious_pct"]["mean"] < 5.0


def test_grid_ends_are_measured_to_the_curve_not_to_its_samples():
    """With few samples (6 px apart on the L) the distance to the nearest sample would differ from the one to
    the curve by up to 3 px; the evaluation reports the one to the curve."""
    model, params, data = untrained("L", "anchored", n_points=40)
    batch = jax.tree.map(lambda a: a[None], params)
    ev = evaluate_contour(model, batch, jnp.zeros(data.goals.shape[0]), grid=12, grid_steps=40, threshold=1.0,
                          hold_steps=10, converge_steps=40)
    ends = np.asarray(ev.grid.ends[0])
    contour = np.asarray(denormalize(data.goals, data.x_min, data.x_max))
    # Brute force: the distance to 200 points on every segment.
    a, b = contour, np.roll(contour, -1, axis=0)
    dense = (a[:, None] + np.linspace(0, 1, 200)[None, :, None] * (b - a)[:, None]).reshape(-1, 2)
    brute = np.min(np.linalg.norm(ends[:, None] - dense[None], axis=-1), axis=1)
    spacing = np.max(np.linalg.norm(b - a, axis=-1))
    np.testing.assert_allclose(np.asarray(ev.grid.goal_distance[0]), brute, atol=spacing / 199)
    to_samples = np.min(np.linalg.norm(ends[:, None] - contour[None], axis=-1), axis=1)
    assert np.max(to_samples - brute) > spacing / 10  # the two measures differ on this grid
    # The reported nearest sample is one end of the segment the end lands on.
    nearest = np.linalg.norm(contour[np.asarray(ev.grid.nearest_goal[0])] - ends, axis=-1)
    assert np.all(nearest <= brute + spacing / 2 + 1e-4)


def test_stopped_ends_are_told_apart_at_saddles_and_at_attractors():
    """The step map's spectral radius at a state: a saddle's expanding eigenvalue, a focus' complex pair."""
    from mamp_jax.methods.continuous_evaluation import UNSTABLE_MARGIN, _spectral_radius

    c, s_ = np.cos(0.7), np.sin(0.7)
    maps = {"saddle": np.array([[1.002, 0.3], [0.0, 0.6]]), "node": np.array([[0.99, 0.2], [0.0, -0.95]]),
            "focus": 0.9 * np.array([[c, -s_], [s_, c]]), "source focus": 1.01 * np.array([[c, -s_], [s_, c]])}
    states = jnp.array([[0.3, -0.2], [0.0, 0.0]])
    for name, a in maps.items():
        matrix = jnp.asarray(a, jnp.float32)
        radius = np.asarray(_spectral_radius(lambda z, m=matrix: m @ z, states, None))
        expected = np.max(np.abs(np.linalg.eigvals(a)))
        np.testing.assert_allclose(radius, expected, rtol=1e-5, err_msg=name)
        assert (radius > 1 + UNSTABLE_MARGIN).all() == (name in ("saddle", "source focus")), name


def test_converging_in_batches_gives_the_grid_evaluation_as_a_whole():
    """Batches of the convergence loop stop at their own slowest end; where the ends stop does not change."""
    model, params, data = untrained("star", "learned", n_points=100)
    batch = jax.tree.map(lambda a: a[None], params)
    common = dict(grid=9, grid_steps=20, threshold=1.0, hold_steps=10, converge_steps=300)
    whole = evaluate_contour(model, batch, jnp.zeros(data.goals.shape[0]), converge_batch=81, **common)
    parts = evaluate_contour(model, batch, jnp.zeros(data.goals.shape[0]), converge_batch=10, **common)
    steps = np.asarray(parts.converged_steps[0])
    assert steps.min() < steps.max()  # some ends stop earlier than others
    np.testing.assert_array_equal(steps, np.asarray(whole.converged_steps[0]))
    np.testing.assert_allclose(np.asarray(parts.converged_ends), np.asarray(whole.converged_ends), atol=1e-5)
