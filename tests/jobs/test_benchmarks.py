"""The benchmark scripts run at a tiny size and report what they measured (no rows recorded)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mamp_jax.config import preset

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"


def _run(script, *args, env_extra=None):
    env = {**os.environ, "MAMP_BENCH_NO_RECORD": "1", **(env_extra or {})}
    out = subprocess.run([sys.executable, str(BENCH / script), *args], cwd=BENCH, capture_output=True, text=True,
                         env=env, check=True).stdout
    return [json.loads(chunk) for chunk in _json_objects(out)]


def _json_objects(text):
    """The indented JSON objects the scripts print, one per row."""
    depth, start = 0, None
    for i, ch in enumerate(text):
        if ch == "{":
            depth, start = depth + 1, i if depth == 0 else start
        elif ch == "}":
            depth -= 1
            if depth == 0:
                yield text[start:i + 1]


@pytest.mark.slow
def test_seed_scaling_reports_each_seed_count():
    rows = _run("seed_scaling.py", "--size", "tiny", "--seeds", "1,4", "--chunk", "5", "--repeats", "1",
                "--set", "remat=dots")
    assert [r["seeds"] for r in rows] == [1, 4]
    assert all(r["remat"] == "dots" and r["overrides"] == ["remat=dots"] for r in rows)  # the row says what ran
    assert rows[0]["cost_vs_one_seed"] == 1.0 and rows[1]["cost_vs_one_seed"] > 0
    for r in rows:
        assert r["compile_seconds"] > 0 and r["seconds_per_chunk"] > 0
        assert r["model_iterations_per_second"] == pytest.approx(r["iterations_per_second"] * r["seeds"], rel=1e-3)
        assert r["projected_models_per_hour"] == pytest.approx(
            r["model_iterations_per_second"] * 3600 / preset("tiny").iterations, rel=1e-3)


@pytest.mark.slow
def test_train_sweep_moves_one_axis_at_a_time():
    rows = _run("train_sweep.py", "--size", "tiny", "--methods", "multi_condor", "--batch", "16", "--window", "",
                "--latent", "", "--goals", "3", "--chunk", "5", "--repeats", "1")
    by_axis = {r["axis"]: r for r in rows}
    assert set(by_axis) == {"batch", "goals"}
    assert by_axis["batch"]["batch_size"] == 16 and by_axis["batch"]["n_goals"] == 2
    assert by_axis["goals"]["n_goals"] == 3 and by_axis["goals"]["data"] == "synthetic:three_goals"
    assert by_axis["goals"]["batch_size"] != 16  # the others stay at the preset


@pytest.mark.slow
def test_selection_round_times_the_joint_and_the_separate_rollouts(tmp_path):
    # A seed_scaling row of this device for 2 seeds gives the round's share of its training iterations.
    from mamp_jax.device import device_description

    row = {"benchmark": "seed_scaling", "device": device_description(), "method": "condor", "size": "tiny",
           "seeds": 2, "model_iterations_per_second": 1000.0}
    (tmp_path / "results.jsonl").write_text(json.dumps(row) + "\n")
    rows = _run("selection_round.py", "--size", "tiny", "--seeds", "1,2", "--repeats", "1", "--set",
                "select_steps=30", "select_every=100", env_extra={"MAMP_BENCH_OUT": str(tmp_path)})
    assert [r["seeds"] for r in rows] == [1, 2] and rows[0]["select_steps"] == 30
    for r in rows:
        assert r["round_seconds_joint"] > 0 and r["round_seconds_apart"] > 0
        assert r["speedup"] == pytest.approx(r["round_seconds_apart"] / r["round_seconds_joint"], rel=0.05)
    assert rows[0]["rate_seeds"] == rows[1]["rate_seeds"] == 2  # the nearest recorded seed count
    assert rows[1]["round_share_joint"] == pytest.approx(rows[1]["round_seconds_joint"] / (2 * 100 / 1000.0),
                                                         rel=0.02)


def test_grid_eval_sweeps_sizes_and_steps():
    rows = _run("grid_eval.py", "--preset", "tiny", "--grid", "4,8", "--steps", "3,6", "--batch", "16",
                "--repeats", "1")
    assert [(r["grid_points"], r["steps"]) for r in rows] == [(16, 3), (16, 6), (64, 3), (64, 6)]
    assert all(r["batch"] == 16 and r["start_steps_per_second"] > 0 for r in rows)


def test_cost_growth_fits_the_loglog_slope(tmp_path):
    results = tmp_path / "results.jsonl"
    rows = [{"benchmark": "seed_scaling", "device": "cpu:test", "method": "condor", "seeds": s,
             "seconds_per_chunk": 0.5 * s} for s in (1, 4, 16)]  # linear in seeds
    rows += [{"benchmark": "grid_eval", "device": "cpu:test", "grid_points": n, "steps": k,
              "seconds": 1e-3 * (n * k) ** 0.5} for n in (100, 10_000) for k in (100, 400)]  # square root
    rows.append({"benchmark": "seed_scaling", "device": "gpu:other", "method": "condor", "seeds": 2,
                 "seconds_per_chunk": 99.0})  # another device: ignored
    rows.append({"benchmark": "seed_scaling", "device": "cpu:test", "method": "condor", "seeds": 16,
                 "activation_dtype": "bfloat16", "seconds_per_chunk": 0.1})  # another precision: ignored
    rows.append({"benchmark": "seed_scaling", "device": "cpu:test", "method": "condor", "seeds": 16,
                 "remat": "step", "seconds_per_chunk": 30.0})  # rematerialised: another program, ignored
    rows.append({"benchmark": "seed_scaling", "device": "cpu:test", "method": "condor", "seeds": 16,
                 "xla_flags": "--xla_gpu_enable_triton_gemm=false", "seconds_per_chunk": 20.0})  # other XLA options
    results.write_text("\n".join(json.dumps(r) for r in rows))
    out = subprocess.run([sys.executable, str(BENCH / "cost_growth.py"), "--device", "cpu:test", "--results",
                          str(results), "--out", str(tmp_path / "growth.png")], cwd=BENCH, capture_output=True,
                         text=True, env={**os.environ, "MAMP_BENCH_NO_RECORD": "1"}, check=True).stdout
    table = {r["axis"]: r for r in map(json.loads, (line for line in out.splitlines() if line.startswith("{")))}
    assert table["condor: seeds per call"]["loglog_slope"] == pytest.approx(1.0)
    assert table["condor: seeds per call"]["time_ratio"] == pytest.approx(16.0)
    assert table["grid: start states (100 steps)"]["loglog_slope"] == pytest.approx(0.5)
    assert table["grid: steps (10000 starts)"]["loglog_slope"] == pytest.approx(0.5)
    assert (tmp_path / "growth.png").stat().st_size > 10_000


@pytest.mark.slow
def test_sharded_sweep_splits_the_seeds_and_matches_the_one_device_run():
    env = {"JAX_NUM_CPU_DEVICES": "2"}
    rows = _run("sharded_sweep.py", "--size", "tiny", "--seeds", "4", "--devices", "1,all", "--iterations", "20",
                "--chunk", "10", env_extra=env)
    assert [r["devices"] for r in rows] == [1, 2]
    for r in rows:
        assert r["seconds_per_chunk"] > 0 and r["compile_seconds"] > 0
        assert r["speedup"] == pytest.approx(r["one_device_seconds_per_chunk"] / r["seconds_per_chunk"], rel=1e-2)
        assert r["efficiency"] == pytest.approx(r["speedup"] / r["devices"], rel=1e-2)
        # 20 iterations over 2 devices: the same models, to float rounding.
        assert r["max_param_difference_relative"] < 1e-5 and r["max_loss_difference_relative"] < 1e-4
    assert rows[0]["max_param_difference"] == 0.0  # a one-device mesh runs the very same arithmetic
    bad = subprocess.run([sys.executable, str(BENCH / "sharded_sweep.py"), "--size", "tiny", "--seeds", "3",
                          "--devices", "2", "--iterations", "10", "--chunk", "10"], cwd=BENCH, capture_output=True,
                         text=True, env={**os.environ, "MAMP_BENCH_NO_RECORD": "1", **env})
    assert bad.returncode != 0 and "3 seeds do not split evenly over 2 devices" in bad.stderr


@pytest.fixture
def profile_step(monkeypatch):
    """``benchmarks/profile_step.py`` as a module, without its XLA_FLAGS edit leaking into other tests."""
    import importlib

    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_gpu_enable_command_buffer=")
    monkeypatch.syspath_prepend(str(BENCH))
    return importlib.import_module("profile_step")


def _event(name, ts, dur, module="jit_train", tid=1):
    return {"ph": "X", "pid": 1, "tid": tid, "name": name, "ts": ts, "dur": dur, "args": {"hlo_module": module}}


def test_profile_summary_counts_each_kernel_once_per_iteration(profile_step):
    events = [
        _event("while.7", 0, 100),  # a CPU loop event enclosing its body's thunks: not counted itself
        _event("dot.1", 0, 30), _event("fusion.2", 40, 10), _event("concatenate_fusion", 60, 20),
        _event("gemm_fusion_dot_general_3", 0, 50, tid=2),  # another thread: a leaf of its own
        _event("loop_add_fusion", 0, 1, module="jit_init"),  # a smaller program: left out
        {"ph": "X", "pid": 1, "tid": 1, "name": "host work", "ts": 0, "dur": 500, "args": {}},  # no module
    ]
    summary = profile_step.summarize(events, iterations=2, top=2)
    assert summary["module"] == "jit_train"
    assert summary["kernels_per_iteration"] == 2.0  # 4 leaves over 2 iterations
    assert summary["kernel_ms_per_iteration"] == pytest.approx(110 / 2 / 1e3)
    assert summary["ms_per_iteration_by_kind"] == pytest.approx(
        {"matmul": 0.04, "concatenate": 0.01, "elementwise": 0.005})
    assert [k["name"] for k in summary["top_kernels"]] == ["gemm_fusion_dot_general_3", "dot.1"]
    assert summary["top_kernels"][1]["mean_us"] == 30 and summary["top_kernels"][1]["per_iteration"] == 0.5
    with pytest.raises(RuntimeError, match="no kernel events"):
        profile_step.summarize(events[-1:], iterations=1, top=1)


def test_profile_timeline_merges_streams_and_classes_the_gaps(profile_step):
    kernels = [_event("a", 0, 10), _event("b", 5, 10, tid=2),  # overlapping on two streams: busy 0-15
               _event("c", 16, 4),  # a 1 us gap
               _event("d", 23, 2),  # 3 us
               _event("e", 225, 25)]  # 200 us
    line = profile_step.timeline(kernels, iterations=2)
    assert line["busy_ms_per_iteration"] == pytest.approx(46 / 2 / 1e3)
    assert line["span_ms_per_iteration"] == pytest.approx(250 / 2 / 1e3)
    assert line["streams"] == 2
    assert line["gaps_per_iteration"] == {"<2us": 0.5, "<5us": 0.5, "<20us": 0, "<100us": 0, ">=100us": 0.5}
    assert line["gap_ms_per_iteration"][">=100us"] == pytest.approx(0.1)
    assert sum(line["gap_ms_per_iteration"].values()) == pytest.approx(
        line["span_ms_per_iteration"] - line["busy_ms_per_iteration"])
    # gaps of 5 us or more, by the kernel ending last before them ("b" outlasts "a") and the next one
    assert line["gaps_between"] == [{"after": "d", "before": "e", "per_iteration": 0.5, "ms_per_iteration": 0.1}]
    assert profile_step.timeline(kernels[:4], iterations=1)["gaps_between"] == []
    host = [{"ph": "X", "pid": 9, "tid": 1, "name": n, "ts": 0, "dur": 1} for n in ("cuGraphLaunch",) * 3 + ("x",)]
    assert profile_step.host_calls(host + kernels, device_pids=[1], iterations=2) == {"cuGraphLaunch": 1.5}
    # with no event naming a module, the GPU timelines' events count as one
    unnamed = [{**e, "args": {}} for e in kernels]
    summary = profile_step.summarize(unnamed, iterations=2, top=1, device_pids=[1])
    assert summary["module"] == "(unannotated)" and summary["kernels_per_iteration"] == 2.5
    # on a GPU timeline kernels that overlap on one thread (a CUDA graph's trace) are all counted
    graph = [_event("long", 0, 100), _event("short", 10, 5), _event("next", 120, 10)]
    on_gpu = profile_step.summarize(graph, iterations=1, top=3, device_pids=[1])
    assert on_gpu["kernels_per_iteration"] == 3 and on_gpu["busy_ms_per_iteration"] == pytest.approx(0.11)
    assert profile_step.summarize(graph, iterations=1, top=3)["kernels_per_iteration"] == 2  # CPU: leaves


def test_hlo_census_reads_the_compiled_loop_body(profile_step):
    import jax
    import jax.numpy as jnp

    def chunk(w, x):  # a scan whose body holds one matmul and elementwise work
        return jax.lax.scan(lambda w, _: (jnp.tanh(w @ x) + 1.0, None), w, None, length=3)[0]

    text = jax.jit(chunk).lower(jnp.ones((8, 8)), jnp.ones((8, 8))).compile().as_text()
    census = profile_step.hlo_census(text)
    # the body's matmul and elementwise work, fused however the backend chooses
    assert census["ops"]["fusion"] >= 2 and sum(census["fusions"].values()) == census["ops"]["fusion"]
    assert "while" not in census["ops"]  # the body's own ops, not the loop that holds it
    flat = jax.jit(lambda x: jnp.tanh(x) + 1.0).lower(jnp.ones(4)).compile().as_text()
    with pytest.raises(ValueError, match="no while loop"):
        profile_step.hlo_census(flat)


@pytest.mark.slow
def test_profile_step_profiles_the_vmapped_program():
    (row,) = _run("profile_step.py", "--size", "tiny", "--seeds", "2", "--chunk", "3", "--top", "5")
    assert row["seeds"] == 2 and row["module"] and len(row["top_kernels"]) == 5
    assert row["kernels_per_iteration"] > 10 and row["ms_per_iteration"] > 0
    assert sum(row["ms_per_iteration_by_kind"].values()) == pytest.approx(row["kernel_ms_per_iteration"], rel=1e-2)
    assert sum(row["hlo_loop_body"]["ops"].values()) > 10 and row["run_groups"] == 1
    assert 0 < row["busy_ms_per_iteration"] <= row["span_ms_per_iteration"] and not row["graphs"]
    # --set run_groups=2 profiles the grouped program: its loop body holds the step twice
    (grouped,) = _run("profile_step.py", "--size", "tiny", "--seeds", "2", "--chunk", "3", "--top", "5", "--set",
                      "run_groups=2")
    assert grouped["run_groups"] == 2
    assert grouped["hlo_loop_body"]["ops"]["fusion"] >= 1.5 * row["hlo_loop_body"]["ops"]["fusion"]


def test_commit_is_marked_dirty_when_tracked_code_differs(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    monkeypatch.delenv("MAMP_BENCH_COMMIT", raising=False)  # a caller's own setting would override HEAD
    import _common

    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    (tmp_path / "benchmarks").mkdir()
    for name in ("code.py", "benchmarks/results.jsonl", "benchmarks/RESULTS.md"):
        (tmp_path / name).write_text("a\n")
    for args in (["init", "-q"], ["add", "."], ["commit", "-qm", "c"]):
        subprocess.run(git + args, cwd=tmp_path, check=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tmp_path, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert _common._commit(tmp_path / "benchmarks") == head
    (tmp_path / "benchmarks" / "results.jsonl").write_text("a\nb\n")  # the benchmarks' own output
    (tmp_path / "untracked.py").write_text("x\n")
    assert _common._commit(tmp_path / "benchmarks") == head
    (tmp_path / "code.py").write_text("b\n")
    assert _common._commit(tmp_path / "benchmarks") == head + "+dirty"
    assert _common._commit(tmp_path / "nowhere") == "unknown"
    monkeypatch.setenv("MAMP_BENCH_COMMIT", "abc1234")  # the sender names the tree it sent
    assert _common._commit(tmp_path / "benchmarks") == "abc1234"


def test_rows_and_tables_go_to_MAMP_BENCH_OUT_when_set(tmp_path, monkeypatch):
    # A background job on the device writes outside the tracked tree, which each device call re-copies.
    monkeypatch.syspath_prepend(str(BENCH))
    monkeypatch.delenv("MAMP_BENCH_NO_RECORD", raising=False)
    monkeypatch.setenv("MAMP_BENCH_COMMIT", "abc1234")
    out = tmp_path / "bg" / "job"
    monkeypatch.setenv("MAMP_BENCH_OUT", str(out))
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_graph_enable_concurrent_region=true --xla_gpu_enable_triton_gemm=false")
    import _common

    before = {name: (BENCH / name).read_bytes() for name in ("results.jsonl", "RESULTS.md")}
    _common.report("probe", {"value": 1.5})
    _common.append_table("Probe", [{"value": 1.5}], ["value"])
    row = json.loads((out / "results.jsonl").read_text())
    assert row["benchmark"] == "probe" and row["value"] == 1.5 and row["commit"] == "abc1234"
    table = (out / "RESULTS.md").read_text()
    assert "### Probe" in table and "| 1.5 |" in table
    # The heading names the XLA options beyond mamp's defaults (here: one), not the defaults themselves.
    assert "XLA_FLAGS beyond mamp's defaults: `--xla_gpu_enable_triton_gemm=false`." in table
    assert "concurrent_region" not in table
    assert {name: (BENCH / name).read_bytes() for name in before} == before  # the tracked files are untouched


@pytest.mark.slow
def test_step_cost_counts_the_same_work_per_model_and_converts_measured_speeds(tmp_path):
    rows = _run("step_cost.py", "--size", "tiny", "--seeds", "1,3")
    assert [r["seeds"] for r in rows] == [1, 3]
    flops = [r["flops_per_model_iteration"] for r in rows]
    # The forward matmuls alone: about 160 states a step (4 imitation steps and 1 stability step of 32, the
    # goals) through encoder, gain network and decoder (12.5 kFLOP a state at 32 wide) = 2 MFLOP.
    assert flops[0] > 2e6 and flops[1] == pytest.approx(flops[0], rel=0.1)  # (0.1 % apart at the condor size)
    assert all(r["bytes_per_model_iteration"] > 0 for r in rows)
    # Scratch memory is for all seeds together: three models need more than one.
    assert 0 < rows[0]["temp_bytes"] < rows[1]["temp_bytes"]
    # The stored activations: at least the 4 imitation steps' 32 x 32 hidden states of one layer, the same for
    # any seed count.
    residuals = rows[0]["residual_bytes_per_model"]
    assert residuals > 4 * 32 * 32 * 4 and rows[1]["residual_bytes_per_model"] == residuals

    sys.path.insert(0, str(BENCH))
    try:
        import step_cost
    finally:
        sys.path.remove(str(BENCH))
    # The residuals alone (traced, not compiled) for the settings that trade them: recomputing each step in
    # the backward pass (remat) keeps less; stored in bfloat16, the float32 activations at half their bytes
    # (the parameters and integers as they are); bfloat16 activations with float32 states in between.
    tiny, spec = preset("tiny", "multi_condor").replace(select_every=0), rows[0]["data"]
    assert step_cost.residual_bytes(tiny, spec) == residuals
    assert step_cost.residual_bytes(tiny.replace(remat="step"), spec) < residuals / 2
    assert residuals / 2 <= step_cost.residual_bytes(tiny.replace(remat="bfloat16"), spec) < 0.6 * residuals
    assert residuals / 2 <= step_cost.residual_bytes(tiny.replace(activation_dtype="bfloat16"), spec) < 0.75 * residuals
    results = tmp_path / "results.jsonl"
    rows = [{"benchmark": "seed_scaling", "method": "multi_condor", "seeds": 64, "device": "gpu:NVIDIA H200 x1",
             "model_iterations_per_second": v, "activation_dtype": dtype, "commit": c}
            for v, dtype, c in ((1.0, "float32", "a"), (2.0, "float32", "b"), (9.0, "bfloat16", "c"))]
    results.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert step_cost.newest_rate("gpu:NVIDIA_H200", "multi_condor", 64, results)["commit"] == "b"
    assert step_cost.newest_rate("gpu:NVIDIA_H100", "multi_condor", 64, results) is None


@pytest.mark.slow
def test_gradient_error_ranks_the_precision_options():
    row = _run("gradient_error.py", "--size", "tiny", "--after", "0",
               "--variants", "tf32_matmuls,bf16_layers,fp16_layers,fp16_unscaled")[0]
    assert row["after_iterations"] == 0 and row["loss_scale"] == 2.0**15
    # TF32 rounds only the matmul operands; bfloat16 layers round every activation to 8 significant bits;
    # float16 to 11, and its loss scale keeps the cotangents out of its subnormals.
    assert 0 < row["tf32_matmuls"] < row["fp16_layers"] < row["fp16_unscaled"] < row["bf16_layers"] < 0.5, row
    bad = subprocess.run([sys.executable, str(BENCH / "gradient_error.py"), "--variants", "fp8"], cwd=BENCH,
                         capture_output=True, text=True, env={**os.environ, "MAMP_BENCH_NO_RECORD": "1"})
    assert bad.returncode != 0 and "unknown fp8" in bad.stderr


def test_device_runner_runs_a_benchmark_and_leaves_its_rows_in_OUT(tmp_path):
    runner = BENCH / "device" / "run.sh"
    env = {k: v for k, v in os.environ.items() if k not in ("MAMP_BENCH_NO_RECORD", "MAMP_BENCH_OUT", "MODE")}
    env.update(OUT=str(tmp_path), MAMP_RUN_READY="1", MAMP_BENCH_COMMIT="abc1234",
               PYTHONPATH=os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]))
    out = subprocess.run(["bash", str(runner), "grid_eval", "--preset", "tiny", "--grid", "4,8", "--steps", "3",
                          "--repeats", "1"], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert [r["grid_points"] for r in rows] == [16, 64] and {r["commit"] for r in rows} == {"abc1234"}
    assert "### Grid throughput" in (tmp_path / "RESULTS.md").read_text()
    assert "python3 benchmarks/grid_eval.py" in out.stdout and "== exit 0" in out.stdout
    bad = subprocess.run(["bash", str(runner), "no_such_benchmark"], cwd=ROOT, capture_output=True, text=True,
                         env=env)
    assert bad.returncode == 2 and "no benchmarks/no_such_benchmark.py" in bad.stderr


@pytest.mark.slow
def test_fused_layer_kernel_is_the_padded_reference_layer(tmp_path):
    """The Pallas layer (in Pallas' interpreter on the CPU) gives XLA's Dense -> LayerNorm -> GELU on the
    valid rows and columns and zeros in the padding, and its gradients; shapes that do not fit its blocks
    are refused."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    sys.path.insert(0, str(BENCH))
    try:
        import fused_layer as fl
    finally:
        sys.path.remove(str(BENCH))
    inputs = fl.layer_inputs(jax.random.key(0), 2, 20, 24, dtype=jnp.float32)
    padded = fl.pad_inputs(inputs, 24, 32)
    want = np.asarray(fl.reference_layer(*inputs))
    got = np.asarray(fl.fused_layer(*padded, n_valid=24, block_rows=8, block_k=8, interpret=True))
    assert got.shape == (2, 24, 32) and np.all(got[:, :, 24:] == 0)
    np.testing.assert_allclose(got[:, :20, :24], want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(fl.reference_layer(*padded, n_valid=24))[:, :20, :24], want, atol=1e-5)
    assert np.abs(want).max() > 0.1  # not a layer of zeros
    # The backward kernels give the reference layer's cotangents of all five inputs.
    fused = lambda *a: fl.fused_layer(*a, n_valid=24, block_rows=8, block_k=8, interpret=True)  # noqa: E731
    reference = lambda *a: fl.reference_layer(*a, n_valid=24)  # noqa: E731
    dy = jax.random.normal(jax.random.key(5), (2, 24, 32))
    for got_d, want_d in zip(jax.vjp(fused, *padded)[1](dy), jax.vjp(reference, *padded)[1](dy)):
        assert got_d.shape == want_d.shape and float(jnp.abs(want_d).max()) > 1.0
        np.testing.assert_allclose(got_d, want_d, rtol=1e-5, atol=1e-5 * float(jnp.abs(want_d).max()))
    with pytest.raises(ValueError, match="fused_layer: x"):
        fl.fused_layer(*fl.pad_inputs(inputs, 24, 24), n_valid=24, block_rows=8, block_k=8, interpret=True)
    row = _run("fused_layer.py", "--seeds", "2", "--rows", "20", "--width", "24", "--layers", "2", "--blocks",
               "8x8,16x8", "--repeats", "1")[0]
    assert row["interpreted"] and row["padded_width"] == 32 and row["padded_rows"] == 32
    assert row["pallas_max_error"] < 1e-2 and row["pallas_best"] in ("pallas_8x8", "pallas_16x8")
    assert row["pallas_8x8_us_per_layer"] > 0 and row["pallas_16x8_train_us_per_layer"] > 0
    assert row["pallas_us_per_layer"] == min(row["pallas_8x8_us_per_layer"], row["pallas_16x8_us_per_layer"])
    assert row["xla_us_per_layer"] > 0 and not any(key.endswith("_failure") for key in row)


@pytest.mark.slow
def test_whole_call_times_mamp_train_processes_and_their_phases(tmp_path):
    rows = _run("whole_call.py", "--preset", "tiny", "--seeds", "2,1", "--iterations", "20", "--keep", str(tmp_path),
                "--set", "grid=6", "grid_steps=10", "select_every=0")
    assert [r["seeds"] for r in rows] == [1, 2]  # one seed first: the others are compared with it
    for r in rows:
        assert r["iterations"] == 20 and r["overrides"] == ["grid=6", "grid_steps=10", "select_every=0"]
        assert min(r["train_seconds"], r["eval_seconds"], r["write_seconds"], r["other_seconds"]) > 0
        assert r["job_seconds"] < r["wall_seconds"]  # the process's start-up is outside mamp's own clock
        assert 0 < r["first_chunk_seconds"] <= r["train_seconds"] and 0 < r["latent_check_seconds"] < r["other_seconds"]
        assert r["models_per_hour"] == pytest.approx(r["seeds"] * 3600 / r["wall_seconds"], rel=1e-3)
    assert rows[0]["cost_vs_one_seed"] == 1.0
    assert rows[1]["cost_vs_one_seed"] == pytest.approx(rows[1]["wall_seconds"] / rows[0]["wall_seconds"], abs=0.01)
    kept = json.loads((tmp_path / "seeds2" / "metrics.json").read_text())
    assert kept["run"]["seeds"] == [0, 1] and (tmp_path / "seeds2" / "plots" / "losses.png").is_file()
    assert kept["run"]["compilation_cache"] is None  # each call compiled afresh (--compile-cache off)
    with pytest.raises(subprocess.CalledProcessError):  # no one-seed call to compare with
        _run("whole_call.py", "--seeds", "2,4")


@pytest.mark.slow  # a benchmark script, 28 s of training
def test_time_to_accuracy_trains_each_dataset_and_reports_time_and_accuracy():
    (row,) = _run("time_to_accuracy.py", "--preset", "tiny", "--method", "multi_condor",
                  "--data", "synthetic:two_goals?n_points=60,synthetic:two_goals?n_points=60&seed=1", "--grid", "5",
                  "--steps", "20", "--threshold", "50", "--set", "iterations=20", "chunk=20")
    assert row["datasets"] == 2 and [r["data"] for r in row["rows"]] == [
        "synthetic:two_goals?n_points=60", "synthetic:two_goals?n_points=60&seed=1"]
    assert row["rows"][1]["train_seconds"] < row["rows"][0]["train_seconds"]  # same shapes: compiled once
    assert all(r["train_seconds"] > 0 and r["eval_seconds"] > 0 and r["rmse"] > 0 for r in row["rows"])
    assert row["mean_rmse"] == pytest.approx(sum(r["rmse"] for r in row["rows"]) / 2)
    assert row["spurious_free"] == sum(r["spurious_pct"] == 0.0 for r in row["rows"])
    assert row["max_train_seconds"] == max(r["train_seconds"] for r in row["rows"])


@pytest.mark.slow
def test_time_to_accuracy_fresh_compiles_every_dataset_in_its_own_process():
    args = ("--preset", "tiny", "--method", "multi_condor", "--grid", "5", "--steps", "20", "--threshold", "50",
            "--data", "synthetic:two_goals?n_points=60,synthetic:two_goals?n_points=60&seed=1",
            "--set", "iterations=20", "chunk=20")
    (shared,) = _run("time_to_accuracy.py", *args)
    (fresh,) = _run("time_to_accuracy.py", *args, "--fresh")
    # Each child compiles: the second dataset takes about as long as the first, not a fraction of it.
    assert fresh["rows"][1]["train_seconds"] > 2 * shared["rows"][1]["train_seconds"]
    assert [r["rmse"] for r in fresh["rows"]] == pytest.approx([r["rmse"] for r in shared["rows"]], rel=1e-5)


def test_cpu_rows_record_only_the_xla_flags_a_cpu_reads(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    import _common

    flags = "--xla_gpu_graph_enable_concurrent_region=true --xla_cpu_use_fusion_emitters=false"
    assert _common.backend_xla_flags(flags, "cpu") == "--xla_cpu_use_fusion_emitters=false"
    assert _common.backend_xla_flags(flags, "gpu") == flags
