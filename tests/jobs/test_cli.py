"""The `mamp` command end to end on a tiny run."""

import json
from pathlib import Path

import numpy as np
import pytest

from mamp_jax.cli import main

METRICS = ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "tiny"
    code = main(["train", "--preset", "tiny", "--data", "synthetic:two_goals?n_points=60", "--iterations", "40",
                 "--seeds", "2", "--out", str(out), "--no-progress", "--set", "grid=8", "grid_steps=20"])
    assert code == 0
    return out


def test_train_writes_config_metrics_checkpoint_and_plots(run_dir):
    for name in ("config.json", "metrics.json", "params.msgpack", "losses.npz"):
        assert (run_dir / name).is_file(), name
    for name in ("demonstrations", "reproductions", "vector_field", "grid_basins", "losses"):
        assert (run_dir / "plots" / f"{name}.png").stat().st_size > 1000, name
    metrics = json.loads((run_dir / "metrics.json").read_text())
    for key in METRICS:
        assert len(metrics[key]["per_seed"]) == 2
        assert metrics[key]["mean"] == pytest.approx(np.mean(metrics[key]["per_seed"]))
        assert metrics[key]["std"] == pytest.approx(np.std(metrics[key]["per_seed"]))
    run = metrics["run"]  # where the call's time went: its phases add up to no more than the whole
    assert all(run[k] > 0 for k in ("train_seconds", "eval_seconds", "write_seconds"))
    assert run["train_seconds"] + run["eval_seconds"] + run["write_seconds"] <= run["job_seconds"]
    assert 0 < run["first_chunk_seconds"] <= run["train_seconds"]  # compile + first chunk: part of training
    assert 0 < run["latent_check_seconds"] < run["job_seconds"] - run["train_seconds"] - run["eval_seconds"]
    config = json.loads((run_dir / "config.json").read_text())
    assert config["config"]["iterations"] == 40 and config["config"]["grid"] == 8
    assert config["data"] == "synthetic:two_goals?n_points=60"
    # The data's scale: the normalisation box holds every demonstration point, and the relative RMSE is the
    # RMSE as a percentage of its diagonal.
    from mamp_jax.data import load_spec

    box = metrics["workspace"]
    lo, hi = np.asarray(box["x_min"]), np.asarray(box["x_max"])
    points = np.concatenate(load_spec("synthetic:two_goals?n_points=60")[0])
    assert np.all(points >= lo) and np.all(points <= hi)
    assert box["diagonal"] == pytest.approx(np.linalg.norm(hi - lo))
    np.testing.assert_allclose(metrics["rmse_relative"]["per_seed"],
                               100.0 * np.asarray(metrics["rmse"]["per_seed"]) / box["diagonal"], rtol=1e-9)


