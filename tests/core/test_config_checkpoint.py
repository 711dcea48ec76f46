"""Config overrides and checkpoints."""

import os

import jax
import numpy as np
import pytest

from mamp_jax.checkpoint import atomic_write, load_params, load_run, save_run
from mamp_jax.config import Config, parse_overrides, preset
from mamp_jax.model import make_model, stats_from_dataset


def test_unknown_config_key_is_named():
    with pytest.raises(ValueError, match="unknown config key.*lerning_rate"):
        Config().replace(lerning_rate=1.0)
    with pytest.raises(ValueError, match="unknown config key 'bogus'"):
        parse_overrides(["bogus=1"])


def test_overrides_are_typed():
    out = parse_overrides(["iterations=12", "learning_rate=1e-3", "adaptive_gains=false", "stability_loss=triplet"])
    assert out == {"iterations": 12, "learning_rate": 1e-3, "adaptive_gains": False, "stability_loss": "triplet"}
    with pytest.raises(ValueError, match="iterations"):
        parse_overrides(["iterations=many"])
    with pytest.raises(ValueError, match="key=value"):
        parse_overrides(["iterations"])


def test_invalid_values_are_rejected():
    with pytest.raises(ValueError, match="window"):
        Config(window=1)
    with pytest.raises(ValueError, match="stability_loss"):
        Config(stability_loss="hinge")
    with pytest.raises(ValueError, match="preset"):
        preset("huge")
    with pytest.raises(ValueError, match="single attractor"):
        Config(n_goals=2)
    with pytest.raises(ValueError, match="lr_final_fraction=1.5"):
        Config(lr_final_fraction=1.5)


def test_condor_preset_matches_the_published_settings():
    c = preset("condor")
    assert (c.batch_size, c.window, c.learning_rate, c.weight_decay) == (250, 15, 4.9e-4, 1e-4)
    assert (c.stability_weight, c.margin, c.gain_max, c.iterations) == (0.93, 0.0333, 0.0997, 41000)
    assert (c.hidden, c.n_layers, c.latent_dim) == (300, 3, 300)


def test_the_fast_preset_anchors_and_trains_longer_only_the_multi_goal_point_fields():
    # Where a method's goals are fixed another way (StableNODE's Lyapunov correction), are poses, or are one
    # goal a demonstration ends on, the fast preset keeps the learned step. A contour is anchored by its
    # method at every preset.
    anchored = {m for m in ("condor", "multi_condor", "multi_condor_no_tf", "stacked_condor", "stable_node",
                            "continuous", "multi_puma") if preset("fast", m).goal_equilibria == "anchored"}
    assert anchored == {"multi_condor", "multi_condor_no_tf", "stacked_condor", "continuous"}
    assert all(preset(p, "continuous").goal_equilibria == "anchored" for p in ("quick", "condor", "tiny"))
    assert (preset("fast", "condor").iterations, preset("fast", "multi_condor").iterations) == (4000, 8000)
    assert preset("quick", "multi_condor").goal_equilibria == "learned"


def test_checkpoint_round_trip_is_bit_exact(tmp_path, tiny_config, two_goal_data):
    model = make_model(tiny_config, 2)
    params = jax.vmap(lambda k: model.init(k, stats_from_dataset(two_goal_data.dataset)))(
        jax.random.split(jax.random.key(0), 3))
    save_run(tmp_path / "run", params, tiny_config, {"data": "synthetic:two_goals"})
    loaded, config, meta = load_run(tmp_path / "run")
    assert config == tiny_config and meta["data"] == "synthetic:two_goals"
    a, b = jax.tree.leaves(params), jax.tree.leaves(loaded)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert np.asarray(x).dtype == np.asarray(y).dtype
    # Loaded params drive the model exactly like the originals.
    first = jax.tree.map(lambda v: np.asarray(v)[0], loaded)
    x = np.array([[10.0, 20.0]], np.float32)
    np.testing.assert_array_equal(model.policy(first, x), model.policy(jax.tree.map(lambda v: v[0], params), x))


def test_bad_checkpoints_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="no config.json"):
        load_run(tmp_path)
    (tmp_path / "params.msgpack").write_bytes(b"not msgpack at all")
    with pytest.raises(ValueError, match="params.msgpack"):
        load_params(tmp_path / "params.msgpack")
    (tmp_path / "config.json").write_text("{broken")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_run(tmp_path)


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    class Boom(bytes):
        pass

    target = tmp_path / "out.bin"
    atomic_write(target, b"old")

    def failing_write():
        import mamp_jax.checkpoint as ck

        real = ck.os.fdopen

        def fdopen(fd, mode):
            f = real(fd, mode)
            f.write(b"partial")
            f.close()
            raise OSError("disk full")

        ck.os.fdopen = fdopen
        try:
            atomic_write(target, b"new")
        finally:
            ck.os.fdopen = real

    with pytest.raises(OSError, match="disk full"):
        failing_write()
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["out.bin"]


def test_atomic_write_gives_the_usual_permissions(tmp_path):
    import os
    import stat

    from mamp_jax.checkpoint import atomic_write

    atomic_write(tmp_path / "a.json", "{}")
    mode = stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode)
    mask = os.umask(0)
    os.umask(mask)
    assert mode == 0o666 & ~mask  # not mkstemp's 0600
