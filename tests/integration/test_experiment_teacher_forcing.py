"""experiments/teacher_forcing.py: the field during training for several teacher-forcing decays."""

import json

import jax
import numpy as np
import pytest


@pytest.fixture(scope="module")
def tf_script(experiment):
    return experiment("teacher_forcing")


def test_writes_one_entry_per_decay_and_snapshot_with_the_latent_check(tf_script, tmp_path):
    out = tmp_path / "tf"
    record = tf_script.main(["--preset", "tiny", "--snapshots", "3,6", "--decays", "1.0,0.5", "--grid", "4",
                             "--grid-steps", "5", "--out", str(out)])
    assert out.with_suffix(".png").stat().st_size > 0
    assert json.loads(out.with_suffix(".json").read_text()) == record
    assert set(record["runs"]) == {"1.0", "0.5"}
    for rows in record["runs"].values():
        assert [r["iteration"] for r in rows] == [3, 6]
        for r in rows:
            assert 0.0 <= r["spurious_pct"] <= 100.0 and np.isfinite(r["rmse"])
            assert r["latent_separation"] > 0.0 and isinstance(r["latent_distinct"], bool)
    # The decayed run's weight has fallen; the kept one has not.
    assert record["runs"]["0.5"][1]["mapping_weight"] < record["runs"]["1.0"][1]["mapping_weight"]
    # The two decays train differently (the decay reaches the loss).
    assert record["runs"]["0.5"][1]["rmse"] != record["runs"]["1.0"][1]["rmse"]


def test_snapshots_do_not_depend_on_the_chunking(tf_script):
    from mamp_jax.config import preset
    from mamp_jax.prepared import prepare_spec

    config = preset("tiny", "multi_condor").replace(select_every=0, iterations=6)
    prepared = prepare_spec("synthetic:two_goals", config)
    coarse = tf_script.snapshots(config, prepared, [3, 6], "coarse", chunk=500)  # one compiled 3-step chunk
    fine = tf_script.snapshots(config, prepared, [3, 6], "fine", chunk=1)
    for a, b in zip(coarse, fine):
        jax.tree.map(lambda u, v: np.testing.assert_allclose(u, v, rtol=1e-5, atol=1e-6), a.net, b.net)
    # And the snapshots are the iterate at each count, not one final state repeated.
    leaves = [jax.tree.leaves(p.net)[0] for p in coarse]
    assert not np.allclose(leaves[0], leaves[1])


@pytest.mark.parametrize("flag, value, message", [("--snapshots", "5,3", "increasing"),
                                                   ("--decays", "1.0,1.5", "(0, 1]")])
def test_bad_snapshots_or_decays_are_refused_before_anything_is_written(tf_script, tmp_path, flag, value, message):
    out = tmp_path / "tf"
    with pytest.raises(ValueError, match=flag) as err:
        tf_script.main(["--preset", "tiny", flag, value, "--out", str(out)])
    assert message in str(err.value)
    assert not out.with_suffix(".png").exists() and not out.with_suffix(".json").exists()
