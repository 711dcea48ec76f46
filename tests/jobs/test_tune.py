"""`mamp tune`: Optuna studies on tiny runs (3 real trials in all), their storage, pruning and reports."""

import csv
import json
import shlex
import subprocess
import sys

import pytest

optuna = pytest.importorskip("optuna")

from mamp_jax import tune as tu  # noqa: E402
from mamp_jax import tune_objective  # noqa: E402
from mamp_jax.cli import _base_config, _parser, main  # noqa: E402
from mamp_jax.config import Config, preset  # noqa: E402

DATA = "synthetic:two_goals?n_points=60"
# Tiny runs: 2 chunks of 10 iterations, one intermediate report, the final grid as coarse as the selection one.
SETS = ["chunk=10", "grid=5", "grid_steps=20", "select_grid=5", "select_steps=20"]
SPACE = {"learning_rate": {"low": 1e-4, "high": 3e-3, "log": True}, "window": {"low": 5, "high": 8},
         "stability_weight": {"type": "float", "low": 0.3, "high": 0.99}}


def _argv(out, trials, *extra):
    return ["tune", "--preset", "tiny", "--data", DATA, "--trials", str(trials), "--iterations", "20",
            "--out", str(out), "--no-progress", *extra, "--set", *SETS]


def _tiny_config():
    return preset("tiny", "multi_condor").replace(n_goals=2, iterations=20, **{k: int(v) for k, v in
                                                                               (s.split("=") for s in SETS)})


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    """A study of 2 trials, then 1 more by a second `mamp tune` with the same storage and study."""
    out = tmp_path_factory.mktemp("tune") / "study"
    space = out.parent / "space.json"
    space.write_text(json.dumps(SPACE))
    assert main(_argv(out, 2, "--space", str(space))) == 0
    first = optuna.load_study(study_name=f"multi_condor-{DATA}", storage=f"sqlite:///{out / 'optuna.db'}")
    assert len(first.trials) == 2
    assert main(_argv(out, 1, "--space", str(space))) == 0
    return out


@pytest.mark.slow
def test_second_call_resumes_the_sqlite_study(study_dir):
    assert (study_dir / "optuna.db").is_file()
    study = optuna.load_study(study_name=f"multi_condor-{DATA}", storage=f"sqlite:///{study_dir / 'optuna.db'}")
    assert [t.number for t in study.trials] == [0, 1, 2]
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    for t in study.trials:  # params and final metrics kept with each trial; one intermediate report each
        assert t.user_attrs["params"] == t.params and set(t.params) == set(SPACE)
        assert {"rmse", "goal_distance", "spurious_pct"} <= set(t.user_attrs["metrics"])
        assert t.value == pytest.approx(tu.objective_value(t.user_attrs["metrics"]))
        assert list(t.intermediate_values) == [10]


@pytest.mark.slow
def test_reports_cover_every_trial_and_best_config_trains(study_dir):
    rows = list(csv.DictReader((study_dir / "tune_trials.csv").open()))
    assert [r["number"] for r in rows] == ["0", "1", "2"] and {r["state"] for r in rows} == {"COMPLETE"}
    assert {f"param_{k}" for k in SPACE} <= set(rows[0])
    assert (study_dir / "tune_history.png").stat().st_size > 5000
    assert not [p.name for p in study_dir.iterdir() if p.name.startswith(".")]  # no temporary files left
    best = json.loads((study_dir / "best_config.json").read_text())
    assert best["value"] == pytest.approx(min(float(r["value"]) for r in rows))
    config = Config.from_dict(best["config"])
    for key, value in best["params"].items():
        assert getattr(config, key) == value
    assert config.iterations == 20 and config.grid == 5 and config.n_goals == 2
    # The recorded command line builds exactly this config through `mamp train`'s own rules.
    argv = shlex.split(best["command"])
    assert argv[:2] == ["mamp", "train"]
    assert _base_config(_parser().parse_args(argv[1:])) == config


@pytest.mark.slow
def test_joining_a_study_with_another_base_config_is_an_error(study_dir, capsys):
    argv = _argv(study_dir, 1)
    argv[argv.index("--iterations") + 1] = "30"
    assert main(argv) == 2
    assert "iterations=20" in capsys.readouterr().err
    study = optuna.load_study(study_name=f"multi_condor-{DATA}", storage=f"sqlite:///{study_dir / 'optuna.db'}")
    assert len(study.trials) == 3  # nothing ran


class AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study, trial):
        return True


@pytest.mark.slow  # the other tune tests run a study by default
def test_the_pruner_stops_a_trial_at_its_first_report(tmp_path):
    config = _tiny_config()
    assert isinstance(tu.default_pruner(config), optuna.pruners.MedianPruner)
    space = tu.SearchSpace.from_dict({"learning_rate": {"low": 1e-4, "high": 1e-3, "log": True}})
    study = tu.tune(config, DATA, 1, space=space, out_dir=tmp_path, pruner=AlwaysPrune(), progress=False)
    (trial,) = study.trials
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert list(trial.intermediate_values) == [10] and trial.intermediate_values[10] > 0
    assert "metrics" not in trial.user_attrs  # stopped before the final evaluation
    rows = list(csv.DictReader((tmp_path / "tune_trials.csv").open()))
    assert rows[0]["state"] == "PRUNED"
    assert not (tmp_path / "best_config.json").exists()  # no finished trial, no best config


