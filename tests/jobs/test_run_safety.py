"""`mamp train` never overwrites or loses a run: a folder that holds a run is refused unless --overwrite, every
check runs before anything is written, the replaced run is kept until the new one has its parameters, the
parameters are written before evaluation, and a Ctrl-C in any phase leaves a folder that says what it holds
(with a resume hint only where resuming works). Plus the clean one-line errors of the CLI's paths and the
strict JSON of every file a run writes."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from mamp_jax import jsonio, pipeline
from mamp_jax.checkpoint import CONFIG_FILE, PARAMS_FILE, load_run
from mamp_jax.cli import main
from mamp_jax.config import _ALIASES, field_names, parse_overrides, preset
from mamp_jax.run_folder import check_out_dir, claim, free_default, give_back, release_previous, run_status
from mamp_jax.run_size import check_run_size

DATA = "synthetic:two_goals?n_points=60"
# Metrics that do not depend on timing or the machine.
COMPARED = ("rmse", "spurious_pct", "goal_distance", "dtwd", "frechet")


def _train_args(out, *extra, iterations=60):
    return ["train", "--method", "multi_condor", "--data", DATA, "--preset", "tiny", "--iterations", str(iterations),
            "--no-progress", "--out", str(out), "--set", "chunk=30", "grid=6", "grid_steps=20", *extra]


def _hashes(root: Path) -> dict[str, str]:
    """Every file under ``root``: relative path -> sha256."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _siblings(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name != path.name)


def _meta(run: Path) -> dict:
    return jsonio.loads((run / CONFIG_FILE).read_text())


def _same_metrics(a: dict, b: dict):
    for key in COMPARED:
        if key in a:
            np.testing.assert_allclose(a[key]["per_seed"], b[key]["per_seed"], rtol=1e-6, atol=1e-9, err_msg=key)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A complete run (60 iterations) in its own folder; tests copy it before changing anything."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(_train_args(out)) == 0
    return out


def _copy(run: Path, tmp_path: Path) -> Path:
    import shutil

    target = tmp_path / "run"
    shutil.copytree(run, target)
    return target


def test_a_second_train_into_a_finished_run_leaves_it_byte_identical(finished, tmp_path, capsys):
    run = _copy(finished, tmp_path)
    before = _hashes(run)
    capsys.readouterr()
    # The same command, another config, and a config that fails its checks: all refused, nothing written.
    for extra in ([], ["window=12"], ["window=100000"]):
        assert main(_train_args(run, *extra)) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert f"--out {run}: holds a run (status 'complete'); pass --overwrite" in err or "window" in err, err
        assert _hashes(run) == before
    assert _siblings(run) == []
    # A folder holding run files without a config is not written over either.
    (tmp_path / "loose").mkdir()
    (tmp_path / "loose" / PARAMS_FILE).write_bytes(b"someone's parameters")
    assert main(_train_args(tmp_path / "loose")) == 2
    assert "holds params.msgpack but no run's config.json" in capsys.readouterr().err
    assert (tmp_path / "loose" / PARAMS_FILE).read_bytes() == b"someone's parameters"


def test_overwrite_replaces_the_run_and_drops_the_previous_once_trained(finished, tmp_path):
    run = _copy(finished, tmp_path)
    assert main(_train_args(run, "--overwrite", iterations=30)) == 0
    assert _meta(run)["status"] == "complete" and _meta(run)["config"]["iterations"] == 30
    assert _siblings(run) == []  # the previous run was removed once the new parameters were written


def test_overwrite_keeps_the_previous_run_until_the_new_parameters_are_written(finished, tmp_path, monkeypatch):
    run = _copy(finished, tmp_path)
    before = _hashes(run)
    seen = {}

    def evaluate_and_look(*args, **kwargs):
        seen["siblings"] = _siblings(run)
        seen["params"] = (run / PARAMS_FILE).is_file()
        raise RuntimeError("stop here")

    monkeypatch.setattr(pipeline, "evaluate_run", evaluate_and_look)
    with pytest.raises(RuntimeError):
        pipeline.train_job(preset("tiny", "multi_condor").replace(iterations=30, chunk=30, grid=6, grid_steps=20),
                           DATA, run, progress=False, overwrite=True)
    # By evaluation the new parameters are on disk, so the previous run has gone.
    assert seen == {"siblings": [], "params": True}
    assert _hashes(run) != before


def test_an_interrupt_before_the_first_chunk_puts_the_replaced_run_back(finished, tmp_path, monkeypatch, capsys):
    run = _copy(finished, tmp_path)
    before = _hashes(run)

    def interrupted(*args, **kwargs):
        assert _siblings(run)[0].startswith("run.previous-")  # moved aside while the new run starts
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "fit_method", interrupted)
    capsys.readouterr()
    assert main(_train_args(run, "--overwrite", iterations=30)) == 130
    err = capsys.readouterr().err
    assert "the run it was replacing is back" in err and "--resume" not in err
    assert _hashes(run) == before and _siblings(run) == []


