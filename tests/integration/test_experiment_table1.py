"""experiments/table1.py: datasets of different sizes stacked, seeds x datasets vmapped, one row per method."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_table1_writes_rows_per_method_with_one_value_per_dataset_and_seed(tmp_path):
    out = tmp_path / "t1"
    cmd = [sys.executable, str(ROOT / "experiments" / "table1.py"), "--preset", "tiny", "--seeds", "2", "--goals", "2",
           "--datasets", "2", "--methods", "stacked_condor,multi_condor", "--iterations", "20", "--grid", "5",
           "--grid-steps", "10", "--out", str(out), "--set", "chunk=10"]
    subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
    table = json.loads(out.with_suffix(".json").read_text())
    group = table["rows"]["2"]
    assert group["datasets"] == ["two_goals", "close_goals"]
    for method in ("stacked_condor", "multi_condor"):
        row = group[method]
        per = row["per_dataset"]
        assert set(per) == {"two_goals", "close_goals"}
        values = np.concatenate([per[d]["rmse"] for d in per])
        assert len(values) == 4 and np.all(np.isfinite(values))
        assert np.isclose(row["rmse"]["mean"], values.mean())
        assert 0 <= row["spurious_pct"]["mean"] <= 100
    md = out.with_suffix(".md").read_text()
    assert "| stacked_condor |" in md and "| multi_condor |" in md
    assert (tmp_path / "t1_fields.png").stat().st_size > 10_000
    # The scale-free column: a percentage per run, shown in the markdown.
    assert 0 <= row["spurious_pct_relative"]["mean"] <= 100
    assert "% spurious (rel.)" in md
    # Still-moving spurious starts are a part of the spurious ones; the run's wall time covers its training.
    for method in ("stacked_condor", "multi_condor"):
        r = group[method]
        assert 0 <= r["spurious_moving_pct"]["mean"] <= r["spurious_pct"]["mean"] + 1e-9
    assert "of which still moving" in md
    trained = sum(group[m]["train_seconds"] for m in ("stacked_condor", "multi_condor"))
    assert table["summary"]["wall_seconds"] >= trained
    assert "Total wall time" in md
    # Scale-free RMSE: one workspace per dataset, so RMSE (rel.) / RMSE is the same for all its seeds; and a
    # per-dataset table in each dataset's own unit (both synthetic sets: mm).
    assert group["units"] == ["mm", "mm"]
    for d in ("two_goals", "close_goals"):
        per = group["multi_condor"]["per_dataset"][d]
        ratio = np.asarray(per["rmse_relative"]) / np.asarray(per["rmse"])
        assert np.all(ratio > 0) and np.allclose(ratio, ratio[0], rtol=1e-5)
        assert f"| `{d}` | mm | multi_condor |" in md and f"| `{d}` | mm | stacked_condor |" in md
    assert "RMSE (rel.) %" in md


def test_table1_merge_combines_groups_and_rejects_different_protocols(tmp_path, experiment, run_main):
    def table(group, method, seeds=2):
        row = {"rmse": {"mean": 1.0, "std": 0.0}, "dtwd": {"mean": 1.0, "std": 0.0},
               "frechet": {"mean": 1.0, "std": 0.0}, "spurious_pct": {"mean": 0.0, "std": 0.0},
               "goal_distance": {"mean": 0.1, "std": 0.0}, "runs_with_spurious": 0, "train_seconds": 1.0,
               "by_construction": "no", "per_dataset": {"a": {"rmse": [1.0] * seeds}}}
        return {"summary": {"device": "gpu", "preset": "table", "seeds": seeds, "grid": 100, "grid_steps": 500,
                            "threshold": 2.0, "overrides": [], "iterations": 5000, "date": "2026-12-14",
                            "wall_seconds": 100.0 + len(method)},
                "rows": {group: {"datasets": ["a"], method: row}}}

    paths = []
    for i, (group, method) in enumerate([("2", "multi_condor"), ("2", "stable_node"), ("3", "multi_condor")]):
        paths.append(tmp_path / f"p{i}.json")
        paths[-1].write_text(json.dumps(table(group, method)))
    # Each part's fields figure: one 30 x 32 px panel (1 dataset x 1 method) in its own colour.
    import matplotlib.image as mpimg

    colours = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    for path, colour in zip(paths, colours):
        mpimg.imsave(path.with_name(f"{path.stem}_fields.png"), np.broadcast_to(colour, (30, 32, 3)).copy())
    script = experiment("table1").main
    assert run_main(script, ["--merge", *paths, "--out", tmp_path / "m"]).returncode == 0
    # The merged figure: rows (group 2, a), (group 3, a); columns multi_condor, stable_node; the panel no
    # part drew (group 3, stable_node) stays white.
    fields = mpimg.imread(tmp_path / "m_fields.png")[..., :3]
    assert fields.shape == (60, 64, 3)
    expected = {(0, 0): colours[0], (0, 1): colours[1], (1, 0): colours[2], (1, 1): (1.0, 1.0, 1.0)}
    for (r, c), colour in expected.items():
        assert np.allclose(fields[r * 30:(r + 1) * 30, c * 32:(c + 1) * 32], colour), (r, c)
    # No stacked CONDOR part: no Figure 26 (its three methods are not all in the table).
    assert not (tmp_path / "m_fig26.png").exists()
    merged = json.loads((tmp_path / "m.json").read_text())
    assert set(merged["rows"]) == {"2", "3"}
    assert set(merged["rows"]["2"]) == {"datasets", "multi_condor", "stable_node"}
    md = (tmp_path / "m.md").read_text()
    assert md.count("\n| multi_condor |") == 2 and "with 5000 iterations" in md
    # The sweep's total time is the sum of its parts' (one per device call).
    assert merged["summary"]["wall_seconds"] == 3 * 100.0 + 2 * len("multi_condor") + len("stable_node")
    assert merged["summary"]["parts"] == 3 and "over 3 calls" in md
    # Tables of older runs have no units and no relative RMSE: shown as '-', not an error.
    assert "| `a` | - | multi_condor | 1.00 ± 0.00 | - |" in md

    (tmp_path / "bad.json").write_text(json.dumps(table("3", "stable_node", seeds=3)))
    bad = run_main(script, ["--merge", paths[0], tmp_path / "bad.json", "--out", tmp_path / "x"])
    assert bad.returncode != 0 and "seeds" in bad.stderr and not (tmp_path / "x.json").exists()

    # A part figure whose size is not a whole grid of its table's panels is refused by name.
    mpimg.imsave(tmp_path / "p1_fields.png", np.ones((31, 32, 3)))
    odd = run_main(script, ["--merge", *paths, "--out", tmp_path / "y"])
    assert odd.returncode != 0 and "p1_fields.png" in odd.stderr
    assert not any((tmp_path / f"y{suffix}").exists() for suffix in (".json", ".md", "_fields.png"))

    # With stacked CONDOR too, Figure 26: its three methods' columns alone, in the thesis' order.
    mpimg.imsave(tmp_path / "p1_fields.png", np.broadcast_to(colours[1], (30, 32, 3)).copy())
    paths.append(tmp_path / "p3.json")
    paths[-1].write_text(json.dumps(table("2", "stacked_condor")))
    mpimg.imsave(tmp_path / "p3_fields.png", np.broadcast_to((1.0, 1.0, 0.0), (30, 32, 3)).copy())
    assert run_main(script, ["--merge", *paths, "--out", tmp_path / "f"]).returncode == 0
    assert mpimg.imread(tmp_path / "f_fields.png").shape[:2] == (60, 96)  # multi_condor, stable_node, stacked
    fig26 = mpimg.imread(tmp_path / "f_fig26.png")[..., :3]
    assert fig26.shape == (60, 96, 3)
    expected = {(0, 0): (1.0, 1.0, 0.0), (0, 1): colours[1], (0, 2): colours[0], (1, 2): colours[2],
                (1, 0): (1.0, 1.0, 1.0)}  # columns stacked_condor, stable_node, multi_condor
    for (r, c), colour in expected.items():
        assert np.allclose(fig26[r * 30:(r + 1) * 30, c * 32:(c + 1) * 32], colour), (r, c)


def test_merge_finishes_a_group_from_parts_over_different_datasets(tmp_path, experiment, run_main):
    """A group's datasets run in two calls (``--datasets 2`` then ``--datasets 2:``) make one row: values side
    by side in the group's order, pooled over all runs again; a dataset missing or given twice is an error."""
    table1 = experiment("table1")
    dataset_slice = table1.dataset_slice
    assert ["a", "b", "c", "d"][dataset_slice("2")] == ["a", "b"]
    assert ["a", "b", "c", "d"][dataset_slice("3:")] == ["d"] and ["a", "b", "c"][dataset_slice("1:2")] == ["b"]

    rng = np.random.default_rng(0)
    values = {d: {"rmse": rng.uniform(1, 5, 2).tolist(), "dtwd": [1.0, 2.0], "frechet": [3.0, 4.0],
                  "spurious_pct": [0.0, float(i)], "goal_distance": [0.1, 0.2]} for i, d in enumerate("abc")}

    def part(method, names, train_seconds):
        per = {d: values[d] for d in names}
        row = {k: {"mean": -1.0, "std": -1.0} for k in ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")}
        row.update(runs_with_spurious=-1, train_seconds=train_seconds, iterations=50, by_construction="no",
                   per_dataset=per)
        return {"summary": {"device": "gpu", "preset": "table", "seeds": 2, "grid": 100, "grid_steps": 500,
                            "threshold": 2.0, "overrides": [], "iterations": 50, "date": "2026-12-20"},
                "rows": {"3": {"datasets": names, "units": ["mm"] * len(names), method: row}}}

    paths = {}
    for name, table in {"all": part("multi_condor", ["a", "b", "c"], 9.0), "first": part("stacked", ["a", "b"], 4.0),
                        "rest": part("stacked", ["c"], 3.0)}.items():
        paths[name] = tmp_path / f"{name}.json"
        paths[name].write_text(json.dumps(table))
    def merge(*names, out="m"):
        return run_main(table1.main, ["--merge", *(paths[n] for n in names), "--out", tmp_path / out])

    assert merge("all", "rest", "first").returncode == 0
    group = json.loads((tmp_path / "m.json").read_text())["rows"]["3"]
    assert group["datasets"] == ["a", "b", "c"] and group["units"] == ["mm"] * 3
    stacked = group["stacked"]
    assert list(stacked["per_dataset"]) == ["a", "b", "c"]  # the group's order, not the parts'
    rmse = np.concatenate([values[d]["rmse"] for d in "abc"])
    assert np.isclose(stacked["rmse"]["mean"], rmse.mean()) and np.isclose(stacked["rmse"]["std"], rmse.std())
    assert stacked["runs_with_spurious"] == 2 and stacked["train_seconds"] == 7.0
    assert group["multi_condor"]["rmse"]["mean"] == -1.0  # a row from one part is kept as it was
    missing = merge("all", "first", out="x")
    assert missing.returncode != 0 and "stacked has no runs on c" in missing.stderr
    twice = merge("all", "first", "first", out="y")
    assert twice.returncode != 0 and "on a, b is in two parts" in twice.stderr
    assert not list(tmp_path.glob("[xy].*"))


def test_merge_orders_methods_alike_in_every_group_and_names_the_machines_of_summed_times(tmp_path, experiment,
                                                                                         run_main):
    """Parts bringing a group's methods in another order give every group the same order; a row trained
    in parts on different machines has its seconds per machine in the JSON and a footnote in the markdown."""
    metrics = ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")

    def part(device, seconds, rows):
        row = {k: {"mean": 1.0, "std": 0.0} for k in metrics}
        return {"summary": {"device": device, "preset": "table", "seeds": 1, "grid": 100, "grid_steps": 500,
                            "threshold": 2.0, "overrides": [], "iterations": 50, "date": "2026-12-21"},
                "rows": {g: {"datasets": [d], **{m: {**row, "runs_with_spurious": 0, "train_seconds": seconds,
                                                      "by_construction": "no",
                                                      "per_dataset": {d: {k: [0.0] for k in metrics}}}
                                                  for m in methods}}
                         for g, (d, methods) in rows.items()}}

    parts = [part("gpu:H200", 160.0, {"2": ("a", ["multi", "stacked"]), "3": ("b", ["multi", "node"])}),
             part("gpu:H200", 5.0, {"3": ("c", ["node", "multi"])}),
             part("cpu:EPYC", 20000.0, {"3": ("b", ["stacked"])}),
             part("gpu:H200", 4.0, {"3": ("c", ["stacked"])})]
    paths = []
    for i, table in enumerate(parts):
        paths.append(tmp_path / f"p{i}.json")
        paths[-1].write_text(json.dumps(table))
    out = run_main(experiment("table1").main, ["--merge", *paths, "--out", tmp_path / "m"])
    assert out.returncode == 0, out.stderr
    merged = json.loads((tmp_path / "m.json").read_text())
    assert [m for m in merged["rows"]["3"] if m not in ("datasets", "units")] == ["multi", "stacked", "node"]
    stacked = merged["rows"]["3"]["stacked"]
    assert stacked["train_seconds"] == 20004.0
    assert stacked["train_seconds_by_device"] == {"gpu:H200": 4.0, "cpu:EPYC": 20000.0}
    assert merged["rows"]["3"]["node"]["train_seconds_by_device"] == {"gpu:H200": 165.0}
    md = (tmp_path / "m.md").read_text()
    assert "| 20004* |" in md and "| 165 |" in md
    assert "\\* stacked: train s summed over parts trained on different machines: 20000 s on cpu:EPYC, " \
           "4 s on gpu:H200." in md  # the parts' order
    assert md.count("summed over parts trained on different machines") == 1


def test_merge_seeds_joins_calls_over_seed_ranges_into_one_call_of_all_seeds(tmp_path, experiment, run_main):
    """Seeds of one cell run in separate calls (``--seed 0 --seeds 1``, then ``--seed 1 --seeds 2``): one
    table whose values are in seed order and pooled again, and which reads as one ``--seeds 3`` call, so it
    merges with other parts; overlapping or gapped ranges and different cells are errors, nothing written."""
    def part(seed, seeds, rmse, spurious, datasets=("a", "b")):
        per = {d: {"rmse": [r + 10 * i for r in rmse], "spurious_pct": spurious, "dtwd": rmse, "frechet": rmse,
                   "goal_distance": rmse} for i, d in enumerate(datasets)}
        row = {k: {"mean": -1.0, "std": -1.0} for k in ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")}
        row.update({"runs_with_spurious": -1, "train_seconds": 2.0 * seeds, "eval_seconds": 1.0, "iterations": 50,
               "by_construction": "no", "per_dataset": per})
        return {"summary": {"device": f"cpu{seed}", "preset": "table", "seeds": seeds, "seed": seed, "grid": 100,
                            "grid_steps": 500, "threshold": 2.0, "overrides": [], "iterations": 50,
                            "date": "2026-12-20", "wall_seconds": 5.0},
                "rows": {"3": {"datasets": list(datasets), "units": ["mm"] * len(datasets), "stacked": row}}}

    tables = {"s0": part(0, 1, [1.0], [0.0]), "s12": part(1, 2, [2.0, 3.0], [4.0, 0.0]),
              "s3": part(3, 1, [4.0], [0.0]), "s2": part(2, 1, [9.0], [0.0]),
              "other": part(3, 1, [4.0], [0.0], datasets=("a", "c")),
              "dataset_part": part(0, 3, [7.0, 7.0, 7.0], [0.0] * 3, datasets=("c",))}
    paths = {}
    for name, table in tables.items():
        paths[name] = tmp_path / f"{name}.json"
        paths[name].write_text(json.dumps(table))
    def merge(flag, *names, out):
        return run_main(experiment("table1").main, [flag, *(paths[n] for n in names), "--out", tmp_path / out])

    assert merge("--merge-seeds", "s12", "s0", out="m").returncode == 0  # any order: seed order out
    merged = json.loads((tmp_path / "m.json").read_text())
    assert merged["summary"]["seeds"] == 3 and merged["summary"]["seed"] == 0
    assert merged["summary"]["seed_parts"] == ["0-0", "1-2"] and merged["summary"]["wall_seconds"] == 10.0
    row = merged["rows"]["3"]["stacked"]
    assert row["per_dataset"]["a"]["rmse"] == [1.0, 2.0, 3.0] and row["per_dataset"]["b"]["rmse"] == [11.0, 12.0, 13.0]
    assert np.isclose(row["rmse"]["mean"], np.mean([1, 2, 3, 11, 12, 13]))
    assert row["runs_with_spurious"] == 2 and row["train_seconds"] == 6.0 and row["eval_seconds"] == 2.0
    assert "Seeds run in parts (0-0, 1-2)" in (tmp_path / "m.md").read_text()
    # The joined table has 3 seeds like a one-call part over another dataset, so the two merge into one row.
    paths["m"] = tmp_path / "m.json"
    assert merge("--merge", "m", "dataset_part", out="all").returncode == 0
    stacked = json.loads((tmp_path / "all.json").read_text())["rows"]["3"]["stacked"]
    assert list(stacked["per_dataset"]) == ["a", "b", "c"] and stacked["runs_with_spurious"] == 2

    for names, message in [(("s0", "s12", "s12"), "overlap"), (("s0", "s2"), "leave 1-1 out"),
                           (("s0", "s12", "other"), "methods or datasets")]:
        bad = merge("--merge-seeds", *names, out="x")
        assert bad.returncode != 0 and message in bad.stderr, (names, bad.stderr)
    assert not list(tmp_path.glob("x*"))
    assert merge("--merge-seeds", "s0", "s12", "s3", out="four").returncode == 0
    assert json.loads((tmp_path / "four.json").read_text())["summary"]["seeds"] == 4
    # A part from newer code with a metric the others lack: the joined table keeps the metrics all share.
    newer = part(3, 1, [4.0], [0.0])
    for values in newer["rows"]["3"]["stacked"]["per_dataset"].values():
        values["spurious_edge_pct"] = [0.0]
    paths["newer"] = tmp_path / "newer.json"
    paths["newer"].write_text(json.dumps(newer))
    assert merge("--merge-seeds", "s0", "s12", "newer", out="mixed").returncode == 0
    mixed = json.loads((tmp_path / "mixed.json").read_text())["rows"]["3"]["stacked"]
    assert "spurious_edge_pct" not in mixed["per_dataset"]["a"] and mixed["per_dataset"]["a"]["rmse"] == [1, 2, 3, 4]


def test_data_unit_names_the_unit_of_each_part_and_flags_mixes_of_units(experiment):
    table1 = experiment("table1")
    DATASETS, data_unit = table1.DATASETS, table1.data_unit
    assert data_unit("synthetic:two_goals") == "mm" and data_unit("mix:lasa:JShape+lasa:Sshape#spacing=0.8") == "mm"
    assert data_unit("mix:files:/x/mountain+files:/x/G_angle#spacing=0.8") == "px"
    # A mix scales its parts to their mean size: LASA (mm) with LAIR (px) is in neither unit.
    assert data_unit("mix:lasa:LShape+files:/x/mountain+lasa:JShape#spacing=0.7") == "mixed"
    assert [data_unit(s) for s in DATASETS["3"][1]] == ["mm", "mm", "mm", "mixed"]


def test_table1_from_run_folders_pools_seeds_per_dataset_and_rejects_mixed_protocols(tmp_path, experiment):
    """Seeds trained in separate `mamp train` calls (as on a CPU) make one table; a seed given twice, or
    runs of one row trained with different settings, are errors naming the folder."""
    import shutil

    import pytest

    from mamp_jax.cli import main

    common = ["--preset", "tiny", "--method", "multi_condor", "--iterations", "20", "--no-progress", "--set",
              "chunk=10", "grid=5", "grid_steps=10"]
    # b trains the same shapes as a (two seeds): its programs come from the compilation cache.
    runs = {"a": ("synthetic:two_goals?n_points=60", "2", 0, 2), "b": ("synthetic:two_goals?n_points=60", "2", 2, 2),
            "c": ("synthetic:three_goals?n_points=60", "3", 0, 1)}
    for name, (data, goals, seed, seeds) in runs.items():
        assert main(["train", "--data", data, "--goals", goals, "--seed", str(seed), "--seeds", str(seeds),
                     "--out", str(tmp_path / name), *common]) == 0
    table1 = experiment("table1")
    table = table1.table_from_runs([tmp_path / n for n in ("a", "b", "c")])
    assert set(table["rows"]) == {"2", "3"}
    row = table["rows"]["2"]["multi_condor"]
    assert table["rows"]["2"]["datasets"] == ["two_goals_npoints60"] and table["rows"]["2"]["units"] == ["mm"]
    assert row["seeds"] == {"two_goals_npoints60": [0, 1, 2, 3]}
    metrics = [json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("a", "b")]
    pooled = metrics[0]["rmse"]["per_seed"] + metrics[1]["rmse"]["per_seed"]
    # Multi-Condor runs also report whether each latent goal keeps its own latent attractor, per seed.
    latent = metrics[0]["latent_attractors"]
    assert len(latent["distinct"]) == len(latent["separation"]) == 2 and min(latent["separation"]) > 0
    assert row["per_dataset"]["two_goals_npoints60"]["rmse"] == pooled
    assert np.isclose(row["rmse"]["mean"], np.mean(pooled)) and np.isclose(row["rmse"]["std"], np.std(pooled))
    assert row["train_seconds"] == metrics[0]["run"]["train_seconds"] + metrics[1]["run"]["train_seconds"]
    assert table["summary"]["seeds"] == "1-4" and table["summary"]["iterations"] == 20
    md = table1.markdown(table)
    assert "Built from 3 `mamp train` run folders" in md and "| multi_condor |" in md
    assert f"| {row['runs_with_spurious']}/4 |" in md  # four runs pooled in the 2-goal row
    # The edge share of the spurious starts is a column; a run from before it was counted leaves it out ('-').
    edge = metrics[0]["spurious_edge_pct"]["per_seed"] + metrics[1]["spurious_edge_pct"]["per_seed"]
    assert row["per_dataset"]["two_goals_npoints60"]["spurious_edge_pct"] == edge
    assert "| at the edge |" in md and f"| {table1.fmt(row['spurious_edge_pct'])} |" in md
    per = row["per_dataset"]["two_goals_npoints60"]
    per_line = [line for line in md.splitlines() if line.startswith("| `two_goals_npoints60` |")][0]
    assert f"| {table1.fmt({'mean': np.mean(per['spurious_edge_pct']), 'std': np.std(per['spurious_edge_pct'])})} |" \
        in per_line
    shutil.copytree(tmp_path / "b", tmp_path / "b_old")
    older = json.loads((tmp_path / "b_old" / "metrics.json").read_text())
    del older["spurious_edge_pct"]
    (tmp_path / "b_old" / "metrics.json").write_text(json.dumps(older))
    mixed = table1.table_from_runs([tmp_path / "a", tmp_path / "b_old"])["rows"]["2"]["multi_condor"]
    assert "spurious_edge_pct" not in mixed and mixed["rmse"] == row["rmse"]
    mixed_md = table1.markdown(table1.table_from_runs([tmp_path / "a", tmp_path / "b_old"]))
    assert any(line.startswith("| multi_condor |") and line.split(" | ")[7] == "-" for line in mixed_md.splitlines())

    # A folder written before metrics.json named its dataset: the name comes from preparing the data.
    shutil.copytree(tmp_path / "a", tmp_path / "old")
    old = json.loads((tmp_path / "old" / "metrics.json").read_text())
    del old["run"]["name"]
    (tmp_path / "old" / "metrics.json").write_text(json.dumps(old))
    assert table1.table_from_runs([tmp_path / "old"])["rows"]["2"]["datasets"] == ["two_goals_npoints60"]
    with pytest.raises(ValueError, match=r"seed 0 of multi_condor on two_goals_npoints60"):
        table1.table_from_runs([tmp_path / "a", tmp_path / "a"])
    # Same seeds as b but another learning rate: not one row.
    shutil.copytree(tmp_path / "b", tmp_path / "d")
    meta = json.loads((tmp_path / "d" / "config.json").read_text())
    meta["config"]["learning_rate"] *= 2
    meta["seed"] = 5
    (tmp_path / "d" / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"run .*d: multi_condor config differs .* in learning_rate="):
        table1.table_from_runs([tmp_path / "a", tmp_path / "d"])
    # An unfinished folder is named, not half-read.
    meta["status"] = "training"
    (tmp_path / "d" / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"run .*d: not finished"):
        table1.table_from_runs([tmp_path / "d"])


@pytest.mark.slow  # about 1 min on 2 cores: training, a table and a re-evaluation
def test_saved_cell_reevaluates_to_the_table_and_sorts_its_trapped_starts(tmp_path, experiment):
    out = tmp_path / "t"
    cmd = [sys.executable, str(ROOT / "experiments" / "table1.py"), "--preset", "tiny", "--seeds", "2", "--seed", "1",
           "--goals", "3", "--datasets", "3:", "--methods", "stacked_condor", "--iterations", "20", "--grid", "8",
           "--grid-steps", "10", "--out", str(out), "--set", "chunk=10", "--save-params"]
    subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
    table = json.loads(out.with_suffix(".json").read_text())
    (name, per), = table["rows"]["3"]["stacked_condor"]["per_dataset"].items()
    cell = tmp_path / "t_params" / "3_stacked_condor"
    stacked_traps = experiment("stacked_traps")
    run = 1  # the second run: its seed comes from the run index
    report = stacked_traps.main([str(cell), "--run", str(run), "--out", str(tmp_path / f"r{run}")])
    # The saved models and the rebuilt data give back the table's grid numbers for that run and seed.
    assert report["dataset"] == name and report["seed"] == 1 + run
    assert np.isclose(report["spurious_pct"], per["spurious_pct"][run])
    assert np.isclose(report["still_moving_pct"], per["spurious_moving_pct"][run])
    assert np.isclose(report["trapped_pct"], per["spurious_pct"][run] - per["spurious_moving_pct"][run])
    kinds = ("trapped_head_on", "trapped_at_workspace_edge", "trapped_own_equilibrium", "trapped_other")
    assert sum(report[k] for k in kinds) == report["trapped"]
    assert report["trapped_at_workspace_edge"] <= report["grid_at_edge"] <= report["trapped"]
    assert np.isclose(100.0 * report["grid_at_edge"] / 8 ** 2, per["spurious_edge_pct"][run])
    assert (tmp_path / f"r{run}.png").stat().st_size > 10_000
    with pytest.raises(SystemExit, match="runs 0..1"):
        stacked_traps.main([str(cell), "--run", "2"])
    # mamp evaluate takes the cell's one dataset and its recorded (resolved) spec, and gives the table's values.
    from mamp_jax.pipeline import evaluate_job

    again = evaluate_job(cell, out_file=tmp_path / "again.json")
    assert again["run"]["dataset"] == name and again["run"]["runs"] == [0, 2]
    for key in ("spurious_pct", "spurious_edge_pct", "rmse"):
        np.testing.assert_allclose(again[key]["per_seed"], per[key], rtol=1e-5, atol=1e-6)


def test_boundary_geometry_finds_the_nearest_region_boundary(experiment):
    boundary_geometry = experiment("stacked_traps").boundary_geometry
    goals = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
    points = np.array([[0.9, 0.1], [0.1, 1.5], [1.5, 3.0]])
    own, other, distance, normal = (np.asarray(a) for a in boundary_geometry(points, goals))
    assert own.tolist() == [0, 0, 2] and other.tolist() == [1, 2, 1]
    # (0.9, 0.1): 0.1 left of x = 1; (0.1, 1.5): 0.9 left of x = 1 but 0.5 below y = 2, so goal 2's side.
    np.testing.assert_allclose(distance[:2], [0.1, 0.5], atol=1e-6)
    np.testing.assert_allclose(normal[1], [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(normal[0], [1.0, 0.0], atol=1e-6)
    # Goal 2's region at (1.5, 3): the bisector with goal 1 is nearer than the one with goal 0 (y = 2).
    direction = goals[1] - goals[2]
    d2 = np.sum((points[2] - goals) ** 2, axis=-1)
    signed = (d2[1] - d2[2]) / (2 * np.linalg.norm(direction))
    np.testing.assert_allclose(distance[2], signed, rtol=1e-6)
    np.testing.assert_allclose(normal[2], direction / np.linalg.norm(direction), atol=1e-6)


def test_worker_jobs_deal_groups_then_methods_out_over_the_workers(experiment):
    jobs = experiment("table1").worker_jobs
    methods = ["a", "b", "c", "d"]
    assert jobs(["2", "3"], methods, 1) == [(["2", "3"], methods)]
    assert jobs(["2", "3"], methods, 2) == [(["2"], methods), (["3"], methods)]
    # 5 workers for 2 groups: 3 share group 2's methods, 2 group 3's; every cell exactly once.
    five = jobs(["2", "3"], methods, 5)
    assert five == [(["2"], ["a", "d"]), (["2"], ["b"]), (["2"], ["c"]), (["3"], ["a", "c"]), (["3"], ["b", "d"])]
    # More workers than cells: no worker without a cell.
    assert jobs(["2"], ["a", "b"], 4) == [(["2"], ["a"]), (["2"], ["b"])]
    with pytest.raises(SystemExit, match="--workers 0"):
        jobs(["2"], methods, 0)


def test_worker_envs_share_one_gpu_or_deal_the_workers_over_several(experiment):
    envs = experiment("table1").worker_envs
    one = envs({"A": "1"}, 4)
    assert [e["XLA_PYTHON_CLIENT_MEM_FRACTION"] for e in one] == ["0.23"] * 4  # 0.9 / 4 each, one GPU
    assert all("CUDA_VISIBLE_DEVICES" not in e and e["A"] == "1" for e in one)
    # 5 workers over 2 GPUs: 0, 2, 4 on GPU 0 (a third each), 1, 3 on GPU 1 (half each).
    five = envs({}, 5, 2)
    assert [e["CUDA_VISIBLE_DEVICES"] for e in five] == ["0", "1", "0", "1", "0"]
    assert [e["XLA_PYTHON_CLIENT_MEM_FRACTION"] for e in five] == ["0.30", "0.45", "0.30", "0.45", "0.30"]
    # The caller's device list is dealt out, and a memory fraction the caller set is kept.
    picked = envs({"CUDA_VISIBLE_DEVICES": "4,6", "XLA_PYTHON_CLIENT_MEM_FRACTION": "0.5"}, 2, 2)
    assert [(e["CUDA_VISIBLE_DEVICES"], e["XLA_PYTHON_CLIENT_MEM_FRACTION"]) for e in picked] == [("4", "0.5"),
                                                                                                  ("6", "0.5")]
    with pytest.raises(SystemExit, match="CUDA_VISIBLE_DEVICES=3 names only 1"):
        envs({"CUDA_VISIBLE_DEVICES": "3"}, 4, 2)
    with pytest.raises(SystemExit, match="--gpus 4 with 2 worker"):
        envs({}, 2, 4)
    with pytest.raises(SystemExit, match="--gpus 2: deals out worker processes"):
        experiment("table1").main(["--gpus", "2"])


@pytest.mark.slow  # about 100 s on 2 cores (three training processes); the dealing is test_worker_jobs_...'s
def test_workers_train_the_same_models_as_one_process_and_time_the_whole_run(tmp_path):
    """--workers 2 on one group (its methods split over the two workers; how groups are dealt out is
    test_worker_jobs_...'s): the merged table equals the one-process table cell for cell, methods in the order
    asked for, and its wall time covers every worker's."""
    common = [sys.executable, str(ROOT / "experiments" / "table1.py"), "--preset", "tiny", "--seeds", "1",
              "--goals", "2", "--datasets", "1", "--methods", "stable_node,multi_condor", "--iterations", "20",
              "--grid", "5", "--grid-steps", "10", "--set", "chunk=10"]
    one, many = tmp_path / "one", tmp_path / "many"
    subprocess.run([*common, "--out", str(one)], capture_output=True, text=True, check=True, cwd=ROOT)
    done = subprocess.run([*common, "--out", str(many), "--workers", "2"], capture_output=True, text=True,
                          check=True, cwd=ROOT)
    assert "worker 0: groups 2, methods stable_node" in done.stdout
    assert "worker 1: groups 2, methods multi_condor" in done.stdout
    a, b = (json.loads(p.with_suffix(".json").read_text()) for p in (one, many))
    assert list(b["rows"]) == ["2"]
    rows_a, rows_b = a["rows"]["2"], b["rows"]["2"]
    assert list(rows_b) == list(rows_a)  # datasets, units, then methods as asked
    for method in ("stable_node", "multi_condor"):
        for d, per in rows_a[method]["per_dataset"].items():
            for key in ("rmse", "spurious_pct", "goal_distance"):
                assert rows_b[method]["per_dataset"][d][key] == per[key], (method, key)
    s = b["summary"]
    assert s["workers"] == 2 and len(s["worker_wall_seconds"]) == 2 and "parts" not in s
    assert s["wall_seconds"] >= max(s["worker_wall_seconds"])
    assert "2 worker processes at once on one machine" in many.with_suffix(".md").read_text()
    assert (tmp_path / "many_fields.png").stat().st_size > 10_000
    assert all((tmp_path / f"many_w{w}.log").is_file() for w in range(2))