def test_a_numerical_fault_prunes_the_trial_with_its_message(tmp_path, monkeypatch):
    from mamp_jax.training import NumericalFault, Progress

    def diverge(*args, **kwargs):
        raise NumericalFault("training stopped: non-finite loss at iteration 7", 7, {"loss": [float("nan")]}, [0],
                             Progress(None, 0, {}))

    monkeypatch.setattr(tune_objective, "fit_method", diverge)  # where make_objective looks it up
    space = tu.SearchSpace.from_dict({"learning_rate": {"low": 1e-4, "high": 1e-3}})
    study = tu.tune(_tiny_config(), DATA, 2, space=space, out_dir=tmp_path, progress=False)
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.PRUNED] * 2  # the study went on
    assert "iteration 7" in study.trials[0].user_attrs["fault"]
    assert "iteration 7" in list(csv.DictReader((tmp_path / "tune_trials.csv").open()))[1]["fault"]


def test_objective_ranks_better_metrics_lower():
    good = {"rmse": {"mean": 1.0}, "goal_distance": {"mean": 0.5}, "spurious_pct": {"mean": 0.0}}
    spurious = {**good, "spurious_pct": {"mean": 5.0}}
    far = {**good, "goal_distance": {"mean": 3.0}}
    assert tu.objective_value(good) == pytest.approx(1.5)
    assert tu.objective_value(good) < tu.objective_value(far) < tu.objective_value(spurious)
    assert tu.objective_value({"rmse": 1.0, "goal_distance": 0.5, "spurious_pct": 0.0}) == pytest.approx(1.5)
    assert tu.objective_value({**good, "rmse": {"mean": float("nan")}}) == float("inf")
    contour = {"chamfer_mean": {"mean": 2.0}, "goal_distance": {"mean": 1.0}, "spurious_pct": {"mean": 1.0}}
    assert tu.objective_value(contour) == pytest.approx(4.0)


def test_default_spaces_fit_their_methods():
    names = lambda method: set(tu.default_space(preset("tiny", method)).names)
    common = {"learning_rate", "window", "batch_size", "latent_dim"}
    assert names("condor") == common | {"stability_weight", "margin"}
    assert names("multi_condor") == names("condor") | {"sigma", "mapping_weight", "mapping_decay"}
    assert names("multi_condor_no_tf") == names("condor") | {"sigma"}
    assert "stability_weight" not in names("multi_condor_bc")
    assert "latent_dim" not in names("stable_node")
    space = tu.default_space(preset("tiny", "multi_condor"))
    tu.check_space(space, preset("tiny", "multi_condor"))
    assert tu.SearchSpace.from_dict(json.loads(json.dumps(space.to_dict()))) == space


@pytest.mark.parametrize("spec, message", [
    ({"lerning_rate": {"low": 1e-4, "high": 1e-3}}, "unknown config key 'lerning_rate'; did you mean 'learning_rate'"),
    ({"learning_rate": {"low": 1e-3, "high": 1e-4}}, "'learning_rate': low=0.001 must be < high=0.0001"),
    ({"margin": {"low": 0.0, "high": 0.1, "log": True}}, "'margin': log=true needs low > 0"),
    ({"window": {"low": 5, "hi": 20}}, "'window': unknown key 'hi'"),
    ({"window": {"low": 5.5, "high": 20}}, "'window': low=5.5 (an int parameter needs whole bounds)"),
    ({"batch_size": {"choices": []}}, "'batch_size': 'choices' must be a non-empty list"),
    ({"window": {"type": "normal", "low": 5, "high": 9}}, "'window': type='normal'"),
    ({}, "search space: empty"),
])
def test_bad_space_is_a_value_error_naming_the_key(spec, message):
    with pytest.raises(ValueError) as err:
        tu.SearchSpace.from_dict(spec)
    assert message in str(err.value)


def test_space_bounds_are_checked_against_the_config():
    space = tu.SearchSpace.from_dict({"window": {"low": 1, "high": 20}})
    with pytest.raises(ValueError, match="'window' = 1 is not valid"):
        tu.check_space(space, preset("tiny", "multi_condor"))


@pytest.mark.parametrize("argv, message", [
    (["--trials", "0"], "--trials 0"),
    (["--set", "nonsense=1"], "unknown config key 'nonsense'"),
    (["--space", "SPACE"], "'lerning_rate'"),
    (["--space", "/nonexistent/space.json"], "/nonexistent/space.json"),
    (["--data", "mystery:thing"], "mystery"),
])
def test_bad_cli_input_is_a_clear_error_and_writes_nothing(argv, message, tmp_path, capsys):
    bad_space = tmp_path / "space.json"
    bad_space.write_text(json.dumps({"lerning_rate": {"low": 1e-4, "high": 1e-3}}))
    argv = [str(bad_space) if a == "SPACE" else a for a in argv]
    out = tmp_path / "out"
    assert main(["tune", "--preset", "tiny", "--trials", "1", "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("mamp tune: error:")
    assert not out.exists()  # no storage, no reports


def test_unknown_method_is_rejected_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["tune", "--method", "condorr", "--trials", "1"])
    assert exit_.value.code == 2 and "condorr" in capsys.readouterr().err


def test_importing_the_package_does_not_import_optuna():
    code = "import sys, mamp_jax, mamp_jax.cli; assert 'optuna' not in sys.modules, 'optuna imported'"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0