def test_a_failed_check_during_training_puts_the_replaced_run_back(finished, tmp_path, monkeypatch):
    run = _copy(finished, tmp_path)
    before = _hashes(run)

    def rejected(*args, **kwargs):
        raise ValueError("rejected by the trainer")

    monkeypatch.setattr(pipeline, "fit_method", rejected)
    assert main(_train_args(run, "--overwrite")) == 2
    assert _hashes(run) == before and _siblings(run) == []


def test_the_default_out_of_a_repeated_command_is_a_new_folder(tmp_path):
    base = tmp_path / "runs" / "multi_condor-x"
    assert free_default(base) == base
    base.mkdir(parents=True)
    assert free_default(base) == base  # empty: nothing to lose
    (base / CONFIG_FILE).write_text("{}")
    assert free_default(base) == base.with_name("multi_condor-x-2")
    base.with_name("multi_condor-x-2").mkdir()
    (base.with_name("multi_condor-x-2") / "metrics.json").write_text("{}")
    assert free_default(base) == base.with_name("multi_condor-x-3")


def test_the_out_folder_checks(tmp_path):
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match="a_file: exists and is not a folder"):
        check_out_dir(tmp_path / "a_file")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "demo_000.npy").write_bytes(b"")
    check_out_dir(tmp_path / "data")  # a folder of other files may take a run
    folder = claim(tmp_path / "data")
    assert not folder.created and folder.previous is None
    (tmp_path / "data" / CONFIG_FILE).write_text('{"status": "training"}')
    give_back(folder)  # removes what the run wrote, not the folder's own files
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["demo_000.npy"]
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / CONFIG_FILE).write_text('{"status": "interrupted"}')
    with pytest.raises(ValueError, match="status 'interrupted'.*--resume"):
        check_out_dir(tmp_path / "run")
    folder = claim(tmp_path / "run", overwrite=True)
    assert folder.previous is not None and run_status(folder.previous) == "interrupted"
    assert release_previous(folder).previous is None and not folder.previous.exists()


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs a user whom permissions bind")
def test_a_read_only_parent_is_a_clear_error_and_writes_nothing(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(_train_args(locked / "run")) == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith(f"--out {locked / 'run'}: cannot write in {locked} (permission denied)"), err
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)


