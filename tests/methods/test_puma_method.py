"""PUMA methods on Euclidean and R^3 x S^3 states: preprocessing on spheres, the manifold step, the loss with
each goal selection, training to convergence from random start poses, and the CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax import manifolds as M
from mamp_jax.config import preset
from mamp_jax.data.poses import make_pose_set
from mamp_jax.data.preprocess import prepare
from mamp_jax.methods import build_model, make_method
from mamp_jax.methods.puma_evaluation import evaluate_pose, orientation_curves, summarize_pose
from mamp_jax.metrics.pose import space_errors
from mamp_jax.model import stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import fit_method, seed_keys


def _pose_data(n_demos=4, n_points=60, window=5, **kw):
    return prepare(make_pose_set("two_poses", n_demos=n_demos, n_points=n_points), n_goals=2, window=window,
                   space="R3xS3", **kw)


def test_prepare_on_r3xs3_keeps_quaternions_unit_continuous_and_unscaled():
    demos = make_pose_set("two_poses", n_demos=4, n_points=60)
    flipped = [d.copy() for d in demos]
    flipped[0][30:, 3:] *= -1.0  # a sign flip halfway: the same rotations
    flipped[1][:, 3:] *= 2.0  # not unit: normalised
    data = prepare(flipped, n_goals=2, window=5, space="R3xS3")
    np.testing.assert_array_equal(data.x_min[3:], -1.0)
    np.testing.assert_array_equal(data.x_max[3:], 1.0)
    q = data.demos[..., 3:]
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.sum(q[:, 1:] * q[:, :-1], axis=-1) > 0)  # continuous again
    np.testing.assert_allclose(data.demos[1, :, 3:], demos[1][:, 3:], atol=1e-6)
    # The sphere coordinates can turn either way, by the largest quaternion step of the demonstrations.
    largest = np.abs(np.diff(q, axis=1)).max()
    np.testing.assert_allclose(data.vel_max[3:], largest, rtol=1e-6)
    np.testing.assert_allclose(data.vel_min[3:], -largest, rtol=1e-6)
    assert np.all(data.x_max[:3] > 100)  # positions normalised to their own box (mm)


def test_bad_spaces_and_degenerate_quaternions_are_named():
    demos = make_pose_set("two_poses", n_demos=2, n_points=30)
    with pytest.raises(ValueError, match=r"space 'R3xS2' has 6 coordinates .* the data has 7"):
        prepare(demos, n_goals=2, window=5, space="R3xS2")
    bad = [d.copy() for d in demos]
    bad[1][7, 3:] = 0.0
    with pytest.raises(ValueError, match=r"demo 1: point 7 has a sphere part \(coordinates 3-6\) of norm 0"):
        prepare(bad, n_goals=2, window=5, space="R3xS3")
    with pytest.raises(ValueError, match="space='Q4'"):
        preset("tiny", "multi_puma").replace(space="Q4")
    with pytest.raises(ValueError, match="learned by the PUMA methods"):
        preset("tiny", "multi_condor").replace(space="R3xS3")
    with pytest.raises(ValueError, match=r"selection_distance='cosine' \(valid: metric, euclidean\)"):
        preset("tiny", "multi_puma").replace(selection_distance="cosine")
    with pytest.raises(ValueError, match="method 'puma' has a single goal"):
        preset("tiny", "puma").replace(n_goals=2)
    assert preset("tiny", "puma").n_goals == 1 and preset("tiny", "multi_puma").n_goals == 2
    with pytest.raises(ValueError, match="unknown pose set 'three_poses'"):
        prepare_spec("poses:three_poses", preset("tiny", "multi_puma"))
    with pytest.raises(ValueError, match="bad option 'demos=3'"):
        prepare_spec("poses:two_poses?demos=3", preset("tiny", "multi_puma"))


def test_the_step_moves_quaternions_on_the_sphere_and_positions_in_the_box():
    config = preset("tiny", "multi_puma").replace(space="R3xS3")
    data = _pose_data()
    model = build_model(config, 7)
    params = model.init(jax.random.key(0), stats_from_dataset(data))
    z = M.uniform_states(jax.random.key(1), 256, M.POSE, low=-1.0, high=1.0)
    for _ in range(20):
        z = model.step_normalized(params, z)
    np.testing.assert_allclose(np.linalg.norm(z[:, 3:], axis=-1), 1.0, atol=1e-5)
    assert np.all(np.abs(z[:, :3]) <= 1.0)
    euclid = build_model(config.replace(space="euclidean", method="multi_condor", latent_dynamics="gaussian"), 7)
    drifted = euclid.step_normalized(params, z)  # the same nets, no sphere: the norm drifts
    assert np.abs(np.linalg.norm(drifted[:, 3:], axis=-1) - 1.0).max() > 1e-4


_SLOW = pytest.mark.slow


# Every selection and both metrics in the default suite; the other three pairs (about 17 s each on 2 cores,
# compilation mostly) with `pytest -m slow`.
@pytest.mark.parametrize("selection, metric", [("task", "euclidean"), ("latent", "spherical"), ("demo", "euclidean"),
                                               pytest.param("task", "spherical", marks=_SLOW),
                                               pytest.param("latent", "euclidean", marks=_SLOW),
                                               pytest.param("demo", "spherical", marks=_SLOW)])
@pytest.mark.parametrize("selection_distance", ["metric", pytest.param("euclidean", marks=_SLOW)])
def test_loss_and_gradient_are_finite_for_every_selection_and_metric(selection, metric, selection_distance):
    config = preset("tiny", "multi_puma").replace(space="R3xS3", goal_selection=selection, distance_metric=metric,
                                                  boundary_weight=1.0, selection_distance=selection_distance)
    data = jax.tree.map(jnp.asarray, _pose_data())
    method = make_method(config, 7)
    params = method.model.init(jax.random.key(0), stats_from_dataset(data))
    (loss, logs), grads = jax.jit(jax.value_and_grad(method.loss, has_aux=True))(params.net, params.stats,
                                                                         jax.random.key(2), data, 0)
    assert np.isfinite(float(loss)) and set(logs) == {"loss", "imitation", "stability", "boundary"}
    assert float(logs["stability"]) > 0  # an untrained encoder breaks the triplet margins
    norms = [float(jnp.linalg.norm(g)) for g in jax.tree.leaves(grads)]
    assert all(np.isfinite(norms)) and max(norms) > 0


def test_on_close_paths_selection_a_and_c_disagree_where_a_demo_passes_another_goal():
    """On `two_points_close` each demo starts next to the other goal: there (a) picks that goal, (c) the goal
    of the demonstration the point lies on (task-space points stand in for latent ones here)."""
    from mamp_jax.methods import puma_losses as puma

    data = prepare(make_pose_set("two_points_close", n_demos=2, n_points=60), n_goals=2, window=5)
    points, ids = data.demos.reshape(-1, 3), np.repeat(data.goal_ids, data.demos.shape[1])
    for demo in range(2):
        start = data.demos[demo, 3][None]
        own = int(data.goal_ids[demo])
        assert int(puma.select_goal_task(start, data.goals)[0]) == 1 - own
        assert int(puma.select_goal_demo(start, points, ids)[0]) == own


@pytest.mark.slow
def test_multi_puma_learns_two_goal_poses_from_random_starts():
    config = preset("tiny", "multi_puma").replace(space="R3xS3", iterations=400, batch_size=64, hidden=128,
                                                  latent_dim=128, window=10, threshold=10.0, grid_steps=600,
                                                  eval_starts=2000)
    prepared = prepare_spec("poses:two_poses?n_demos=6&n_points=100", config)
    result = fit_method(config, prepared.dataset, seed_keys(0, 1), progress=False)
    model = build_model(config, 7)
    ev = evaluate_pose(model, result.params, prepared.demos, prepared.lengths, config)
    metrics = summarize_pose(ev)
    assert metrics["converged_pct"]["mean"] >= 95.0, metrics
    reached = np.bincount(np.asarray(ev.errors.nearest[0]), minlength=2)
    assert reached.min() > 0.1 * reached.sum()  # both goals have a basin
    assert metrics["orientation_rmse_deg"]["mean"] < 10.0 and metrics["rmse"]["mean"] < 30.0
    assert metrics["reached_own_end_pct"]["mean"] == 100.0  # every reproduction ends at its own demo's goal


def test_space_errors_and_orientation_curves_on_other_spheres():
    space = M.from_names(["R2", "S2"])
    goals = np.array([[0.0, 0.0, 0.0, 0.0, 1.0], [10.0, 0.0, 1.0, 0.0, 0.0]])
    tilt = np.radians(3.0)
    states = np.array([[1.0, 0.0, np.sin(tilt), 0.0, np.cos(tilt)], [10.0, 0.0, 0.6, 0.8, 0.0]])
    e = space_errors(states, goals, space, position_tolerance=2.0, angle_tolerance=5.0)
    np.testing.assert_array_equal(e.nearest, [0, 1])
    np.testing.assert_allclose(e.angle_error, [3.0, np.degrees(np.arccos(0.6))], atol=1e-3)
    np.testing.assert_array_equal(e.converged, [True, False])
    q = np.array([[np.cos(0.25), 0.0, 0.0, np.sin(0.25)]])  # 0.5 rad about z
    np.testing.assert_allclose(orientation_curves(jnp.asarray(np.c_[np.zeros((1, 3)), q]), M.POSE),
                               [[0.0, 0.0, np.degrees(0.5)]], atol=1e-4)


@pytest.mark.slow
def test_cli_trains_multi_puma_on_poses_and_writes_pose_figures(tmp_path, monkeypatch):
    from mamp_jax import plot
    from mamp_jax.cli import main

    out = tmp_path / "run"
    assert main(["train", "--method", "multi_puma", "--data", "poses:two_poses?n_demos=4&n_points=60",
                 "--preset", "tiny", "--iterations", "100", "--set", "eval_starts=500", "--out", str(out),
                 "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"converged_pct", "orientation_rmse_deg", "angle_error_p99_deg"} <= set(metrics)
    assert metrics["n_starts"] == 500
    assert json.loads((out / "config.json").read_text())["config"]["space"] == "R3xS3"
    for name in ("pose_paths.png", "pose_errors.png", "losses.png"):
        assert (out / "plots" / name).stat().st_size > 10_000
    # `mamp plot --steps` rolls the drawn paths for that many steps too, not the config's grid_steps.
    drawn = []
    original = plot.pose_paths

    def recording(path, demos, lengths, reproductions, paths, *args, **kwargs):
        drawn.append(np.shape(paths))
        return original(path, demos, lengths, reproductions, paths, *args, **kwargs)

    monkeypatch.setattr(plot, "pose_paths", recording)
    assert main(["plot", "--run", str(out), "--steps", "7"]) == 0
    assert drawn[-1][1] == 8 and (out / "plots" / "seed0_steps7" / "pose_paths.png").is_file()


@pytest.mark.slow
def test_single_goal_puma_on_2d_lasa_uses_the_grid_evaluation(tmp_path):
    from mamp_jax.cli import main

    out = tmp_path / "puma"
    assert main(["train", "--method", "puma", "--data", "lasa:Sshape", "--preset", "tiny", "--iterations", "100",
                 "--out", str(out), "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["n_goals"] == 1 and config["learning_rate"] == 1e-4 and config["stability_loss"] == "triplet"
    assert "goal_stability" in metrics and "converged_pct" not in metrics  # a 2-D grid, not random poses
    assert 0.0 <= metrics["spurious_pct"]["mean"] <= 100.0 and np.isfinite(metrics["rmse"]["mean"])
    assert (out / "plots" / "vector_field.png").is_file()


def _great_circle_demos(goals, n_demos=6, n_points=80, seed=0, jitter=0.0):
    rng = np.random.default_rng(seed)
    s = 1.0 - (1.0 - np.linspace(0.0, 1.0, n_points)) ** 3
    demos = []
    for i in range(n_demos):
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        g = goals[i % len(goals)] + jitter * rng.normal(size=3)
        g /= np.linalg.norm(g)
        angle = np.arccos(np.clip(v @ g, -1.0, 1.0))
        demos.append((np.sin((1 - s)[:, None] * angle) * v + np.sin(s[:, None] * angle) * g) / np.sin(angle))
    return demos


@pytest.mark.slow
def test_goals_on_a_sphere_are_unit_vectors_and_multi_puma_learns_two_directions_on_s2():
    goals = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    jittered = prepare(_great_circle_demos(goals, jitter=0.05), n_goals=2, window=10, space="S2")
    np.testing.assert_allclose(np.linalg.norm(jittered.goals, axis=1), 1.0, atol=1e-6)  # not the centroid's norm
    config = preset("tiny", "multi_puma").replace(space="S2", iterations=400, batch_size=64, hidden=64, latent_dim=64,
                                                  window=10, grid_steps=600, eval_starts=2000)
    data = prepare(_great_circle_demos(goals), n_goals=2, window=10, space="S2")
    result = fit_method(config, data, seed_keys(0, 1), progress=False)
    ev = evaluate_pose(build_model(config, 3), result.params, np.asarray(data.demos), data.lengths, config)
    metrics = summarize_pose(ev)
    assert metrics["converged_pct"]["mean"] >= 95.0, metrics  # within 5 degrees of a goal direction
    np.testing.assert_allclose(np.linalg.norm(np.asarray(ev.ends), axis=-1), 1.0, atol=1e-5)
    assert min(np.bincount(np.asarray(ev.errors.nearest[0]), minlength=2)) > 200
