"""Where a training step's time goes: a kernel profile of S vmapped models of one preset.

Usage: ``python benchmarks/profile_step.py [--method condor] [--size condor] [--seeds 64] [--chunk 10]
[--top 25] [--trace DIR] [--graphs] [--set KEY=VALUE ...]``.

Compiles one ``--chunk``-iteration call of the training program that ``seed_scaling.py`` times, runs it
once, then profiles one more run with ``jax.profiler`` (Python tracer off; CUDA graphs off through
``XLA_FLAGS``; ``--graphs`` keeps them, through ``--xla_enable_command_buffers_during_profiling``, for
the gaps between kernels as the timed runs have them). Prints one JSON row: wall
milliseconds per iteration (unprofiled, and under the profiler), kernels per iteration, the time by kind
(matmul, concatenate, reduction, elementwise, copy, other) and the ``--top`` kernels by time, each per
iteration, the timeline (``busy_ms_per_iteration``: the time some kernel runs, the union over streams;
``span_ms_per_iteration``: first kernel start to last kernel end; the idle gaps between busy stretches by
length, and the kernel pairs the longer gaps sit between), the CUDA calls the host makes per iteration
(``host_calls_per_iteration``), and what the compiled loop body holds (``hlo_loop_body``: fusions by
kind, custom calls).
The trace (``perfetto_trace.json.gz``) stays in ``--trace`` for ui.perfetto.dev, beside the compiled
program's text (``optimized_hlo.txt``: what each kernel's fusion computes, with its shapes). On a CPU the "kernels"
are XLA's thunks, run on several threads, so their sum can exceed the wall time. Appended to
``results.jsonl`` only (a diagnostic, no RESULTS.md table).
"""

from __future__ import annotations

import os
import sys

from mamp_jax.xla_options import add_xla_flags

# Before JAX starts. XLA turns CUDA graphs off while a profiler runs unless told otherwise; without graphs
# every kernel is launched from the host, so the gaps between kernels are not those of a timed run.
add_xla_flags(["--xla_enable_command_buffers_during_profiling=true"] if "--graphs" in sys.argv
              else ["--xla_gpu_enable_command_buffer="])

import argparse  # noqa: E402
import collections  # noqa: E402
import glob  # noqa: E402
import gzip  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from _common import benchmark_dataset, report  # noqa: E402
from train_sweep import DEFAULT_DATA, GOAL_SETS  # noqa: E402

from mamp_jax.config import parse_overrides, preset  # noqa: E402
from mamp_jax.training import (  # noqa: E402
    chunk_program,
    make_trainer,
    seed_keys,
    uses_deferred_grads,
    uses_lean_norm_gelu,
)

# First match wins: a GEMM fused with its epilogue is a matmul (so is the CPU's YNNPACK fusion, a dot with
# the elementwise work around it), a concatenation feeding a reduction is counted as the concatenation (the
# copy is what costs).
KINDS = (("matmul", ("gemm", "dot", "xmma", "cutlass", "cublas", "matmul", "ynn_fusion")),
         ("concatenate", ("concatenate",)),
         ("reduction", ("reduce",)),
         ("copy", ("memcpy", "memset", "copy", "dynamic_update_slice", "dynamic_slice")),
         ("elementwise", ("fusion", "loop_", "add", "multiply", "tanh", "exp")))


def kind_of(name: str) -> str:
    lower = name.lower()
    return next((kind for kind, words in KINDS if any(w in lower for w in words)), "other")


