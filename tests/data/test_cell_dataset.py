"""``mamp evaluate/plot --dataset``: one dataset's block of runs in a Table 1 cell (``table1.py --save-params``)."""

import json

import numpy as np
import pytest

from mamp_jax.cli import main
from mamp_jax.pipeline import evaluate_job, plot_job
from mamp_jax.run_cells import select_cell_dataset

SPEC_A = "synthetic:two_goals?n_points=60"
SPEC_B = "synthetic:two_goals?n_points=60&seed=5"


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A two-seed run recast as a cell of two datasets x one seed (run 0 belongs to A, run 1 to B)."""
    out = tmp_path_factory.mktemp("cells") / "cell"
    assert main(["train", "--preset", "tiny", "--data", SPEC_A, "--iterations", "40", "--seeds", "2",
                 "--out", str(out), "--no-progress", "--set", "grid=8", "grid_steps=20"]) == 0
    meta = json.loads((out / "config.json").read_text())
    meta.pop("data")
    meta.update(group="2", datasets=["A", "B"], specs=[SPEC_A, SPEC_B], resolved_specs=[SPEC_A, SPEC_B], seeds=1)
    (out / "config.json").write_text(json.dumps(meta))
    return out


def test_selection_by_name_or_index():
    meta = {"datasets": ["A", "B", "C"], "specs": ["a", "b", "{lair}/c"], "seeds": 4}
    assert select_cell_dataset("cell", meta, "B")[1:] == (1, 4, 8, "b")
    assert select_cell_dataset("cell", meta, "0")[1:] == (0, 0, 4, "a")
    assert select_cell_dataset("cell", meta, "C").spec is None  # names a folder the cell does not record
    with pytest.raises(ValueError, match=r"--dataset D: run cell holds no such dataset \(valid: A, B, C"):
        select_cell_dataset("cell", meta, "D")
    with pytest.raises(ValueError, match="--dataset 3: run cell holds no such dataset"):
        select_cell_dataset("cell", meta, "3")
    with pytest.raises(ValueError, match="--dataset A: run plain is not a Table 1 cell"):
        select_cell_dataset("plain", {"data": "lasa:Sshape"}, "A")


@pytest.mark.slow
def test_evaluate_one_dataset_equals_that_block_of_the_whole_cell(cell, tmp_path):
    whole = evaluate_job(cell, spec=SPEC_B, out_file=tmp_path / "whole.json")  # both runs on B's data
    picked = evaluate_job(cell, dataset="B", out_file=tmp_path / "b.json")  # run 1 alone, on B's own data
    assert picked["run"]["dataset"] == "B" and picked["run"]["runs"] == [1, 2]
    assert picked["run"]["data"] == SPEC_B
    for key in ("rmse", "spurious_pct", "goal_distance"):
        assert len(picked[key]["per_seed"]) == 1
        np.testing.assert_allclose(picked[key]["per_seed"][0], whole[key]["per_seed"][1], rtol=1e-5, atol=1e-6)
    first = evaluate_job(cell, dataset="0", out_file=tmp_path / "a.json")
    assert first["run"]["data"] == SPEC_A and first["run"]["runs"] == [0, 1]
    assert first["rmse"]["per_seed"][0] != picked["rmse"]["per_seed"][0]


@pytest.mark.slow  # its Table 1 cell trains 20 s; the selection logic runs by default
def test_cli_names_the_missing_dataset_and_the_unrecorded_folder(cell, tmp_path, capsys):
    assert main(["evaluate", "--run", str(cell), "--dataset", "Z", "--out", str(tmp_path / "z.json")]) != 0
    assert "--dataset Z" in capsys.readouterr().err
    assert not (tmp_path / "z.json").exists()
    old = json.loads((cell / "config.json").read_text())
    try:
        meta = dict(old, specs=["{lair}/a", "{lair}/b"])
        meta.pop("resolved_specs")  # a cell saved before table1.py kept them
        (cell / "config.json").write_text(json.dumps(meta))
        assert main(["evaluate", "--run", str(cell), "--dataset", "B"]) != 0
        err = capsys.readouterr().err
        assert "names a folder the cell does not record" in err and "pass --data SPEC" in err
        with pytest.raises(ValueError, match="use mamp evaluate --dataset NAME --data SPEC"):
            plot_job(cell, dataset="B")
    finally:
        (cell / "config.json").write_text(json.dumps(old))


@pytest.mark.slow  # its Table 1 cell trains 20 s; the selection logic runs by default
def test_plot_one_dataset_draws_under_its_name(cell):
    training_figure = cell / "plots" / "grid_basins.png"
    before = training_figure.read_bytes()
    written = plot_job(cell, dataset="B")
    assert written and all(p.parent == cell / "plots" / "B" for p in written)
    assert (cell / "plots" / "B" / "grid_basins.png").is_file()
    assert training_figure.read_bytes() == before  # the cell's own figures are left as they are


@pytest.mark.slow  # its Table 1 cell trains 20 s; the selection logic runs by default
def test_viewer_shows_the_first_datasets_demonstrations(cell):
    from mamp_jax.config import Config
    from mamp_jax.prepared import prepare_spec
    from mamp_jax.web.view import RunView

    view = RunView(cell)
    expected = prepare_spec(SPEC_A, Config.from_dict(json.loads((cell / "config.json").read_text())["config"]))
    assert len(view.demos) == expected.demos.shape[0] > 0
    np.testing.assert_allclose(view.demos[0], expected.demos[0][:expected.lengths[0]], rtol=1e-6)
    assert "dataset A" in view.data_note
    old = json.loads((cell / "config.json").read_text())
    try:
        meta = dict(old, specs=["{lair}/a", "{lair}/b"])
        meta.pop("resolved_specs")
        (cell / "config.json").write_text(json.dumps(meta))
        view = RunView(cell)
        assert view.demos == [] and "saved without resolved specs" in view.data_note
    finally:
        (cell / "config.json").write_text(json.dumps(old))
