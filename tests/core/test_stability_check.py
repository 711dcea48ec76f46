"""The goal-stability check (mamp_jax.metrics.stability and the evaluate report): it passes what is stable
and flags what is not, on analytic maps with known answers, on hand-built models through ``evaluate``,
and on trained models: a multistable one and an imitation-only one on crossing demonstrations."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.config import preset
from mamp_jax.evaluate import evaluate, goal_report, summarize
from mamp_jax.methods import build_model
from mamp_jax.metrics.stability import GoalLinearization, classify, goal_linearization, goal_stability
from mamp_jax.model import Params, Stats
from mamp_jax.pipeline import evaluate_job, train_job

GOALS = jnp.asarray([[-0.4, 0.1], [0.5, -0.3]], jnp.float32)
DT = 0.1


def nearest(x, goals=GOALS):
    return goals[jnp.argmin(jnp.sum((x - goals) ** 2, axis=-1))]


def linear_map(matrix, shift=0.0, goals=GOALS):
    """``F(x) = x + DT * A (x - g - shift)`` around the nearest goal ``g``: fixed point ``g + shift``."""
    matrix = jnp.asarray(matrix, jnp.float32)
    return lambda x: x + DT * matrix @ (x - nearest(x, goals) - shift)


# ---------------------------------------------------------------------------------------------- analytic maps


def test_stable_linear_map_passes_with_numpys_eigenvalues():
    matrix = np.array([[-1.0, 2.0], [0.0, -3.0]])
    result = goal_stability(linear_map(matrix), GOALS, scale=jnp.asarray([10.0, 20.0]), tolerance=0.5)
    expected = np.sort_complex(np.linalg.eigvals(DT * matrix))
    for eigenvalues in result.eigenvalues:
        np.testing.assert_allclose(np.sort_complex(eigenvalues), expected, atol=1e-6)
        assert eigenvalues.real[0] >= eigenvalues.real[-1]  # sorted, largest real part first
    np.testing.assert_allclose(result.max_real, -0.1, atol=1e-6)
    np.testing.assert_allclose(result.spectral_radius, 0.9, atol=1e-6)
    np.testing.assert_allclose(result.residual, 0.0, atol=1e-6)
    np.testing.assert_allclose(result.offset, 0.0, atol=1e-5)
    assert result.stable.tolist() == [True, True]


def test_complex_eigenvalues_of_a_3d_spiral_match_numpy():
    rotation = np.array([[-0.5, -2.0, 0.0], [2.0, -0.5, 0.0], [0.0, 0.3, -1.5]])
    goals = jnp.asarray([[0.1, 0.2, -0.3]], jnp.float32)
    result = goal_stability(linear_map(rotation, goals=goals), goals)
    expected = np.linalg.eigvals(DT * rotation)
    np.testing.assert_allclose(np.sort_complex(result.eigenvalues[0]), np.sort_complex(expected), atol=1e-6)
    assert np.abs(result.eigenvalues[0].imag).max() == pytest.approx(0.2, abs=1e-6)
    assert result.stable.tolist() == [True]


def test_saddle_is_flagged():
    result = goal_stability(linear_map(np.diag([-1.0, 0.5])), GOALS, tolerance=0.5)
    np.testing.assert_allclose(result.max_real, 0.05, atol=1e-6)
    np.testing.assert_allclose(result.spectral_radius, 1.05, atol=1e-6)
    assert result.near_equilibrium.all()  # an equilibrium, but not a stable one
    assert not result.stable.any()


def test_overshooting_step_is_flagged_although_every_real_part_is_negative():
    """``Re(lambda) < 0`` is the continuous criterion; the discrete map also needs ``rho(J_F) < 1``."""
    result = goal_stability(linear_map(np.diag([-1.0, -25.0])), GOALS)  # J_F eigenvalues 0.9 and -1.5
    assert np.all(result.max_real < 0)
    np.testing.assert_allclose(result.spectral_radius, 1.5, atol=1e-5)
    assert not result.stable.any()


def test_fixed_point_away_from_the_goal_is_flagged_by_its_offset():
    shift = jnp.asarray([0.03, -0.04])  # normalised units; x 10 -> 0.5 data units from the goal
    step = linear_map(np.diag([-1.0, -2.0]), shift)
    result = goal_stability(step, GOALS, scale=10.0, tolerance=0.3)
    np.testing.assert_allclose(result.offset, 0.5, rtol=1e-4)  # exact for a linear map: one Newton step
    np.testing.assert_allclose(result.residual, 10 * DT * np.hypot(0.03, 0.08), rtol=1e-4)
    assert np.all(result.max_real < 0) and not result.stable.any()
    assert goal_stability(step, GOALS, scale=10.0, tolerance=0.6).stable.all()


def test_drift_without_a_fixed_point_and_a_diverged_map_are_flagged():
    drift = goal_stability(lambda x: x + 0.01, GOALS, tolerance=1.0)  # J - I = 0: no isolated fixed point
    assert np.all(np.isinf(drift.offset)) and not drift.stable.any()
    nan = goal_stability(lambda x: x * jnp.nan, GOALS, tolerance=1.0)
    assert np.all(np.isnan(nan.max_real)) and not nan.stable.any()


def test_radius_sees_through_an_equilibrium_regularised_to_be_degenerate():
    """``F(x) = x - a u |u|^2 / (|u|^2 + delta)``, ``u = x - g`` (StableNODE's correction near a goal): the exact
    Jacobian at the goal is ``I`` (eigenvalues of ``J - I`` are 0, flagged), the one at radius 1e-3 is ``-a``."""
    a, delta = 0.05, 1e-10

    def step(x):
        u = x - nearest(x)
        r2 = jnp.sum(u**2)
        return x - a * u * r2 / (r2 + delta)

    exact = goal_stability(step, GOALS, tolerance=1.0)
    np.testing.assert_allclose(exact.max_real, 0.0, atol=1e-6)
    assert not exact.stable.any()
    probed = goal_stability(step, GOALS, tolerance=1.0, radius=1e-3)
    np.testing.assert_allclose(probed.eigenvalues.real, -a, atol=1e-4)
    assert probed.stable.all()


def test_classify_handles_leading_run_axes():
    runs = [goal_linearization(linear_map(np.diag(d)), GOALS, tolerance=0.1) for d in ([-1.0, -2.0], [-1.0, 1.0])]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *runs)
    assert isinstance(stacked, GoalLinearization)
    result = classify(stacked)
    assert result.eigenvalues.shape == (2, 2, 2)
    assert result.stable.tolist() == [[True, True], [False, False]]


# -------------------------------------------------------------------------- hand-built models through evaluate


def hand_built(matrices):
    """A model whose normalised policy is :func:`linear_map` of ``params.net['A']``, saturated to the box, and
    params with one run per matrix; the workspace is ``[0, 100]^2`` (scale 50 per axis)."""
    model = build_model(preset("tiny", "multi_condor").replace(goal_equilibria="learned"), 2)  # its own step

    def step(params, z):
        return jnp.clip(z + DT * params.net["A"] @ (z - nearest(z, params.stats.goals)), -1.0, 1.0)

    model = model._replace(step_normalized=step)
    n = len(matrices)
    stats = Stats(jnp.zeros((n, 2)), jnp.full((n, 2), 100.0), jnp.full((n, 2), -0.1), jnp.full((n, 2), 0.1),
                  jnp.broadcast_to(GOALS, (n, 2, 2)))
    params = Params({"A": jnp.asarray(np.stack(matrices), jnp.float32)}, stats)
    demos = np.stack([np.linspace([10.0, 50.0], [30.0, 55.0], 20), np.linspace([90.0, 10.0], [75.0, 35.0], 20)])
    return model, params, demos, np.array([20, 20])


def test_evaluate_reports_stable_and_saddle_goals():
    model, params, demos, lengths = hand_built([np.diag([-1.0, -2.0]), np.diag([-1.0, 0.5])])
    ev = evaluate(model, params, demos, lengths, grid=12, grid_steps=200, threshold=1.0)
    report = goal_report(ev)
    assert report.stable.tolist() == [[True, True], [False, False]]
    # Central differences (evaluate's GOAL_RADIUS) in float32: exact for a linear map up to ~1e-5.
    np.testing.assert_allclose(report.max_real, [[-0.1, -0.1], [0.05, 0.05]], atol=1e-4)

    metrics = json.loads(json.dumps(summarize(ev)))  # JSON-ready
    assert metrics["goals_stable"] is False
    stability = metrics["goal_stability"]
    assert stability["per_seed"] == [True, False]
    np.testing.assert_allclose(stability["max_real"]["per_seed"], [-0.1, 0.05], atol=1e-4)
    np.testing.assert_allclose(stability["spectral_radius"]["per_seed"], [0.9, 1.05], atol=1e-4)
    goal = stability["goals"][1][0]
    assert goal["stable"] is False and goal["near_equilibrium"] is True
    np.testing.assert_allclose(sorted(e[0] for e in goal["eigenvalues"]), [-0.1, 0.05], atol=1e-4)
    # The grid sees the saddle too (its unstable manifold leads to the box's walls); the stable run is clean.
    assert metrics["spurious_pct"]["per_seed"][0] == 0.0 and metrics["spurious_pct"]["per_seed"][1] > 0.0


def test_evaluate_reports_the_offset_in_data_units():
    shift = np.array([0.02, 0.0])  # normalised -> 1 data unit (scale 50)

    model, params, demos, lengths = hand_built([np.diag([-1.0, -2.0])])
    shifted = params._replace(stats=params.stats._replace(goals=params.stats.goals - shift))
    # The map's fixed points stay at GOALS; the goals the check is told about moved by `shift`.
    model = model._replace(step_normalized=lambda p, z: jnp.clip(z + DT * p.net["A"] @ (z - nearest(z)), -1, 1))
    for threshold, stable in ((0.5, False), (2.0, True)):
        metrics = summarize(evaluate(model, shifted, demos, lengths, grid=4, grid_steps=5, threshold=threshold))
        assert metrics["goals_stable"] is stable
        np.testing.assert_allclose(metrics["goal_stability"]["offset"]["per_seed"], [1.0], rtol=1e-3)


def test_goals_with_displaced_equilibria_are_reported_as_displaced_with_their_distances():
    """The basins are right (every start ends beside its own goal) but each goal's equilibrium sits 3 data
    units from it, beyond the 1-unit threshold: the grid counts the starts spurious *at a displaced goal*, the
    report gives each goal's 3-unit offset, and the equilibria it found are the map's fixed points."""
    shift = np.array([0.06, 0.0])  # normalised -> 3 data units (scale 50)
    model, params, demos, lengths = hand_built([np.diag([-1.0, -2.0])])
    shifted = params._replace(stats=params.stats._replace(goals=params.stats.goals - shift))
    model = model._replace(step_normalized=lambda p, z: jnp.clip(z + DT * p.net["A"] @ (z - nearest(z)), -1, 1))
    ev = evaluate(model, shifted, demos, lengths, grid=10, grid_steps=400, threshold=1.0)
    metrics = summarize(ev)
    assert metrics["spurious_pct"]["mean"] == 100.0 and metrics["spurious_displaced_pct"]["mean"] == 100.0
    assert metrics["spurious_moving_pct"]["mean"] == 0.0 and metrics["goals_stable"] is False
    offsets = [g["offset"] for g in metrics["goal_stability"]["goals"][0]]
    np.testing.assert_allclose(offsets, [3.0, 3.0], rtol=1e-3)
    np.testing.assert_allclose(np.asarray(ev.goals.equilibrium[0]), np.asarray(GOALS), atol=1e-5)
    # Every start is attributed to the goal whose displaced equilibrium holds it.
    ends_goal = np.argmin(np.linalg.norm(np.asarray(ev.grid.ends[0])[:, None] - 50.0 * (np.asarray(GOALS) + 1.0),
                                         axis=-1), axis=-1)
    np.testing.assert_array_equal(np.asarray(ev.grid.nearest_goal[0]), ends_goal)


def test_newton_from_the_goal_finds_the_nearest_equilibrium_not_a_far_one():
    """``F(x) = x + 0.1 (0.01 + 0.001 u - u^2, -v)``: fixed points at u = -0.0995 and 0.1005, nearly flat at the
    goal u = 0, where one Newton step would land at u = -10. The damped iterations stop at the fixed point
    0.0995 away."""
    def step(x):
        u, v = x[0], x[1]
        return x + 0.1 * jnp.stack([0.01 + 0.001 * u - u**2, -v])

    lin = goal_linearization(step, jnp.array([[0.0, 0.0]]))
    root = (0.001 - np.sqrt(0.001**2 + 0.04)) / 2.0
    np.testing.assert_allclose(np.asarray(lin.equilibrium[0]), [root, 0.0], atol=1e-5)
    assert float(lin.offset[0]) == pytest.approx(abs(root), abs=1e-5)


# ------------------------------------------------------------------------------------------------ trained models

# The same small networks and budget for both; 2 seeds each, trained in one vmapped program.
TRAINED = dict(iterations=1500, chunk=1500, grid=20, grid_steps=300)


def crossing_demos(tmp_path):
    """Two goals, A (50, 50) and B (50, 90): A's demonstrations come in from the left and the right, B's
    come up from below and pass straight through A at full speed. No first-order field can both stop at
    A and carry B's demonstrations through it."""

    def line(a, b, n=60):
        s = 1.0 - (1.0 - np.linspace(0.0, 1.0, n)) ** 2  # ease-out: the speed falls to zero at the end
        return np.asarray(a) + s[:, None] * (np.asarray(b) - np.asarray(a))

    demos = [line((x0, 50.0 + d), (50.0, 50.0)) for x0 in (10.0, 90.0) for d in (-4.0, 0.0, 4.0)]
    demos += [line((50.0 + d, 10.0), (50.0, 90.0)) for d in (-3.0, 0.0, 3.0)]
    path = tmp_path / "crossing.npy"
    np.save(path, np.stack(demos))
    return f"files:{path}"


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    config = preset("tiny", "multi_condor").replace(**TRAINED)
    return out, train_job(config, "synthetic:two_goals", out, n_seeds=2, progress=False)


@pytest.fixture(scope="module")
def bad_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bad")
    config = preset("tiny", "multi_condor_bc").replace(**TRAINED)  # imitation only
    return out, train_job(config, crossing_demos(out), out, n_seeds=2, progress=False)


@pytest.mark.slow
def test_multistable_model_passes(good_run):
    out, metrics = good_run
    assert metrics["goals_stable"] is True
    assert metrics["goal_stability"]["per_seed"] == [True, True]
    assert metrics["spurious_pct"]["per_seed"] == [0.0, 0.0]
    for run in metrics["goal_stability"]["goals"]:
        for goal in run:
            assert goal["max_real"] < 0 and goal["spectral_radius"] < 1 and goal["offset"] < 2.0
    assert json.loads((out / "metrics.json").read_text())["goals_stable"] is True


@pytest.mark.slow
def test_imitation_only_model_on_crossing_demos_is_flagged(bad_run):
    out, metrics = bad_run
    assert metrics["goals_stable"] is False
    per_seed = metrics["goal_stability"]["per_seed"]
    spurious = metrics["spurious_pct"]["per_seed"]
    own_goal = metrics["own_goal_pct"]["per_seed"]
    # Every seed pays for the crossing somewhere: either the field is not multistable (an unstable goal or
    # spurious end states), or it is, and then some demonstrations' reproductions are captured by the other
    # goal. A seed may take either way out, so the stability check alone need not flag each one.
    assert all(not stable or pct > 0 or own < 100.0 for stable, pct, own in zip(per_seed, spurious, own_goal))
    assert json.loads((out / "metrics.json").read_text())["goals_stable"] is False


def test_evaluate_job_writes_the_same_report(bad_run, tmp_path):
    out, metrics = bad_run
    again = evaluate_job(out, out_file=tmp_path / "eval.json")
    assert again["goals_stable"] == metrics["goals_stable"]
    assert again["goal_stability"]["per_seed"] == metrics["goal_stability"]["per_seed"]
    np.testing.assert_allclose(again["goal_stability"]["max_real"]["per_seed"],
                               metrics["goal_stability"]["max_real"]["per_seed"], atol=1e-4)