def _leaves(events: list[dict]) -> list[dict]:
    """The events that enclose no other of ``events`` on their thread: a CPU trace nests a ``while``
    loop's body thunks inside the loop's own event, which would count the body twice."""
    leaves = []
    by_thread = collections.defaultdict(list)
    for e in events:
        by_thread[(e["pid"], e.get("tid"))].append(e)
    for thread in by_thread.values():
        thread.sort(key=lambda e: (e["ts"], -e["dur"]))
        open_events = []  # [event, has_child] of the enclosing events, innermost last
        for e in thread:
            while open_events and e["ts"] >= open_events[-1][0]["ts"] + open_events[-1][0]["dur"]:
                done, has_child = open_events.pop()
                if not has_child:
                    leaves.append(done)
            if open_events:
                open_events[-1][1] = True
            open_events.append([e, False])
        leaves += [e for e, has_child in open_events if not has_child]
    return leaves


# Upper bounds (microseconds) of the idle-gap classes that ``timeline`` counts; the last class is open.
GAP_BOUNDS_US = (2, 5, 20, 100)


def timeline(kernels: list[dict], iterations: int, top: int = 8) -> dict:
    """When the GPU (or, on a CPU, some thread) is busy: the union of the kernels' intervals over all
    streams, the span from the first start to the last end, and the idle gaps between busy stretches,
    counted and summed by length class (``GAP_BOUNDS_US``), each per iteration. ``gaps_between``: the
    ``top`` kernel pairs (the last to end before a gap of at least ``GAP_BOUNDS_US[1]`` us, the first after
    it) with the most gap time, which tells what the idle time sits between."""
    stretches = []  # [start, end, name of the first kernel, name of the kernel that ends last], in start order
    for e in sorted(kernels, key=lambda e: e["ts"]):
        end = e["ts"] + e["dur"]
        if stretches and e["ts"] <= stretches[-1][1]:
            if end > stretches[-1][1]:
                stretches[-1][1], stretches[-1][3] = end, e["name"]
        else:
            stretches.append([e["ts"], end, e["name"], e["name"]])
    busy = sum(s[1] - s[0] for s in stretches)
    names = [f"<{bound}us" for bound in GAP_BOUNDS_US] + [f">={GAP_BOUNDS_US[-1]}us"]
    counts, sums = dict.fromkeys(names, 0), dict.fromkeys(names, 0.0)
    between = collections.defaultdict(lambda: [0, 0.0])
    for a, b in zip(stretches, stretches[1:]):
        gap = b[0] - a[1]
        name = next((n for n, bound in zip(names, GAP_BOUNDS_US) if gap < bound), names[-1])
        counts[name] += 1
        sums[name] += gap
        if gap >= GAP_BOUNDS_US[1]:
            pair = between[(a[3][:80], b[2][:80])]
            pair[0] += 1
            pair[1] += gap
    return {
        "busy_ms_per_iteration": round(busy / iterations / 1e3, 4),
        "span_ms_per_iteration": round((stretches[-1][1] - stretches[0][0]) / iterations / 1e3, 4),
        # distinct timelines; with --graphs the trace spreads a graph's kernels over many of them
        "streams": len({(e["pid"], e.get("tid")) for e in kernels}),
        "gaps_per_iteration": {n: round(c / iterations, 1) for n, c in counts.items()},
        "gap_ms_per_iteration": {n: round(t / iterations / 1e3, 4) for n, t in sums.items()},
        "gaps_between": [{"after": a, "before": b, "per_iteration": round(n / iterations, 2),
                          "ms_per_iteration": round(t / iterations / 1e3, 4)}
                         for (a, b), (n, t) in sorted(between.items(), key=lambda kv: -kv[1][1])[:top]],
    }


def host_calls(events: list[dict], device_pids, iterations: int, top: int = 10) -> dict:
    """The CUDA driver / runtime calls on the host (events named ``cu...`` outside the GPU timelines) per
    iteration, the ``top`` most frequent: e.g. how many graph launches (``cuGraphLaunch``) an iteration takes."""
    device_pids = set(device_pids)
    calls = collections.Counter(e["name"] for e in events
                                if e["pid"] not in device_pids and e["name"].startswith("cu"))
    return {name: round(n / iterations, 1) for name, n in calls.most_common(top)}