def test_evaluate_reproduces_the_training_metrics(run_dir, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--run", str(run_dir), "--out", str(out), "--json"]) == 0
    again = json.loads(out.read_text())
    first = json.loads((run_dir / "metrics.json").read_text())
    for key in (*METRICS, "rmse_relative"):
        np.testing.assert_allclose(again[key]["per_seed"], first[key]["per_seed"], rtol=1e-4, atol=1e-4)
    assert again["workspace"] == first["workspace"]
    assert json.loads(capsys.readouterr().out)["rmse"] == again["rmse"]


def test_evaluate_on_other_data_and_grid(run_dir, tmp_path):
    out = tmp_path / "other.json"
    assert main(["evaluate", "--run", str(run_dir), "--data", "synthetic:three_goals?n_points=60",
                 "--grid", "5", "--steps", "3", "--out", str(out)]) == 0
    other = json.loads(out.read_text())
    assert other["run"]["grid"] == 5 and other["run"]["data"].startswith("synthetic:three_goals")
    assert set(METRICS) <= set(other)


def test_plot_redraws_figures(run_dir):
    (run_dir / "plots" / "vector_field.png").unlink()
    assert main(["plot", "--run", str(run_dir)]) == 0
    assert (run_dir / "plots" / "vector_field.png").is_file()


@pytest.mark.slow
def test_plot_draws_another_seed_and_step_budget(run_dir, monkeypatch, capsys):
    from mamp_jax import plot

    drawn = {}
    original = plot.basins

    def recording(path, starts, ends, *args, **kwargs):
        drawn[Path(path).parent.name] = (np.asarray(starts), np.asarray(ends))
        return original(path, starts, ends, *args, **kwargs)

    monkeypatch.setattr(plot, "basins", recording)
    assert main(["plot", "--run", str(run_dir)]) == 0
    assert main(["plot", "--run", str(run_dir), "--seed", "1"]) == 0
    assert main(["plot", "--run", str(run_dir), "--seed", "0", "--steps", "0"]) == 0
    for name in ("demonstrations", "reproductions", "vector_field", "grid_basins"):
        assert (run_dir / "plots" / "seed1" / f"{name}.png").is_file(), name
    # Seed 1 is the second model of the run, not the first redrawn; 0 steps leave every start where it is.
    assert not np.allclose(drawn["seed1"][1], drawn["plots"][1])
    np.testing.assert_allclose(drawn["seed0_steps0"][1], drawn["seed0_steps0"][0], atol=1e-4)
    assert not np.allclose(drawn["plots"][1], drawn["plots"][0], atol=1e-4)
    assert main(["plot", "--run", str(run_dir), "--seed", "2"]) == 2
    assert "holds seeds 0..1" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["train", "--set", "nonsense=1"], "unknown config key 'nonsense'"),
    (["train", "--data", "mystery:thing"], "mystery"),
    (["train", "--data", "lasa:Sshap"], "Sshape"),
    (["evaluate", "--run", "/nonexistent/run"], "config.json"),
])
def test_bad_input_is_a_clear_error(argv, message, capsys, tmp_path):
    assert main(argv + (["--out", str(tmp_path / "x")] if argv[0] == "train" else [])) == 2
    err = capsys.readouterr().err
    assert message in err
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_evaluate_prints_a_short_table_with_units(run_dir, capsys):
    assert main(["evaluate", "--run", str(run_dir)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == f"{run_dir} (all metrics: {run_dir / 'evaluation.json'})"
    assert all(len(line) <= 80 for line in lines[1:]), max(lines[1:], key=len)
    metrics = json.loads((run_dir / "evaluation.json").read_text())
    rows = {line[:44].strip(): line[44:].split() for line in lines[1:]}
    rmse, spurious = metrics["rmse"], metrics["spurious_pct"]
    assert rows["reproduction RMSE"] == [f"{rmse['mean']:.4g}", "±", f"{rmse['std']:.2g}", "mm"]
    assert rows["spurious grid starts"][0] == f"{spurious['mean']:.4g}" and rows["spurious grid starts"][-1] == "%"
    assert rows["every goal a stable equilibrium"] == ["yes" if metrics["goals_stable"] else "no"]
    assert len(lines) < 20  # the short table, not the JSON's hundreds of lines


def test_plot_out_writes_elsewhere_and_leaves_the_run_figures(run_dir, tmp_path):
    before = {p.name: p.read_bytes() for p in (run_dir / "plots").glob("*.png")}
    figures = tmp_path / "figures"
    assert main(["plot", "--run", str(run_dir), "--out", str(figures)]) == 0
    assert {p.name for p in figures.glob("*.png")} >= {"grid_basins.png", "vector_field.png", "reproductions.png"}
    assert {p.name: p.read_bytes() for p in (run_dir / "plots").glob("*.png")} == before
    (tmp_path / "a_file").write_text("x")
    assert main(["plot", "--run", str(run_dir), "--out", str(tmp_path / "a_file")]) == 2


def test_preset_auto_is_announced_and_names_match_in_any_case(tmp_path, capsys):
    from mamp_jax.api import resolve_preset

    assert (resolve_preset("auto", "cpu"), resolve_preset("auto", "gpu"), resolve_preset("QUICK")) == (
        "quick", "condor", "quick")
    with pytest.raises(ValueError, match=r"unknown preset 'quik'; did you mean 'quick'\?"):
        resolve_preset("quik")
    (tmp_path / "a_file").write_text("x")  # an --out that is refused after the config is built
    assert main(["train", "--method", "Multi_Condor", "--data", "synthetic:Two_Goals", "--out",
                 str(tmp_path / "a_file")]) == 2
    err = capsys.readouterr().err
    announced = next(line for line in err.splitlines() if "--preset auto" in line)
    assert announced == "mamp train: --preset auto: quick (no GPU; about 1.5 min on a 2-core CPU)"
    assert len(announced) <= 80
    assert "exists and is not a folder" in err
    with pytest.raises(SystemExit):
        main(["train", "--method", "multi_condr"])
    assert "unknown method 'multi_condr'; did you mean 'multi_condor'?" in capsys.readouterr().err


def test_help_loads_no_jax_and_lists_presets_and_exit_codes():
    import subprocess
    import sys

    code = ("import sys, contextlib, io\n"
            "from mamp_jax.cli import main\n"
            "for argv in (['--help'], ['train', '--help']):\n"
            "    with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "        main(argv)\n"
            "    print(out.getvalue())\n"
            "print('jax loaded:', 'jax' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.rstrip().endswith("jax loaded: False")
    assert "exit codes:" in proc.stdout and "130  interrupted" in proc.stdout
    assert "auto (default: quick on a CPU, condor on a GPU)" in " ".join(proc.stdout.split())
