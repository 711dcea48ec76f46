"""Multi-Condor, its ablations, and the stacked-CONDOR baseline."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax import losses
from mamp_jax.cli import main
from mamp_jax.config import METHODS, preset
from mamp_jax.methods import build_model, make_method
from mamp_jax.methods.condor import references, sample_windows
from mamp_jax.methods.stacked import split_by_goal
from mamp_jax.model import Params, stats_from_dataset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import fit_method, seed_keys

LAIR = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "lair"


@pytest.fixture(scope="module")
def multi_config():
    return preset("tiny", "multi_condor").replace(iterations=60, chunk=30)


@pytest.fixture(scope="module")
def two_goal_data(multi_config):
    return prepare_spec("synthetic:two_goals?n_points=60", multi_config.replace(n_goals=2))


@pytest.fixture(scope="module")
def three_goal_data(multi_config):
    return prepare_spec("synthetic:three_goals?n_points=60", multi_config.replace(n_goals=3))


def test_method_settings_match_the_ablations():
    c = {name: preset("condor", name) for name in METHODS}
    assert c["multi_condor"].latent_dynamics == "gaussian" and c["multi_condor"].mapping_weight > 0
    assert c["multi_condor"].mapping_decay < 1
    assert c["multi_condor_no_tf"].mapping_weight == 0 and c["multi_condor_no_tf"].imitation_weight > 0
    assert c["multi_condor_stability_tf"].imitation_weight == 0 and c["multi_condor_stability_tf"].mapping_weight > 0
    assert c["multi_condor_bc"].stability_weight == 0 and c["multi_condor_bc"].mapping_weight == 0
    assert all(c[m].n_goals >= 2 for m in METHODS if m not in ("condor", "continuous", "puma"))
    assert c["condor"].n_goals == 1 and c["puma"].n_goals == 1
    assert c["continuous"].n_goals == 1 and c["continuous"].latent_dynamics == "circle"  # one curve of goals
    with pytest.raises(ValueError, match="unknown method"):
        preset("condor", "multi_kondor")
    with pytest.raises(ValueError, match="exactly 2"):
        preset("tiny", "multi_condor").replace(latent_dynamics="partitioned", n_goals=3)
    with pytest.raises(ValueError, match="mapping_decay"):
        preset("tiny", "multi_condor").replace(mapping_decay=1.5)


@pytest.mark.parametrize("method", ["multi_condor", "multi_condor_no_tf", "multi_condor_stability_tf",
                                    "multi_condor_bc"])
def test_each_ablation_computes_exactly_its_loss_terms(method, three_goal_data):
    config = preset("tiny", method).replace(n_goals=3)
    m = make_method(config, 2)
    data = jax.tree.map(jnp.asarray, three_goal_data.dataset)
    stats = stats_from_dataset(data)
    net = m.model.init(jax.random.key(0), stats).net
    total, logs = m.loss(net, stats, jax.random.key(1), data, 10)
    expected = config.imitation_weight * logs["imitation"] + config.stability_weight * logs["stability"]
    assert (float(logs["imitation"]) > 0) == (config.imitation_weight > 0)
    assert (float(logs["stability"]) > 0) == (config.stability_weight > 0)
    if config.mapping_weight > 0:
        np.testing.assert_allclose(logs["mapping_weight"], config.mapping_weight * config.mapping_decay**10, rtol=1e-5)
        expected = expected + logs["mapping_weight"] * logs["mapping"]
    else:
        assert "mapping" not in logs
    np.testing.assert_allclose(total, expected, rtol=1e-5)


def test_latent_goals_are_encoded_inside_the_loss_and_teacher_forcing_moves_them(multi_config, three_goal_data):
    """The mapping gradient reaches psi(goal_i): a few steps on the mapping loss alone move every goal."""
    config = multi_config.replace(n_goals=3, imitation_weight=0.0, stability_weight=0.0, mapping_weight=1.0,
                                  mapping_decay=1.0)
    m = make_method(config, 2)
    data = jax.tree.map(jnp.asarray, three_goal_data.dataset)
    stats = stats_from_dataset(data)
    net = m.model.init(jax.random.key(0), stats).net
    refs = references(config, 3)
    before = float(losses.mapping(m.model.latent_goals(Params(net, stats)), refs))
    grad = jax.jit(jax.grad(lambda n: m.loss(n, stats, jax.random.key(1), data, 0)[0]))
    for _ in range(40):
        net = jax.tree.map(lambda p, g: p - 0.05 * g, net, grad(net))
    after_goals = m.model.latent_goals(Params(net, stats))
    assert float(losses.mapping(after_goals, refs)) < 0.5 * before
    # Distinct goals stay distinct.
    d = np.linalg.norm(np.asarray(after_goals)[:, None] - np.asarray(after_goals)[None], axis=-1)
    assert d[~np.eye(3, dtype=bool)].min() > 0.1


def test_teacher_forcing_weight_fades_in_the_logs(multi_config, three_goal_data):
    config = multi_config.replace(n_goals=3, mapping_decay=0.9)
    result = fit_method(config, three_goal_data.dataset, seed_keys(0, 1), progress=False)
    w = result.logs["mapping_weight"][0]
    np.testing.assert_allclose(w, config.mapping_weight * 0.9 ** np.arange(config.iterations), rtol=1e-4)


def test_split_by_goal_pads_and_training_never_samples_padding(three_goal_data):
    data = three_goal_data.dataset
    # Make goal 0 have fewer demos than the others by relabelling one of its demos as goal 1.
    ids = np.asarray(data.goal_ids).copy()
    ids[np.flatnonzero(ids == 0)[0]] = 1
    data = data._replace(goal_ids=ids)
    split = split_by_goal(data)
    counts = np.bincount(ids)
    assert split.demos.shape[:2] == (3, counts.max())
    for k in range(3):
        real = split.lengths[k] > 0
        assert real.sum() == counts[k] and np.all(real[: counts[k]])
        np.testing.assert_array_equal(split.demos[k][real], np.asarray(data.demos)[ids == k])
        np.testing.assert_allclose(split.goals[k, 0], data.goals[k])
    poisoned = split._replace(windows=np.where(split.lengths[..., None, None, None] > 0, split.windows, np.nan))
    windows = jax.vmap(lambda d: sample_windows(jax.random.key(0), d, 512))(jax.tree.map(jnp.asarray, poisoned))
    assert not np.isnan(np.asarray(windows)).any()


def test_stacked_model_applies_the_nearest_goals_model(two_goal_data, rng):
    config = preset("tiny", "stacked_condor")
    model = build_model(config, 2)
    stats = stats_from_dataset(jax.tree.map(jnp.asarray, two_goal_data.dataset))
    params = model.init(jax.random.key(0), stats)
    sub = build_model(config.replace(method="condor", n_goals=1), 2)
    z = jnp.asarray(rng.uniform(-1, 1, (200, 2)), jnp.float32)
    step = model.step_normalized(params, z)
    nearest = np.argmin(_data_distance(z, stats), axis=-1)
    for k in range(2):
        own = sub.step_normalized(Params(jax.tree.map(lambda a, k=k: a[k], params.net), stats), z)
        np.testing.assert_allclose(np.asarray(step)[nearest == k], np.asarray(own)[nearest == k], atol=1e-6)
    assert 0 < (nearest == 0).sum() < len(nearest)


def _data_distance(z, stats):
    scale = (np.asarray(stats.x_max) - np.asarray(stats.x_min)) / 2
    return np.linalg.norm((np.asarray(z)[:, None] - np.asarray(stats.goals)[None]) * scale, axis=-1)


@pytest.mark.slow
def test_stacked_condor_trains_one_model_per_goal_and_seed(two_goal_data):
    config = preset("tiny", "stacked_condor").replace(iterations=30, chunk=30)
    result = fit_method(config, two_goal_data.dataset, seed_keys(0, 3), progress=False)
    leaf = jax.tree.leaves(result.params.net)[0]
    assert leaf.shape[:2] == (3, 2)
    assert result.params.stats.goals.shape == (3, 2, 2)
    assert result.logs["loss"].shape == (3, 30) and result.selected_step.shape == (3,)
    # Different seeds and goals got different initialisations.
    flat = np.asarray(leaf).reshape(6, -1)
    assert len({row.tobytes() for row in flat}) == 6


@pytest.mark.slow
@pytest.mark.skipif(not LAIR.is_dir(), reason="LAIR demonstrations not found in ../shared")
def test_cli_trains_multi_condor_on_unseen_user_files(tmp_path, capsys):
    """Demonstrations never seen by the project, as a user would bring them: .npy files and --goals N."""
    from mamp_jax.data import load_spec
    from mamp_jax.data.crossings import crossing_pairs

    demos, _ = load_spec(f"mix:files:{LAIR / 'mountain'}+files:{LAIR / 'G_angle'}")  # shapes drawn over each other
    folder = tmp_path / "my_demos"
    folder.mkdir()
    for i, d in enumerate(demos):
        np.save(folder / f"demo_{i}.npy", d)
    out = tmp_path / "run"
    code = main(["train", "--method", "multi_condor", "--data", f"files:{folder}", "--goals", "2", "--preset", "tiny",
                 "--iterations", "30", "--out", str(out), "--no-progress", "--set", "grid=6", "grid_steps=10"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["n_goals"] == 2 and config["config"]["method"] == "multi_condor"
    for key in ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance"):
        assert np.isfinite(metrics[key]["mean"])
    assert (out / "plots" / "vector_field.png").stat().st_size > 0
    # The data check: demo pairs of different goals, and those whose paths cross (counted on the raw files,
    # one goal per shape), reported in metrics.json and, when there are any, on stderr.
    n_first = len(load_spec(f"files:{LAIR / 'mountain'}")[0])
    shape_of = [0] * n_first + [1] * (len(demos) - n_first)
    crossing = len(crossing_pairs(demos, shape_of))
    assert {k: metrics["data"][k] for k in ("crossing_pairs", "pairs_of_different_goals")} == {
        "crossing_pairs": crossing, "pairs_of_different_goals": n_first * (len(demos) - n_first)}
    assert all(set(note) == {"kind", "items", "message"} for note in metrics["data"]["notes"])
    assert crossing > 0
    assert f"note: {crossing} of {n_first * (len(demos) - n_first)} pairs" in capsys.readouterr().err


def test_partitioned_system_trains_with_its_prior(two_goal_data):
    """The partitioned ("well-known") variant: its prior replaces the reference-point mapping loss."""
    config = preset("tiny", "multi_condor").replace(latent_dynamics="partitioned", encoder_output="linear",
                                                    mapping_decay=1.0, n_goals=2)
    m = make_method(config, 2)
    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    stats = stats_from_dataset(data)
    net = m.model.init(jax.random.key(0), stats).net
    _, logs = m.loss(net, stats, jax.random.key(1), data, 0)
    np.testing.assert_allclose(logs["mapping"], losses.partitioned_prior(m.model.latent_goals(Params(net, stats))),
                               rtol=1e-5)
    # A linear encoder output can reach the double well's -1 (CONDOR's GELU output cannot go below -0.17).
    grad = jax.jit(jax.grad(lambda n: m.loss(n, stats, jax.random.key(1), data, 0)[0]))
    for _ in range(60):
        net = jax.tree.map(lambda p, g: p - 0.05 * g, net, grad(net))
    goals = np.asarray(m.model.latent_goals(Params(net, stats)))
    assert goals[0, -1] < -0.5 and goals[1, -1] > 0.5