def summarize(events: list[dict], iterations: int, top: int, device_pids=()) -> dict:
    """Per-iteration figures of the profiled program: the HLO module with the most kernel time.

    ``events``: the trace's complete events (``ph == "X"``); kernels are those naming an ``hlo_module``;
    on the processes ``device_pids`` (the trace's GPU timelines) every one counts, elsewhere the leaves.
    Where none does (kernels launched inside a CUDA graph may carry no annotation), the events of the
    processes ``device_pids`` (the trace's GPU timelines) count as one module, ``"(unannotated)"``.
    """
    by_module = collections.defaultdict(list)
    for e in events:
        if e.get("args", {}).get("hlo_module") and not e["name"].startswith("end: "):
            by_module[e["args"]["hlo_module"]].append(e)
    device_pids = set(device_pids)
    if not by_module and device_pids:
        by_module["(unannotated)"] = [e for e in events if e["pid"] in device_pids]
    if not any(by_module.values()):
        raise RuntimeError("the trace has no kernel events (no event names an hlo_module)")
    # GPU kernels never nest, but a CUDA graph's trace puts kernels that overlap on one timeline: only the
    # CPU's events are reduced to their leaves (on a graph's trace the leaves alone would drop about a third
    # of the kernel time and show it as idle gaps).
    by_module = {module: [e for e in kernels if e["pid"] in device_pids]
                 + _leaves([e for e in kernels if e["pid"] not in device_pids])
                 for module, kernels in by_module.items()}
    module, kernels = max(by_module.items(), key=lambda kv: sum(e["dur"] for e in kv[1]))
    per_name = collections.defaultdict(lambda: [0.0, 0])
    for e in kernels:
        per_name[e["name"]][0] += e["dur"]
        per_name[e["name"]][1] += 1
    per_kind = collections.Counter()
    for name, (us, _) in per_name.items():
        per_kind[kind_of(name)] += us
    total_us = sum(us for us, _ in per_name.values())
    rows = sorted(per_name.items(), key=lambda kv: -kv[1][0])[:top]
    return {
        "module": module,
        "kernel_ms_per_iteration": round(total_us / iterations / 1e3, 4),
        "kernels_per_iteration": round(len(kernels) / iterations, 1),
        "ms_per_iteration_by_kind": {k: round(us / iterations / 1e3, 4) for k, us in per_kind.most_common()},
        "top_kernels": [{"name": name[:120], "kind": kind_of(name), "ms_per_iteration": round(us / iterations / 1e3, 4),
                         "per_iteration": round(n / iterations, 2), "mean_us": round(us / n, 2)}
                        for name, (us, n) in rows],
        **timeline(kernels, iterations),
    }