def test_os_errors_and_memory_errors_are_one_line_exit_2(tmp_path, monkeypatch, capsys):
    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "run" / "config.json"))

    monkeypatch.setattr(pipeline, "write_meta", disk_full)
    assert main(_train_args(tmp_path / "run")) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"mamp train: error: {tmp_path / 'run' / 'config.json'}: No space left on device"

    def no_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(pipeline, "write_meta", no_memory)
    assert main(_train_args(tmp_path / "run2")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("mamp train: error: out of memory"), err


def test_absurd_sizes_are_refused_before_anything_is_written(finished, tmp_path, capsys):
    run = _copy(finished, tmp_path)
    before = _hashes(run)
    capsys.readouterr()
    for target, extra in ((tmp_path / "new", ["--set", "grid=6"]), (run, ["--overwrite"])):
        assert main(_train_args(target, *extra, iterations=999_999_999_999)) == 2
        err = capsys.readouterr().err.strip()
        assert "--iterations 999999999999: the loss log of 1 seed would need" in err and "lower --iterations" in err
    assert not (tmp_path / "new").exists()
    assert _hashes(run) == before and _siblings(run) == []
    config = preset("tiny", "multi_condor")
    with pytest.raises(ValueError, match=r"grid=10000: 10000\^2 evaluation starts for 3 seeds would need 9.6 GB"):
        check_run_size(config.replace(grid=10_000), 3, 2, memory=10**9)
    check_run_size(config.replace(grid=100), 3, 2, memory=10**9)


def test_evaluate_out_must_be_a_file(finished, tmp_path, capsys):
    (tmp_path / "folder").mkdir()
    assert main(["evaluate", "--run", str(finished), "--out", str(tmp_path / "folder")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "folder" in err, err


def test_ctrl_c_during_evaluation_keeps_the_parameters_and_resume_finishes_the_run(finished, tmp_path, monkeypatch,
                                                                                 capsys):
    real = pipeline.evaluate_run

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "evaluate_run", interrupted)
    run = tmp_path / "run"
    assert main(_train_args(run)) == 130
    err = capsys.readouterr().err
    assert "during the evaluation; the trained parameters are saved" in err
    assert f"continue with: mamp train --resume {run}" in err
    meta = _meta(run)
    assert meta["status"] == "interrupted" and meta["iterations_done"] == 60
    assert (run / PARAMS_FILE).is_file() and (run / "losses.npz").is_file()
    params, _, _ = load_run(run)
    whole, _, _ = load_run(finished)
    for a, b in zip(__import__("jax").tree.leaves(params), __import__("jax").tree.leaves(whole), strict=True):
        np.testing.assert_array_equal(a, b)  # same program, same machine: the same bits

    monkeypatch.setattr(pipeline, "evaluate_run", real)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert _meta(run)["status"] == "complete"
    _same_metrics(jsonio.loads((run / "metrics.json").read_text()),
                  jsonio.loads((finished / "metrics.json").read_text()))


def test_ctrl_c_before_the_first_chunk_says_so_and_resume_trains_from_the_start(finished, tmp_path, monkeypatch,
                                                                              capsys):
    real = pipeline.fit_method

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "fit_method", interrupted)
    run = tmp_path / "run"
    assert main(_train_args(run)) == 130
    err = capsys.readouterr().err
    assert "before the first training chunk finished (nothing trained yet)" in err and "--resume" in err
    assert _meta(run)["status"] == "interrupted" and _meta(run)["iterations_done"] == 0
    assert not (run / PARAMS_FILE).exists()

    monkeypatch.setattr(pipeline, "fit_method", real)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert "training starts from iteration 0" in capsys.readouterr().err
    assert _hashes(run)[PARAMS_FILE] == _hashes(finished)[PARAMS_FILE]


def test_resume_refuses_fixed_options_and_records_allowed_overrides(tmp_path, monkeypatch, capsys):
    real = pipeline.fit_method
    monkeypatch.setattr(pipeline, "fit_method", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    run = tmp_path / "run"
    assert main(_train_args(run)) == 130
    monkeypatch.setattr(pipeline, "fit_method", real)
    before = _hashes(run)
    capsys.readouterr()
    refused = ((["--method", "condor"], "--method cannot be given"),
               (["--seeds", "3"], "--seeds cannot be given"),
               (["--set", "window=12"], "--set window cannot change when resuming"),
               (["--set", "lr=1e-3"], "did you mean 'learning_rate'?"),
               (["--iterations", "10", "--set", "chunk=10"], "--set chunk cannot change"))
    for extra, message in refused:
        assert main(["train", "--resume", str(run), "--no-progress", *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
        assert _hashes(run) == before
    assert main(["train", "--resume", str(run), "--no-progress", "--set", "learning_rate=5e-4"]) == 0
    meta = _meta(run)
    assert meta["status"] == "complete" and meta["config"]["learning_rate"] == 5e-4
    assert meta["resumes"] == [{"from_iteration": 0, "set": {"learning_rate": 5e-4}}]
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert "already complete" in capsys.readouterr().err


def test_config_key_aliases_name_real_fields_and_are_suggested():
    for alias, target in _ALIASES.items():
        assert target.startswith("--") or target in field_names(), alias
    with pytest.raises(ValueError, match="did you mean 'learning_rate'"):
        parse_overrides(["lr=1e-3"])
    with pytest.raises(ValueError, match="did you mean the option --seeds"):
        parse_overrides(["seeds=3"])


def test_non_finite_values_are_written_as_null_and_read_back_as_nan(tmp_path):
    obj = {"a": float("nan"), "b": [1.0, float("inf"), {"c": -float("inf")}], "d": (2, 3.5), "e": "NaN"}
    text = jsonio.dumps(obj)
    assert json.loads(text) == {"a": None, "b": [1.0, None, {"c": None}], "d": [2, 3.5], "e": "NaN"}
    assert np.isnan(jsonio.number(jsonio.loads(text)["a"])) and jsonio.number(3) == 3.0
    with pytest.raises(ValueError, match="non-standard JSON constant NaN"):
        jsonio.loads('{"x": NaN}')
    jsonio.write(tmp_path / "m.json", obj, indent=2)
    assert jsonio.loads((tmp_path / "m.json").read_text())["b"][1] is None


def test_every_json_file_of_a_run_and_a_fault_is_strict(finished, tmp_path, monkeypatch):
    files = sorted(finished.rglob("*.json"))
    assert {p.name for p in files} >= {CONFIG_FILE, "metrics.json"}
    for path in files:
        jsonio.loads(path.read_text())
    # A run whose metrics are NaN (every rollout diverged) still writes strict JSON.
    real = pipeline.summarize_any
    monkeypatch.setattr(pipeline, "summarize_any",
                        lambda ev: {k: {**v, "mean": float("nan")} if isinstance(v, dict) and "mean" in v else v
                                    for k, v in real(ev).items()})
    assert main(_train_args(tmp_path / "nan")) == 0
    metrics = jsonio.loads((tmp_path / "nan" / "metrics.json").read_text())
    assert metrics["rmse"]["mean"] is None


def test_no_json_is_written_that_allows_nan():
    """Every ``json.dumps``/``json.dump`` in the package, experiments and benchmarks goes through
    :mod:`mamp_jax.jsonio` or passes ``allow_nan=False``."""
    root = Path(__file__).resolve().parents[2]
    offenders = []
    for folder in ("mamp_jax", "experiments", "benchmarks"):
        for path in (root / folder).rglob("*.py"):
            if path.name == "jsonio.py":
                continue
            text = path.read_text()
            for i, line in enumerate(text.splitlines(), 1):
                for call in ("json.dumps(", "json.dump("):
                    start = line.find(call)
                    if start >= 0:
                        statement = "\n".join(text.splitlines()[i - 1:i + 4])
                        if "allow_nan=False" not in statement:
                            offenders.append(f"{path.relative_to(root)}:{i}")
    assert offenders == []
