"""Interrupted runs resume bit for bit, NaN/inf stops a run where it happened, gradient clipping, determinism."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mamp_jax import pipeline, trainer
from mamp_jax.checkpoint import TRAIN_STATE_FILE, load_progress, save_progress
from mamp_jax.cli import main
from mamp_jax.config import preset
from mamp_jax.training import NumericalFault, fit, make_optimizer, seed_keys

# Selection on, so the resumed state must also carry the best model and score so far.
SMALL = dict(iterations=120, chunk=30, select_every=30, select_grid=4, select_steps=40)


class Interrupt(Exception):
    pass


def _leaves_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


# float16 layers with a scale that overflows at first: the loss scale's state (scale, good steps, skipped
# steps) must come back from the checkpoint too.
@pytest.mark.parametrize("precision", [{}, pytest.param({"activation_dtype": "float16", "loss_scale": 2.0**40,
                                                         "loss_scale_period": 25}, marks=pytest.mark.slow)])
def test_interrupted_fit_resumes_to_the_uninterrupted_result_bit_for_bit(tmp_path, two_goal_data, precision):
    config = preset("tiny", "multi_condor").replace(**SMALL, **precision)
    data, keys = two_goal_data.dataset, seed_keys(4, 2)
    whole = fit(config, data, keys, progress=False)

    def stop_after_two(p):
        if p.chunks_done == 2:
            save_progress(tmp_path / "state.npz", p)
            raise Interrupt

    with pytest.raises(Interrupt):
        fit(config, data, keys, progress=False, on_chunk=stop_after_two)
    saved = load_progress(tmp_path / "state.npz")
    assert saved.chunks_done == 2 and saved.iterations_done == 60
    resumed = fit(config, data, keys, progress=False, resume=saved)
    _leaves_equal(whole.params, resumed.params)
    for name in whole.logs:
        np.testing.assert_array_equal(whole.logs[name], resumed.logs[name])
    np.testing.assert_array_equal(whole.selected_step, resumed.selected_step)
    if precision:
        assert np.all(whole.skipped_steps > 0)
        np.testing.assert_array_equal(whole.skipped_steps, resumed.skipped_steps)


def test_resume_with_another_config_is_a_clear_error(tmp_path, two_goal_data):
    config = preset("tiny", "multi_condor").replace(**SMALL)
    fit(config, two_goal_data.dataset, seed_keys(0, 1), progress=False,
        on_chunk=lambda p: save_progress(tmp_path / "s.npz", p) if p.chunks_done == 1 else None)
    saved = load_progress(tmp_path / "s.npz")
    with pytest.raises(ValueError, match="resume: saved array"):
        fit(config.replace(hidden=16), two_goal_data.dataset, seed_keys(0, 1), progress=False, resume=saved)
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.npz: not a mamp_jax training checkpoint"):
        load_progress(tmp_path / "junk.npz")


def _cli_args(out, *extra):
    return ["train", "--method", "multi_condor", "--data", "synthetic:two_goals?n_points=60", "--preset", "tiny",
            "--iterations", "120", "--no-progress", "--out", str(out),
            "--set", "chunk=30", "checkpoint_every=30", "grid=6", "grid_steps=20", *extra]


@pytest.mark.slow
def test_cli_resume_after_a_kill_gives_the_same_run_directory(tmp_path, monkeypatch, capsys):
    assert main(_cli_args(tmp_path / "whole")) == 0

    # Simulate a kill right after the second checkpoint was written.
    real_save = pipeline.save_progress
    saves = []

    def save_then_die(path, p):
        real_save(path, p)
        saves.append(p.iterations_done)
        if len(saves) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "save_progress", save_then_die)
    out = tmp_path / "cut"
    assert main(_cli_args(out)) == 130
    assert f"mamp train --resume {out}" in capsys.readouterr().err
    meta = json.loads((out / "config.json").read_text())
    assert meta["status"] == "interrupted" and saves[:2] == [30, 60]
    assert not (out / "metrics.json").exists() and not (out / "params.msgpack").exists()

    monkeypatch.setattr(pipeline, "save_progress", real_save)
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert json.loads((out / "config.json").read_text())["status"] == "complete"
    assert not (out / TRAIN_STATE_FILE).exists()
    assert (out / "params.msgpack").read_bytes() == (tmp_path / "whole" / "params.msgpack").read_bytes()
    a = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    b = json.loads((out / "metrics.json").read_text())
    for key in ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance"):
        assert a[key] == b[key]
    assert b["run"]["resumed_from_iteration"] == 60
    # A finished run is not resumed again.
    assert main(["train", "--resume", str(out), "--no-progress"]) == 2
    assert "already complete" in capsys.readouterr().err


def _poisoned_make_method(bad_step: int):
    real = trainer.make_method

    def make_method(config, dim, layers=None):
        method = real(config, dim, layers)

        def loss(net, stats, key, data, step):
            value, aux = method.loss(net, stats, key, data, step)
            poison = jnp.where(step >= bad_step, jnp.nan, 1.0)
            return value * poison, {k: v * poison for k, v in aux.items()}

        return method._replace(loss=loss)

    return make_method


def test_nan_stops_training_at_its_iteration_and_keeps_the_last_good_state(monkeypatch, two_goal_data):
    monkeypatch.setattr(trainer, "make_method", _poisoned_make_method(37))  # step 37 = the 38th iteration
    config = preset("tiny", "multi_condor").replace(**SMALL)
    with pytest.raises(NumericalFault, match="non-finite loss at iteration 38") as info:
        fit(config, two_goal_data.dataset, seed_keys(0, 2), progress=False)
    fault = info.value
    assert fault.iteration == 38 and fault.runs == [0, 1]
    assert set(fault.terms) >= {"loss"} and np.isnan(fault.terms["loss"][0])
    assert fault.last_good.chunks_done == 1 and fault.last_good.iterations_done == 30
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(fault.last_good.state.net))


def test_cli_nan_exits_3_with_fault_report_and_last_good_checkpoint(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(trainer, "make_method", _poisoned_make_method(70))
    out = tmp_path / "nan"
    assert main(_cli_args(out)) == 3
    assert "non-finite loss at iteration 71" in capsys.readouterr().err
    report = json.loads((out / "fault.json").read_text())
    assert report["iteration"] == 71
    assert json.loads((out / "config.json").read_text())["status"] == "diverged"
    assert load_progress(out / TRAIN_STATE_FILE).iterations_done == 60  # the last good chunk
    assert not (out / "metrics.json").exists()


def test_gradient_clipping_clips_before_adamw():
    params = {"w": jnp.zeros(3)}
    grads = [{"w": jnp.array([300.0, 0.0, 400.0])}, {"w": jnp.array([1.0, 0.0, 0.0])}]  # norms 500, 1
    config = preset("tiny")

    def updates(opt, gs):
        state, out = opt.init(params), []
        for g in gs:
            u, state = opt.update(g, state, params)
            out.append(u["w"])
        return out

    clipped = updates(make_optimizer(config.replace(grad_clip=1.0)), grads)
    by_hand = updates(make_optimizer(config), [optax.clip_by_global_norm(1.0).update(g, None)[0] for g in grads])
    plain = updates(make_optimizer(config), grads)
    np.testing.assert_allclose(clipped[1], by_hand[1], rtol=1e-6)
    assert not np.allclose(clipped[1], plain[1], rtol=1e-2)  # Adam's moments remember the unclipped 500
    with pytest.raises(ValueError, match="grad_clip"):
        config.replace(grad_clip=-1.0)


@pytest.mark.slow  # the bit-for-bit resume test checks the same determinism by default
def test_same_config_and_seed_give_identical_run_files(tmp_path):
    for name in ("a", "b"):
        assert main(_cli_args(tmp_path / name)) == 0
    assert (tmp_path / "a" / "params.msgpack").read_bytes() == (tmp_path / "b" / "params.msgpack").read_bytes()
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    a.pop("run"), b.pop("run")  # timings differ
    assert a == b


def test_run_folder_errors_name_the_file_and_rejected_runs_leave_nothing(tmp_path, monkeypatch, capsys):
    from mamp_jax.checkpoint import load_run

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"config": {"hiden": 3}}))
    with pytest.raises(ValueError, match=r"run .*run: config.json: .*hiden"):
        load_run(run)
    (run / "config.json").write_text(json.dumps({"config": [1, 2]}))
    with pytest.raises(ValueError, match="no 'config' mapping"):
        load_run(run)
    assert main(["evaluate", "--run", str(run), "--grid", "0"]) == 2
    assert "--grid 0" in capsys.readouterr().err

    # A run rejected inside training (here: a resume state of another config) removes the folder it made.
    def reject(*args, **kwargs):
        raise ValueError("resume: saved array 0 is wrong")

    monkeypatch.setattr(pipeline, "fit_method", reject)
    out = tmp_path / "rejected"
    assert main(_cli_args(out)) == 2
    assert not out.exists()