def hlo_census(hlo_text: str) -> dict:
    """What the compiled training loop launches per iteration, read from its optimized HLO text: the ops
    of the largest ``while`` body (the scan over iterations), fusions by kind (``kLoop`` elementwise,
    ``kInput`` reductions, ``kCustom`` with its backend kind, e.g. Triton GEMMs) and custom calls by target
    (e.g. cuBLAS)."""
    bodies = {}
    for match in re.finditer(r"^(?:ENTRY )?%(\S+) .*?\{\n(.*?)^\}", hlo_text, re.M | re.S):
        bodies[match.group(1)] = match.group(2)
    loops = re.findall(r"while\(.*?body=%([^,\s]+)", hlo_text)
    if not loops:
        raise ValueError("the optimized HLO has no while loop (is the chunk a lax.scan?)")
    body = max((bodies[name] for name in loops if name in bodies), key=len)
    ops, fusions, calls = collections.Counter(), collections.Counter(), collections.Counter()
    for line in body.splitlines():
        match = re.match(r"\s*(?:ROOT )?%\S+ = .*? ([\w-]+)\(", line)
        if not match:
            continue
        op = match.group(1)
        ops[op] += 1
        if op == "fusion":
            kind = re.search(r"kind=(\w+)", line)
            backend = re.search(r'"kind":"(\w+)"', line)
            fusions[(kind.group(1) if kind else "?") + (f" {backend.group(1)}" if backend else "")] += 1
        elif op == "custom-call":
            target = re.search(r'custom_call_target="([^"]+)"', line)
            calls[target.group(1) if target else "?"] += 1
    return {"ops": dict(ops.most_common()), "fusions": dict(fusions.most_common()),
            "custom_calls": dict(calls.most_common())}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--method", default="condor")
    ap.add_argument("--size", default="condor")
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--data", default=None, help="dataset spec (default: LASA Sshape for condor, two_goals else)")
    ap.add_argument("--trace", default=None, help="folder for the trace (default: a temporary one)")
    ap.add_argument("--graphs", action="store_true",
                    help="profile with CUDA graphs on (read before JAX starts; see the module's docstring)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.seeds < 1 or args.chunk < 1:
        raise SystemExit(f"--seeds {args.seeds} --chunk {args.chunk}: both must be at least 1")

    config = preset(args.size, args.method).replace(select_every=0, **parse_overrides(args.set))
    spec = args.data or DEFAULT_DATA.get(args.method, GOAL_SETS[2])
    data = jax.tree.map(jnp.asarray, benchmark_dataset(config, spec).dataset)
    trainer = make_trainer(config, data.demos.shape[-1], runs=args.seeds)
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(seed_keys(0, args.seeds), data)
    # The program fit and seed_scaling run (with --set run_groups=G, the grouped one).
    run = jax.jit(chunk_program(trainer, args.chunk, groups=config.run_groups)).lower(state, data).compile()
    jax.block_until_ready(run(state, data))  # warm-up: first-run allocations stay out of the trace
    start = time.perf_counter()
    jax.block_until_ready(run(state, data))
    wall = time.perf_counter() - start

    trace_dir = args.trace or tempfile.mkdtemp(prefix="mamp_profile_")
    os.makedirs(trace_dir, exist_ok=True)
    hlo_text = run.as_text()
    with open(os.path.join(trace_dir, "optimized_hlo.txt"), "w") as f:  # fusion names -> ops and shapes
        f.write(hlo_text)
    options = jax.profiler.ProfileOptions()
    options.python_tracer_level = 0
    start = time.perf_counter()
    with jax.profiler.trace(trace_dir, create_perfetto_trace=True, profiler_options=options):
        jax.block_until_ready(run(state, data))
    wall_profiled = time.perf_counter() - start
    paths = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True))
    if not paths:
        raise SystemExit(f"--trace {trace_dir}: the profiler wrote no perfetto_trace.json.gz there")
    path = paths[-1]
    with gzip.open(path) as f:
        trace = json.load(f)
    events = [e for e in trace["traceEvents"] if e.get("ph") == "X" and "dur" in e]
    device_pids = [e["pid"] for e in trace["traceEvents"] if e.get("ph") == "M" and e.get("name") == "process_name"
                   and "gpu" in str(e.get("args", {}).get("name", "")).lower()]
    report("profile_step", {
        "method": args.method, "size": args.size, "data": spec, "seeds": args.seeds, "chunk": args.chunk,
        "matmul_precision": config.matmul_precision,
        "activation_dtype": config.activation_dtype, "deferred_weight_grads": uses_deferred_grads(config, args.seeds),
        "lean_norm_gelu": uses_lean_norm_gelu(config, args.seeds),
        "run_groups": config.run_groups, "overrides": args.set, "graphs": args.graphs,
        "ms_per_iteration": round(wall / args.chunk * 1e3, 4),
        "ms_per_iteration_profiled": round(wall_profiled / args.chunk * 1e3, 4), "trace": path,
        **summarize(events, args.chunk, args.top, device_pids),
        "host_calls_per_iteration": host_calls(events, device_pids, args.chunk),
        "hlo_loop_body": hlo_census(hlo_text)})


if __name__ == "__main__":
    main()
