"""experiments/precision_accuracy.py: one call per precision, metrics side by side, the change per seed."""

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def script(experiment):
    return experiment("precision_accuracy")


def test_table_compares_precisions_seed_by_seed(script, tmp_path):
    out = tmp_path / "prec"
    table = script.main(["--preset", "tiny", "--seeds", "2", "--iterations", "40", "--data",
                         "synthetic:two_goals?n_points=60", "--out", str(out), "--runs", str(tmp_path / "runs"),
                         "--no-progress", "--set", "chunk=20", "grid=6", "grid_steps=20"])
    saved = json.loads(out.with_suffix(".json").read_text())
    assert list(saved["rows"]) == ["default", "bfloat16_emulated"]
    ref, emu = saved["rows"]["default"], saved["rows"]["bfloat16_emulated"]
    for key in script.METRICS:
        assert len(ref[key]) == len(emu[key]) == 2
        change = np.max(np.abs(np.subtract(emu[key], ref[key])))
        assert np.isclose(saved["max_change"]["bfloat16_emulated"][key], change)
    assert ref["rmse"] != emu["rmse"]  # bf16 rounding changes the trained models
    # Each row is the run folder's own metrics.json.
    metrics = json.loads((tmp_path / "runs" / "prec" / "bfloat16_emulated" / "metrics.json").read_text())
    assert metrics["rmse"]["per_seed"] == emu["rmse"]
    config = json.loads((tmp_path / "runs" / "prec" / "bfloat16_emulated" / "config.json").read_text())["config"]
    assert config["matmul_precision"] == "bfloat16_emulated"
    md = out.with_suffix(".md").read_text()
    assert f"| `bfloat16_emulated` | {np.mean(emu['rmse']):.3f} ± {np.std(emu['rmse']):.3f} |" in md
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert table["summary"]["seeds"] == 2


def test_bad_arguments_are_named(script, capsys):
    with pytest.raises(SystemExit):
        script.main(["--precisions", "default,fp8"])
    assert "--precisions default,fp8" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main(["--precisions", "default"])
    with pytest.raises(SystemExit, match="--set matmul_precision"):
        script.main(["--set", "matmul_precision=float32"])


def test_bfloat16_layer_variants(script, capsys):
    assert script.variant_overrides("bf16_layers") == {"activation_dtype": "bfloat16"}
    assert script.variant_overrides("bf16_layers:0.75") == {"activation_dtype": "bfloat16",
                                                             "activation_dtype_until": 0.75}
    assert script.variant_overrides("bfloat16") == {"matmul_precision": "bfloat16"}
    with pytest.raises(SystemExit):
        script.main(["--precisions", "default,bf16_layers:2"])
    assert "--precisions default,bf16_layers:2" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--set activation_dtype"):
        script.main(["--set", "activation_dtype=bfloat16"])


def test_bfloat16_stored_activations_variant(script):
    assert script.variant_overrides("bf16_stored") == {"remat": "bfloat16"}
    assert not script._valid("bf16_stored:0.5")  # it has no until-share form
    with pytest.raises(SystemExit, match="--set remat"):
        script.main(["--set", "remat=bfloat16"])
