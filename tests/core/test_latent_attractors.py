"""Whether the designed latent system keeps one attractor per latent goal (mamp_jax.metrics.latent)."""

import jax
import numpy as np
import pytest

from mamp_jax import dynamics
from mamp_jax.config import preset
from mamp_jax.metrics import latent_attractors, model_latent_attractors
from mamp_jax.metrics.latent import DRIFT_TOLERANCE, summarize_latent
from mamp_jax.model import make_model, stats_from_dataset
from mamp_jax.prepared import prepare_spec


def _gaussian(gain=0.1, sigma=1.0):
    return lambda y, goals: dynamics.gaussian_mixture(y, goals, dynamics.MixtureParams(gain, sigma))


def test_goals_apart_keep_their_attractors_and_close_goals_merge_into_one(rng):
    dim = 12
    directions = np.linalg.qr(rng.normal(size=(dim, 3)))[0].T  # three orthonormal directions
    apart = latent_attractors(_gaussian(), 2.5 * directions, steps=3000)
    assert bool(apart.distinct) and apart.nearest.tolist() == [0, 1, 2]
    assert np.all(apart.drift < 0.01 * apart.separation)
    np.testing.assert_allclose(apart.separation, 2.5 * np.sqrt(2), rtol=1e-5)
    # Well inside one sigma of each other (the field's wells merge below about sigma * sqrt(2)): the flow
    # from every latent goal ends at one point between them.
    close = latent_attractors(_gaussian(), 0.3 * directions, steps=3000)
    assert not bool(close.distinct)
    # The common end is the goals' centroid: 0.3 * sqrt(2/3) from each of three orthonormal points.
    np.testing.assert_allclose(close.drift, 0.3 * np.sqrt(2 / 3), rtol=0.02)
    assert np.all(close.drift > DRIFT_TOLERANCE * close.separation)


def test_model_report_keeps_run_axes_and_matches_each_run():
    config = preset("tiny", "multi_condor").replace(n_goals=2)
    model = make_model(config, 2)
    stats = stats_from_dataset(prepare_spec("synthetic:two_goals?n_points=60", config).dataset)
    params = jax.vmap(lambda k: model.init(k, stats))(jax.random.split(jax.random.key(3), 3))
    params = jax.tree_util.tree_map(lambda a: a.reshape((3, 1) + a.shape[1:]), params)  # (runs, seeds) axes
    report = model_latent_attractors(model, params, steps=200)
    assert report.separation.shape == (3, 1) and report.drift.shape == (3, 1, 2)
    for i in range(3):
        one = jax.tree_util.tree_map(lambda a, i=i: a[i, 0], params)
        alone = latent_attractors(lambda y, g, p=one: model.latent_field(p, y, g), model.latent_goals(one), steps=200)
        np.testing.assert_allclose(report.drift[i, 0], alone.drift, rtol=1e-4, atol=1e-6)
        assert bool(report.distinct[i, 0]) == bool(alone.distinct)
    summary = summarize_latent(report)
    assert len(summary["distinct"]) == 3 and summary["tolerance"] == DRIFT_TOLERANCE
    np.testing.assert_allclose(summary["max_drift_ratio"],
                               (report.drift / report.separation[..., None]).max(-1).ravel())


@pytest.mark.parametrize("goals, steps, match", [(np.zeros((1, 4)), 10, "n_goals >= 2"),
                                                  (np.zeros(4), 10, "latent_goals"),
                                                  (np.eye(2, 4), 0, "steps")])
def test_bad_input_names_the_argument(goals, steps, match):
    with pytest.raises(ValueError, match=match):
        latent_attractors(_gaussian(), goals, steps=steps)
