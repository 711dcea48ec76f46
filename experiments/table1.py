"""The thesis' Table 1: multi-goal methods on 2- and 3-goal datasets, seeds and datasets trained together.

For each number of goals (2 and 3) the four datasets of :data:`DATASETS` are padded to common shapes and
stacked, every dataset is repeated for each seed, and each method trains all ``4 x seeds`` models as
one vmapped program (``stacked_condor``: ``4 x seeds x goals`` single-goal models). Every model is then
evaluated on its own dataset: RMSE, DTWD, FD against the demonstrations, % spurious on a 100 x 100
grid after 500 steps, mean end distance to the nearest goal.

Usage::

    python experiments/table1.py [--preset table] [--seeds 5] [--goals 2,3] [--methods A,B] [--scaling 5,8]
    python experiments/table1.py --from-runs runs/* --out experiments/results/table1_cpu

The second form builds the table from ``mamp train`` run folders instead of training (e.g. seeds trained
one call at a time on a CPU): rows group by number of goals and method, one value per seed of each folder.

Writes ``experiments/results/table1.{md,json}``, the vector fields of every method side by side
(``table1_fields.png``), those of stacked CONDOR, StableNODE and Multi-Condor alone where all three ran
(``table1_fig26.png``, the thesis' Fig. 26) and, with ``--scaling``, the many-goal runs
(``table1_scaling.{md,png}``). ``--merge A.json B.json ... --out X`` joins tables of several calls into
``X.{md,json}`` and their ``*_fields.png`` into ``X_fields.png`` and ``X_fig26.png`` (blank where no part
drew a panel); ``--datasets START:STOP`` runs a slice of each group, so a group can be finished in
another call and merged. ``--seed S --seeds N`` runs seeds ``S .. S+N-1`` (seed ``s`` has the same key in
any call), and ``--merge-seeds A.json B.json ... --out X`` joins calls that ran the same cells over
different seed ranges (e.g. one seed per CPU session) into a table that reads as one call of all seeds.
A merged row keeps each machine's training seconds (``train_seconds_by_device``); where its parts ran on
different machines, its train s cell is marked and a footnote names them.

``--workers N`` trains the table's cells in ``N`` processes at the same time on one machine (one GPU
shared, each process given ``0.9 / N`` of its memory unless ``XLA_PYTHON_CLIENT_MEM_FRACTION`` is set;
``--gpus G``: the workers dealt round-robin over the machine's first ``G`` GPUs, each process seeing only
its own through ``CUDA_VISIBLE_DEVICES`` and given ``0.9 / (workers on that GPU)`` of its memory):
the groups go to different workers, and where there are more workers than groups a group's methods are
dealt out among its workers. The parts (``OUT_wK.{json,md}``, logs ``OUT_wK.log``) are merged into ``OUT``,
whose wall time is that of the whole run, from the first worker's start to the merge. Compiles, data
preparation and evaluation on the host then overlap other workers' training; every model is trained as
in a one-process run (same keys, same programs).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mamp_jax import jsonio
from mamp_jax.checkpoint import atomic_write, load_run, save_run
from mamp_jax.config import PRESETS, Config, parse_overrides, preset
from mamp_jax.data import denormalize
from mamp_jax.data.preprocess import stack_datasets
from mamp_jax.device import device_description
from mamp_jax.evaluate import evaluate
from mamp_jax.methods import build_model
from mamp_jax.model import goals_data_units
from mamp_jax.plot import field_panel, save_figure
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import first_run
from mamp_jax.run_plots import field_on_grid
from mamp_jax.training import fit_method, seed_keys

RESULTS = Path(__file__).with_name("results")
LAIR = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "lair"

# The table's groups: number of goals and datasets. "2" and "3" are the thesis' halves: demonstrations
# whose starts lie next to another goal's paths but whose paths never cross another goal's (the integral
# curves of a first-order field never meet, so where two goals' demonstrations cross a policy can follow
# one of them at most; mamp_jax.data.crossings counts such pairs, tests/data/test_crossings.py checks these
# groups). The "-cross" groups keep the mixes of earlier runs, whose shapes are drawn over one another
# (at spacing 0.6, 49 of 49 Sshape/Angle demo pairs cross, 49 of 147 Angle/Sshape/CShape, 96 of 196
# mountain/G_angle and 1 of 245 LShape/mountain/JShape; at 0.8 and 0.7 the last two have none): there a
# model can send one shape's demonstrations to another goal and still score 0 % spurious. The "-loops"
# groups are the stress case of demonstrations that loop (self-intersecting paths, which a first-order
# field can only follow by breaking its own stability: single-goal CONDOR also ends 9 % of the grid in
# limit cycles on the first goal of `cyclic`).
DATASETS = {
    "2": (2, ["synthetic:two_goals", "synthetic:close_goals", "mix:lasa:JShape+lasa:Sshape",
              "mix:files:{lair}/mountain+files:{lair}/G_angle#spacing=0.8"]),
    "3": (3, ["synthetic:three_goals", "synthetic:overlapping_starts", "mix:lasa:JShape+lasa:Sshape+lasa:Khamesh",
              "mix:lasa:LShape+files:{lair}/mountain+lasa:JShape#spacing=0.7"]),
    "2-cross": (2, ["mix:lasa:Sshape+lasa:Angle", "mix:files:{lair}/mountain+files:{lair}/G_angle"]),
    "3-cross": (3, ["mix:lasa:Angle+lasa:Sshape+lasa:CShape", "mix:lasa:LShape+files:{lair}/mountain+lasa:JShape"]),
    "2-loops": (2, ["synthetic:cyclic",
                    "mix:files:{lair}/two+files:{lair}/Lag"]),
    "3-loops": (3, ["mix:files:{lair}/e+files:{lair}/mountain+files:{lair}/phi"]),
}
SCALING = {5: "synthetic:five_goals", 8: "synthetic:eight_goals"}
METHODS = ["stacked_condor", "stable_node", "multi_condor_bc", "multi_condor_stability_tf", "multi_condor_no_tf",
           "multi_condor"]
# Does the construction itself guarantee convergence to a goal in task space? Every Multi-Condor variant's
# *latent* system is stable by design, but the task-space field inherits that only as far as the
# stability loss succeeded; stacked CONDOR has unstable boundaries between its regions.
BY_CONSTRUCTION = {"stacked_condor": "no", "multi_condor_bc": "no", "multi_condor_stability_tf": "latent only",
                   "multi_condor_no_tf": "latent only", "multi_condor": "latent only", "stable_node": "yes (Lyapunov)"}
# The thesis' Figure 26: the two baselines and Multi-Condor side by side (OUT_fig26.png).
FIGURE26 = ("stacked_condor", "stable_node", "multi_condor")
METRICS = ("rmse", "dtwd", "frechet", "spurious_pct", "spurious_pct_relative", "goal_distance")
RELATIVE_THRESHOLD = 0.01  # of the workspace diagonal, for the scale-free spurious column
# Keys of a group's row that are not methods.
GROUP_INFO = ("datasets", "units")


def data_unit(spec: str) -> str:
    """The unit of a dataset spec's coordinates: px for files (the LAIR drawings), mm for synthetic sets
    and LASA. A mix scales its parts to their mean size (mamp_jax.data.mix): a mix of LASA and LAIR shapes
    is in neither unit ("mixed")."""
    parts = spec.removeprefix("mix:").split("#")[0].split("+")
    units = {"px" if part.startswith("files:") else "mm" for part in parts}
    return units.pop() if len(units) == 1 else "mixed"

# The table's size preset: CONDOR's networks and losses, fewer iterations (every method, dataset and seed
# of the table has to fit the GPU budget), and demonstrations of at most about 250 points: the grid's 500
# Euler steps must cover a demonstration's duration. LASA shapes have 1000 points, so at their recorded
# speed a start at the far side of a two-shape workspace is still on its way after 500 steps: on a GPU
# (5000 iterations) multi_condor left 44-76 % of the grid "spurious" on the LASA/LAIR mixes and
# even one CONDOR per goal (stacked) 10-61 %; on the CPU (quick, Sshape+Angle) the same model had 40 %
# at 500 steps, 1 % at 1000 and 0 % at 3000. Subsampled in time (one stride per dataset: LASA every 4th
# point, LAIR every 2nd), 500 steps are twice a demonstration's length.
PRESETS.setdefault("table", PRESETS["condor"].replace(iterations=10_000, select_every=1000, max_points=250))


def dataset_slice(text: str) -> slice:
    """``--datasets``: ``"N"`` (the first N) or ``"START:STOP"`` (either end may be left out)."""
    try:
        if ":" not in text:
            return slice(int(text))
        start, stop = text.split(":")
        return slice(int(start) if start else None, int(stop) if stop else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or START:STOP, got {text!r}") from None


def group_runs(specs: list[str], config: Config, n_seeds: int, lair: Path):
    """Prepared datasets of ``specs``, stacked and repeated per seed: ``(n_specs * n_seeds, ...)``."""
    prepared = [prepare_spec(s.format(lair=lair), config) for s in specs]
    stacked = stack_datasets([p.dataset for p in prepared])
    runs = jax.tree.map(lambda a: np.repeat(np.asarray(a), n_seeds, axis=0), stacked)
    return prepared, runs


def run_method(method: str, n_goals: int, runs, n_seeds: int, args, overrides: dict):
    config = preset(args.preset, method).replace(n_goals=n_goals, grid=args.grid, grid_steps=args.grid_steps,
                                                 threshold=args.threshold, **overrides)
    if args.iterations:
        config = config.replace(iterations=args.iterations)
    n_runs = runs.demos.shape[0]
    keys = jnp.tile(seed_keys(args.seed, n_seeds), (n_runs // n_seeds,))
    result = fit_method(config, runs, keys, data_axis=0, desc=f"{method} x{n_runs} ({n_goals} goals)")
    model = build_model(config, 2)
    demos = denormalize(runs.demos, runs.x_min[:, None, None], runs.x_max[:, None, None])
    start = time.perf_counter()
    ev = jax.block_until_ready(evaluate(model, result.params, demos, runs.lengths, grid=config.grid,
                                        grid_steps=config.grid_steps, threshold=config.threshold,
                                        grid_batch=config.grid_batch, run_axes=1, demos_batched=True))
    real = np.asarray(runs.lengths) > 0  # padding demos are left out of the means
    mean_real = lambda v: np.sum(np.where(real, np.asarray(v), 0.0), axis=1) / real.sum(axis=1)
    # A scale-free second threshold: the datasets mix mm (synthetic, LASA) and pixels (LAIR), so a fixed
    # number of data units is 10x stricter, relative to the workspace, on a LAIR set than on a LASA one.
    diagonal = np.linalg.norm(np.asarray(runs.x_max) - np.asarray(runs.x_min), axis=-1)
    relative = ~(np.asarray(ev.grid.goal_distance) <= RELATIVE_THRESHOLD * diagonal[:, None])  # NaN: spurious
    # Scale-free imitation errors too (% of the diagonal): a mean over mm and px sets in one column means
    # little, and the LAIR drawings have no physical scale to convert their pixels to mm with.
    per_run = {"rmse": mean_real(ev.rmse), "dtwd": mean_real(ev.dtw), "frechet": mean_real(ev.frechet),
               "rmse_relative": 100.0 * mean_real(ev.rmse) / diagonal,
               "frechet_relative": 100.0 * mean_real(ev.frechet) / diagonal,
               "spurious_pct": np.asarray(ev.grid.spurious_pct),
               "spurious_pct_relative": 100.0 * relative.mean(axis=1),
               "spurious_moving_pct": np.asarray(ev.grid.still_moving_pct),
               "spurious_edge_pct": np.asarray(ev.grid.at_edge_pct),
               "own_goal_pct": 100.0 * mean_real(ev.reached_own_goal),
               "held_own_goal_pct": 100.0 * mean_real(ev.held_own_goal),
               "min_basin_pct": np.asarray(ev.grid.basin_pct(n_goals)).min(axis=-1),
               "goal_distance": np.asarray(ev.grid.mean_goal_distance)}
    return config, model, result, ev, per_run, time.perf_counter() - start


def pooled(per_run: dict) -> dict:
    """Mean and std of each metric over all runs (seeds and datasets), and how many runs left starts off a goal."""
    row = {k: {"mean": float(np.mean(v)), "std": float(np.std(v))} for k, v in per_run.items()}
    row["runs_with_spurious"] = int(np.sum(np.asarray(per_run["spurious_pct"]) > 0))
    return row


def summarize(per_run: dict, n_seeds: int, names: list[str]) -> dict:
    row = pooled(per_run)
    row["per_dataset"] = {name: {k: [float(x) for x in v[i * n_seeds:(i + 1) * n_seeds]] for k, v in per_run.items()}
                          for i, name in enumerate(names)}
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="table")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--goals", default="2,3", help=f"groups of the table, comma-separated: {', '.join(DATASETS)}")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--datasets", type=dataset_slice, default=dataset_slice("4"),
                    help="N: the first N datasets of each group; START:STOP: that slice of them (0-based, e.g. "
                         "3: for the fourth on), to finish a group in another call and --merge the parts")
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--grid-steps", type=int, default=500)
    ap.add_argument("--threshold", type=float, default=5.0,
                    help="spurious threshold, data units (default 5, the thesis' epsilon of 5 px for Table 1)")
    ap.add_argument("--scaling", default="", help="also run multi_condor with these goal counts, e.g. 5,8")
    ap.add_argument("--lair", default=str(LAIR), help="folder of the LAIR demonstrations")
    ap.add_argument("--out", default=str(RESULTS / "table1"), help="output path without extension")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="combine tables written by earlier runs (e.g. one per device call) into --out")
    ap.add_argument("--merge-seeds", nargs="+", default=None, metavar="JSON",
                    help="join tables of the same cells run with different --seed ranges into --out")
    ap.add_argument("--save-params", action="store_true",
                    help="also keep every cell's trained models: OUT_params/GROUP_METHOD/ (a 'mamp train' run "
                         "folder whose params have a leading run axis, dataset-major: run r is dataset "
                         "r // seeds with seed SEED + r % seeds)")
    ap.add_argument("--workers", type=int, default=1,
                    help="train the cells in this many processes at once on this machine (see above)")
    ap.add_argument("--gpus", type=int, default=1,
                    help="with --workers: deal the workers over this many GPUs of the machine (see above)")
    ap.add_argument("--from-runs", nargs="+", default=None, metavar="RUN_DIR",
                    help="build the table from 'mamp train' run folders (one value per seed) into --out")
    args = ap.parse_args(argv)
    if args.from_runs:
        table = table_from_runs(args.from_runs)
        out = Path(args.out)
        jsonio.write(out.with_suffix(".json"), table, indent=2)
        atomic_write(out.with_suffix(".md"), markdown(table))
        print(markdown(table))
        return
    if args.merge_seeds:
        parts = [Path(p) for p in args.merge_seeds]
        tables = [json.loads(p.read_text()) for p in parts]
        merged = merge_seed_parts(tables)
        out = Path(args.out)
        # The fields figure draws each dataset's first seed: the lowest seed's part has it.
        lowest = min(zip(tables, parts), key=lambda tp: tp[0]["summary"].get("seed", 0))[1]
        figure = lowest.with_name(f"{lowest.stem}_fields.png")
        if figure.is_file():
            atomic_write(out.with_name(f"{out.name}_fields.png"), figure.read_bytes())
        write_figure26([lowest], merged, out)
        jsonio.write(out.with_suffix(".json"), merged, indent=2)
        atomic_write(out.with_suffix(".md"), markdown(merged))
        print(markdown(merged))
        return
    if args.merge:
        parts = [Path(p) for p in args.merge]
        merged = merge_tables([json.loads(p.read_text()) for p in parts])
        out = Path(args.out)
        # The figure first: a part figure that does not fit its table stops the merge before any file is written.
        merge_fields(parts, merged, out.with_name(f"{out.name}_fields.png"))
        write_figure26(parts, merged, out)
        jsonio.write(out.with_suffix(".json"), merged, indent=2)
        atomic_write(out.with_suffix(".md"), markdown(merged))
        print(markdown(merged))
        return
    # A run stopped by SIGTERM (e.g. `timeout`) still writes the table and figure of what it finished.
    signal.signal(signal.SIGTERM, _stop)
    overrides = parse_overrides(args.set)
    methods = [m for m in args.methods.split(",") if m]
    if args.gpus != 1 and args.workers == 1:
        raise SystemExit(f"--gpus {args.gpus}: deals out worker processes; add --workers N (N >= {args.gpus})")
    if args.workers != 1:
        return run_workers(args, methods)
    out = Path(args.out)
    table: dict = {"summary": {"device": device_description(), "preset": args.preset, "seeds": args.seeds,
                               "seed": args.seed,
                               "iterations": args.iterations, "grid": args.grid, "grid_steps": args.grid_steps,
                               "threshold": args.threshold, "relative_threshold": RELATIVE_THRESHOLD,
                               "max_points": preset(args.preset).replace(**overrides).max_points,
                               "overrides": args.set, "date": time.strftime("%Y-%m-%d")}, "rows": {}}
    fields = {}
    started = time.perf_counter()
    try:
        run_groups(args, overrides, methods, out, table, fields)
    except Stopped:
        print("stopped: writing the finished part of the table", flush=True)
        table["summary"]["stopped_early"] = True
    # Everything from data preparation to the last evaluation (compiles included), before the files.
    table["summary"]["wall_seconds"] = round(time.perf_counter() - started, 1)
    jsonio.write(out.with_suffix(".json"), table, indent=2)
    atomic_write(out.with_suffix(".md"), markdown(table))
    figure_fields(out.with_name(out.name + "_fields.png"), fields, args.seeds)
    write_figure26([out.with_suffix(".json")], table, out)
    print(markdown(table))


class Stopped(Exception):
    pass


def table_groups(text: str) -> list[str]:
    """The groups named by ``--goals`` (comma-separated keys of :data:`DATASETS`)."""
    groups = [g for g in text.split(",") if g]
    unknown = [g for g in groups if g not in DATASETS]
    if unknown:
        raise SystemExit(f"--goals: unknown group {unknown[0]!r} (valid: {', '.join(DATASETS)})")
    return groups


def worker_jobs(groups: list[str], methods: list[str], n_workers: int) -> list[tuple[list[str], list[str]]]:
    """``(groups, methods)`` of each worker: groups dealt out over the workers; where there are more workers
    than groups, each group's methods dealt out over its share of them (none left without a cell)."""
    if n_workers < 1:
        raise SystemExit(f"--workers {n_workers}: must be >= 1")
    if n_workers <= len(groups):
        return [(groups[w::n_workers], methods) for w in range(n_workers)]
    jobs = []
    for i, group in enumerate(groups):
        share = min(len(methods), n_workers // len(groups) + (i < n_workers % len(groups)))
        jobs += [([group], methods[k::share]) for k in range(share)]
    return jobs


def _worker_argv(args, groups: list[str], methods: list[str], out: Path) -> list[str]:
    """The command line of one worker: this call's protocol, its cells, its own output path."""
    d = args.datasets
    argv = ["--preset", args.preset, "--seeds", str(args.seeds), "--seed", str(args.seed),
            "--goals", ",".join(groups), "--methods", ",".join(methods),
            "--datasets", f"{'' if d.start is None else d.start}:{'' if d.stop is None else d.stop}",
            "--grid", str(args.grid), "--grid-steps", str(args.grid_steps), "--threshold", repr(args.threshold),
            "--lair", str(args.lair), "--out", str(out)]
    if args.iterations:
        argv += ["--iterations", str(args.iterations)]
    if args.save_params:
        argv.append("--save-params")
    return argv + (["--set", *args.set] if args.set else [])


def _last_progress(log: Path) -> str:
    """The last line (or progress-bar state) a worker wrote to ``log``."""
    try:
        text = log.read_text(errors="replace")
    except FileNotFoundError:
        return "starting"
    states = [t.strip() for t in text.replace("\r", "\n").split("\n") if t.strip()]
    return states[-1][-120:] if states else "starting"


def worker_envs(environ: dict, n_workers: int, n_gpus: int = 1) -> list[dict]:
    """Each worker's environment: on one GPU (``n_gpus=1``) all share it, each given ``0.9 / n_workers`` of its
    memory; on several, worker ``w`` sees only GPU ``w % n_gpus`` (``CUDA_VISIBLE_DEVICES``) and gets ``0.9 /``
    the number of workers on that GPU. A memory fraction or device list the caller set is kept (with a
    device list, its ``n_gpus`` first entries are dealt out)."""
    if n_gpus < 1:
        raise SystemExit(f"--gpus {n_gpus}: must be >= 1")
    if n_gpus > 1 and n_workers < n_gpus:
        raise SystemExit(f"--gpus {n_gpus} with {n_workers} worker(s): some GPUs would idle; use --workers >= "
                         f"{n_gpus}")
    visible = environ.get("CUDA_VISIBLE_DEVICES")
    devices = visible.split(",") if visible else [str(g) for g in range(n_gpus)]
    if len(devices) < n_gpus:
        raise SystemExit(f"--gpus {n_gpus}: CUDA_VISIBLE_DEVICES={visible} names only {len(devices)}")
    envs = []
    for w in range(n_workers):
        env = dict(environ)
        sharing = len(range(w % n_gpus, n_workers, n_gpus))  # the workers on this worker's GPU
        env.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{0.9 / sharing:.2f}")  # all of them fit on it
        if n_gpus > 1:
            env["CUDA_VISIBLE_DEVICES"] = devices[w % n_gpus]
        envs.append(env)
    return envs


def run_workers(args, methods: list[str]):
    """Runs the table's cells in ``args.workers`` processes at once, then merges their parts into ``--out``."""
    if args.scaling:
        raise SystemExit("--scaling runs in one process: leave out --workers, or run --scaling in a call of its own")
    jobs = worker_jobs(table_groups(args.goals), methods, args.workers)
    out = Path(args.out)
    envs = worker_envs(dict(os.environ), len(jobs), args.gpus)
    started = time.perf_counter()
    procs, parts = [], []
    for w, (job_groups, job_methods) in enumerate(jobs):
        part = out.with_name(f"{out.name}_w{w}")
        log = part.with_suffix(".log")
        with open(log, "w") as f:
            procs.append(subprocess.Popen([sys.executable, str(Path(__file__).resolve()),
                                           *_worker_argv(args, job_groups, job_methods, part)],
                                          stdout=f, stderr=subprocess.STDOUT, env=envs[w]))
        parts.append(part)
        gpu = f", GPU {envs[w]['CUDA_VISIBLE_DEVICES']}" if args.gpus > 1 else ""
        print(f"worker {w}: groups {','.join(job_groups)}, methods {','.join(job_methods)}{gpu} (log {log})",
              flush=True)
    stopped, beat = False, 0.0
    try:
        while any(p.poll() is None for p in procs):
            time.sleep(1.0)
            if time.perf_counter() - started >= beat:  # a heartbeat with every worker's progress
                beat += 30.0
                for w, part in enumerate(parts):
                    state = "done" if procs[w].poll() is not None else _last_progress(part.with_suffix(".log"))
                    print(f"[{time.perf_counter() - started:6.0f} s] worker {w}: {state}", flush=True)
    except Stopped:  # forward the stop: every worker writes the part it finished
        stopped = True
        print("stopped: the workers write their finished parts", flush=True)
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait()
    failed = [w for w, p in enumerate(procs) if p.returncode != 0 and not stopped]
    if failed:
        raise SystemExit("--workers: worker " + ", ".join(str(w) for w in failed) + " failed; see "
                         + ", ".join(str(parts[w].with_suffix(".log")) for w in failed))
    present = [p for p in parts if p.with_suffix(".json").is_file()]
    tables = [json.loads(p.with_suffix(".json").read_text()) for p in present]
    merged = merge_tables(tables)
    # Methods in the order asked for, whichever worker trained them.
    merged["rows"] = {g: {**{k: r[k] for k in GROUP_INFO if k in r}, **{m: r[m] for m in methods if m in r}}
                      for g, r in merged["rows"].items()}
    summary = merged["summary"]
    summary.pop("parts", None)
    summary.update(wall_seconds=round(time.perf_counter() - started, 1), workers=len(jobs), gpus=args.gpus,
                   worker_wall_seconds=[t["summary"].get("wall_seconds") for t in tables])
    if stopped or any(t["summary"].get("stopped_early") for t in tables):
        summary["stopped_early"] = True
    jsons = [p.with_suffix(".json") for p in present]
    merge_fields(jsons, merged, out.with_name(f"{out.name}_fields.png"))
    write_figure26(jsons, merged, out)
    jsonio.write(out.with_suffix(".json"), merged, indent=2)
    atomic_write(out.with_suffix(".md"), markdown(merged))
    print(markdown(merged))


def _stop(signum, frame):
    raise Stopped


# What the summaries of merged parts must share (one protocol).
PROTOCOL = ("preset", "grid", "grid_steps", "threshold", "overrides", "iterations", "max_points")


def merged_summary(tables: list[dict], keys: tuple[str, ...], flag: str) -> dict:
    """The summary of a table joined from ``tables``: the first's, with every device, the latest date and the
    parts' wall times summed; the parts must agree on ``keys``."""
    first = tables[0]["summary"]
    for t in tables[1:]:
        diff = {k: (first.get(k), t["summary"].get(k)) for k in keys if first.get(k) != t["summary"].get(k)}
        if diff:
            raise SystemExit(f"{flag}: tables differ in {diff}")
    summary = {**first, "device": "; ".join(dict.fromkeys(t["summary"]["device"] for t in tables)),
               "date": max(t["summary"]["date"] for t in tables)}
    summary.pop("stopped_early", None)
    walls = [t["summary"].get("wall_seconds") for t in tables]
    if all(w is not None for w in walls):  # the sweep run in parts: its total is the parts' sum
        summary["wall_seconds"] = round(sum(walls), 1)
        summary["parts"] = len(tables)
    return summary


def merge_tables(tables: list[dict]) -> dict:
    """One table from several partial ones: rows group by group, later tables adding methods or groups.

    The summaries must agree on everything but device, date and early stops (same protocol)."""
    merged = {"summary": merged_summary(tables, ("seeds", *PROTOCOL), "--merge"), "rows": {}}
    for t in tables:
        for group, rows in t["rows"].items():
            target = merged["rows"].setdefault(group, {"datasets": [], **({"units": []} if "units" in rows else {})})
            for i, name in enumerate(rows["datasets"]):  # the group's datasets: the union, in the parts' order
                if name not in target["datasets"]:
                    target["datasets"].append(name)
                    if "units" in target and "units" in rows:
                        target["units"].append(rows["units"][i])
                    else:  # a part of older tables without units: no units for the group
                        target.pop("units", None)
            for method, row in ((m, r) for m, r in rows.items() if m not in GROUP_INFO):
                row = with_device(row, t["summary"]["device"])
                target[method] = join_rows(target[method], row, group, method) if method in target else row
        if "scaling" in t:
            merged.setdefault("scaling", {}).update(t["scaling"])
    for group, rows in merged["rows"].items():  # every row over all of its group's datasets, in their order
        for method in [m for m in rows if m not in GROUP_INFO]:
            missing = [d for d in rows["datasets"] if d not in rows[method]["per_dataset"]]
            if missing:
                raise SystemExit(f"--merge: group {group}: {method} has no runs on {', '.join(missing)} "
                                 "(merge a part with them, e.g. table1.py --datasets START:STOP)")
            rows[method]["per_dataset"] = {d: rows[method]["per_dataset"][d] for d in rows["datasets"]}
    # Every group's methods in one order (that of their first appearance), whichever part brought them.
    order = list(dict.fromkeys(m for rows in merged["rows"].values() for m in rows if m not in GROUP_INFO))
    merged["rows"] = {g: {**{k: r[k] for k in GROUP_INFO if k in r}, **{m: r[m] for m in order if m in r}}
                      for g, r in merged["rows"].items()}
    return merged


def with_device(row: dict, device: str) -> dict:
    """``row`` with its training time attributed to ``device`` (kept when a merge sums parts trained on
    different machines, whose seconds do not compare), unless an earlier merge already attributed it."""
    if "train_seconds" not in row or "train_seconds_by_device" in row:
        return row
    return {**row, "train_seconds_by_device": {device: row["train_seconds"]}}


# What the parts of one method's row must share to be pooled into one.
ROW_PROTOCOL = ("iterations", "by_construction")


def merge_seed_parts(tables: list[dict]) -> dict:
    """One table from calls that ran the same cells with different seeds (``--seed S --seeds N``, e.g. one
    seed per CPU session): each dataset's values in seed order, pooled again, times summed. The parts must
    agree on the protocol, groups, datasets and methods, and their seed ranges must be disjoint and together
    contiguous, so that the result reads as one ``--seed S --seeds N`` call and merges with other parts."""
    tables = sorted(tables, key=lambda t: t["summary"].get("seed", 0))
    ranges = [(t["summary"].get("seed", 0), t["summary"]["seeds"]) for t in tables]
    summary = merged_summary(tables, PROTOCOL, "--merge-seeds")
    for (a, n), (b, _) in zip(ranges, ranges[1:]):
        if b != a + n:
            raise SystemExit(f"--merge-seeds: seeds {a}-{a + n - 1} and {b}-... "
                             + ("overlap" if b < a + n else f"leave {a + n}-{b - 1} out"))
    expected = _layout(tables[0])
    for t, (start, _) in zip(tables[1:], ranges[1:]):
        if _layout(t) != expected:
            raise SystemExit(f"--merge-seeds: the part from seed {start} has groups, methods or datasets "
                             f"{_layout(t)}, the part from seed {ranges[0][0]} {expected}")
    summary.update(seed=ranges[0][0], seeds=sum(n for _, n in ranges),
                   seed_parts=[f"{a}-{a + n - 1}" for a, n in ranges])
    merged = {"summary": summary, "rows": {}}
    for group, rows in tables[0]["rows"].items():
        target = merged["rows"][group] = {k: v for k, v in rows.items() if k in GROUP_INFO}
        for method in (m for m in rows if m not in GROUP_INFO):
            parts = [with_device(t["rows"][group][method], t["summary"]["device"]) for t in tables]
            # Metrics every part has (a part from older code may lack a newer one, e.g. spurious_edge_pct).
            per_dataset = {d: {k: [x for p in parts for x in p["per_dataset"][d][k]]
                               for k in parts[0]["per_dataset"][d] if all(k in p["per_dataset"][d] for p in parts)}
                           for d in rows["datasets"]}
            target[method] = pooled_row(parts, per_dataset, f"--merge-seeds: group {group}: {method}")
    return merged


def _layout(table: dict) -> dict:
    """Each group's methods and datasets in ``table``: what parts over different seeds must share."""
    return {g: [m for m in r if m not in GROUP_INFO] + r["datasets"] for g, r in table["rows"].items()}


def join_rows(a: dict, b: dict, group: str, method: str) -> dict:
    """One method's row from two parts over different datasets of a group: per-dataset values side by side,
    the pooled means and stds recomputed over all their runs, training and evaluation times summed."""
    both = set(a["per_dataset"]) & set(b["per_dataset"])
    if both:
        raise SystemExit(f"--merge: group {group}: {method} on {', '.join(sorted(both))} is in two parts")
    return pooled_row([a, b], {**a["per_dataset"], **b["per_dataset"]}, f"--merge: group {group}: {method}")


def pooled_row(parts: list[dict], per_dataset: dict, where: str) -> dict:
    """One method's row from its ``parts`` (which must share :data:`ROW_PROTOCOL`) and their joined
    per-dataset values: means and stds pooled over every run, training and evaluation times summed."""
    for key in ROW_PROTOCOL:
        if len({str(p.get(key)) for p in parts}) > 1:
            raise SystemExit(f"{where}'s parts differ in {key} ({' / '.join(str(p.get(key)) for p in parts)})")
    metrics = [k for k in next(iter(per_dataset.values())) if all(k in v for v in per_dataset.values())]
    row = pooled({k: np.concatenate([v[k] for v in per_dataset.values()]) for k in metrics})
    row.update({k: parts[0][k] for k in ROW_PROTOCOL if k in parts[0]}, per_dataset=per_dataset)
    for key in ("train_seconds", "eval_seconds"):
        if all(key in p for p in parts):
            row[key] = sum(p[key] for p in parts)
    if all("train_seconds_by_device" in p for p in parts):
        by_device: dict = {}
        for p in parts:
            for device, seconds in p["train_seconds_by_device"].items():
                by_device[device] = by_device.get(device, 0.0) + seconds
        row["train_seconds_by_device"] = by_device
    return row


def table_layout(table: dict) -> tuple[list[tuple[str, str]], list[str]]:
    """The rows ``(group, dataset)`` and the method columns of a table's fields figure, in figure order."""
    rows = [(g, d) for g, r in table["rows"].items() for d in r["datasets"]]
    methods = list(dict.fromkeys(m for r in table["rows"].values() for m in r if m not in GROUP_INFO))
    return rows, methods


def merge_fields(parts: list[Path], merged: dict, path: Path, columns: list[str] | None = None):
    """The merged table's fields figure from its parts' ``*_fields.png`` (one panel per dataset and method):
    each part's panels are cut out by its own layout and placed at their row and column; panels no part
    drew stay blank. ``columns``: only these methods, in this order (default: all of the table's). Parts
    without a figure are skipped; nothing is written when none has one."""
    import matplotlib.image as mpimg

    rows, methods = table_layout(merged)
    methods = methods if columns is None else list(columns)
    canvas, size = None, None
    for part in parts:
        png = part.with_name(f"{part.stem}_fields.png")
        if not png.is_file():
            continue
        image = mpimg.imread(png)[..., :3]
        part_rows, part_methods = table_layout(json.loads(part.read_text()))
        h, w = image.shape[0] // len(part_rows), image.shape[1] // len(part_methods)
        if (h * len(part_rows), w * len(part_methods)) != image.shape[:2] or size not in (None, (h, w)):
            raise SystemExit(f"--merge: {png} is not a grid of {len(part_rows)} x {len(part_methods)} panels"
                             + (f" of {size[0]} x {size[1]} px" if size else ""))
        if canvas is None:
            size = (h, w)
            canvas = np.ones((h * len(rows), w * len(methods), 3), image.dtype)
        for i, row in enumerate(part_rows):
            for j, method in enumerate(part_methods):
                if method not in methods:  # a column left out of this figure
                    continue
                r, c = rows.index(row), methods.index(method)
                canvas[r * h:(r + 1) * h, c * w:(c + 1) * w] = image[i * h:(i + 1) * h, j * w:(j + 1) * w]
    if canvas is not None:
        png_bytes = io.BytesIO()
        mpimg.imsave(png_bytes, canvas, format="png")
        atomic_write(path, png_bytes.getvalue())


def write_figure26(parts: list[Path], table: dict, out: Path):
    """``OUT_fig26.png``: the fields figure's stacked CONDOR, StableNODE and Multi-Condor columns, where the
    table has all three (the thesis' Figure 26); blank where no part drew a panel."""
    if set(FIGURE26) <= set(table_layout(table)[1]):
        merge_fields(parts, table, out.with_name(f"{out.name}_fig26.png"), columns=list(FIGURE26))


# Per-seed values a run folder's metrics.json holds, as table columns (frechet_relative is derived).
RUN_COLUMNS = ("rmse", "dtwd", "frechet", "rmse_relative", "spurious_pct", "spurious_moving_pct", "own_goal_pct",
               "held_own_goal_pct", "min_basin_pct", "goal_distance")
# Newer values, tabulated where every run of a cell has them (folders from older code lack them).
OPTIONAL_RUN_COLUMNS = ("spurious_edge_pct",)
# Config fields that may differ between the runs of one row: what the row is over, and bookkeeping.
FREE_FIELDS = {"n_goals", "checkpoint_every", "chunk", "grid_batch"}


def read_run(run_dir) -> dict:
    """``{"config", "metrics", "name", "unit"}`` of a finished ``mamp train`` folder; ValueError otherwise."""
    run_dir = Path(run_dir)
    _, config, meta = load_run(run_dir)
    if meta.get("status") != "complete" or not (run_dir / "metrics.json").is_file():
        raise ValueError(f"run {run_dir}: not finished (status {meta.get('status')!r}, needs metrics.json)")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    missing = [k for k in (*RUN_COLUMNS, "run", "workspace") if k not in metrics]
    if missing:
        raise ValueError(f"run {run_dir}: metrics.json lacks {', '.join(missing)} (written by an older version; "
                         f"re-run 'mamp evaluate --run {run_dir} --out {run_dir}/metrics.json' first)")
    spec = metrics["run"]["data"]
    # Folders written before the dataset's name was recorded: prepare the data to learn it.
    name = metrics["run"].get("name") or prepare_spec(spec, config).name
    return {"config": config, "metrics": metrics, "name": name, "unit": data_unit(spec), "dir": str(run_dir)}


def table_from_runs(run_dirs) -> dict:
    """The table (same layout as a training sweep's) from finished run folders: groups by number of goals,
    rows by method, each folder's seeds as that dataset's values. All runs must share the evaluation
    protocol (grid, steps, threshold, iterations), and the runs of one row the same config but for
    :data:`FREE_FIELDS`; a seed given twice for one dataset and method is an error."""
    runs = [read_run(d) for d in run_dirs]
    protocol = {}
    for r in runs:
        info, config = r["metrics"]["run"], r["config"]
        # The threshold as it was set: data units, or a share of each dataset's own workspace.
        values = {k: info[k] for k in ("grid", "grid_steps", "iterations")}
        values["threshold"] = config.threshold or f"{config.threshold_pct:g} % of the workspace diagonal"
        for k, v in values.items():
            if protocol.setdefault(k, (v, r["dir"]))[0] != v:
                raise ValueError(f"run {r['dir']}: {k} {v} differs from run {protocol[k][1]}'s {protocol[k][0]} "
                                 "(one table, one protocol)")
    table = {"summary": {"device": "; ".join(dict.fromkeys(r["metrics"]["run"]["device"] for r in runs)),
                         "preset": "condor", "seeds": None, "iterations": protocol["iterations"][0],
                         "grid": protocol["grid"][0], "grid_steps": protocol["grid_steps"][0],
                         "threshold": protocol["threshold"][0], "max_points": None, "overrides": [],
                         "date": time.strftime("%Y-%m-%d"), "from_runs": len(runs)}, "rows": {}}
    cells: dict = {}  # (group, method) -> dataset name -> seed -> values
    reference: dict = {}  # (group, method) -> (config dict, run dir)
    train_seconds: dict = {}
    for r in runs:
        config, metrics = r["config"], r["metrics"]
        group, method = str(config.n_goals), config.method
        fixed = {k: v for k, v in config.to_dict().items() if k not in FREE_FIELDS}
        ref = reference.setdefault((group, method), (fixed, r["dir"]))
        differ = sorted(k for k in fixed if fixed[k] != ref[0][k])
        if differ:
            raise ValueError(f"run {r['dir']}: {method} config differs from run {ref[1]} in "
                             f"{', '.join(f'{k}={fixed[k]!r}' for k in differ)} (tabulate those runs apart)")
        rows = table["rows"].setdefault(group, {"datasets": [], "units": []})
        if r["name"] not in rows["datasets"]:
            rows["datasets"].append(r["name"])
            rows["units"].append(r["unit"])
        diagonal = metrics["workspace"]["diagonal"]
        per_seed = {k: metrics[k]["per_seed"] for k in (*RUN_COLUMNS, *OPTIONAL_RUN_COLUMNS) if k in metrics}
        per_seed["frechet_relative"] = [100.0 * v / diagonal for v in per_seed["frechet"]]
        for i, seed in enumerate(metrics["run"]["seeds"]):
            by_seed = cells.setdefault((group, method), {}).setdefault(r["name"], {})
            if seed in by_seed:
                raise ValueError(f"run {r['dir']}: seed {seed} of {method} on {r['name']} is also in another run")
            by_seed[seed] = {k: v[i] for k, v in per_seed.items()}
        train_seconds[(group, method)] = train_seconds.get((group, method), 0.0) + metrics["run"]["train_seconds"]
    for (group, method), datasets in cells.items():
        names = [n for n in table["rows"][group]["datasets"] if n in datasets]
        shared = set.intersection(*(set(values) for n in names for values in datasets[n].values()))
        per_dataset = {n: {k: [datasets[n][s][k] for s in sorted(datasets[n])] for k in sorted(shared)}
                       for n in names}
        flat = {k: np.concatenate([per_dataset[n][k] for n in names]) for k in per_dataset[names[0]]}
        row = pooled(flat)
        row.update(per_dataset=per_dataset,
                   seeds={n: sorted(datasets[n]) for n in names}, train_seconds=train_seconds[(group, method)],
                   iterations=protocol["iterations"][0], by_construction=BY_CONSTRUCTION.get(method, "?"))
        table["rows"][group][method] = row
        fixed = reference[(group, method)][0]
        base = preset("condor", method).to_dict()
        table["summary"]["overrides"] = sorted(set(table["summary"]["overrides"]) | {
            f"{k}={v}" for k, v in fixed.items()
            if k not in ("iterations", "grid", "grid_steps", "threshold", "max_points") and base.get(k) != v})
    max_points = {r["config"].max_points for r in runs}
    table["summary"]["max_points"] = max_points.pop() if len(max_points) == 1 else None
    counts = {len(s) for g in table["rows"].values() for m, r in g.items() if m not in GROUP_INFO
              for s in r["seeds"].values()}
    table["summary"]["seeds"] = counts.pop() if len(counts) == 1 else f"{min(counts)}-{max(counts)}"
    return table


def params_dir(out: Path, group: str, method: str) -> Path:
    """Where ``--save-params`` keeps the models of one cell of the table written to ``out``."""
    return out.with_name(f"{out.name}_params") / f"{group}_{method}"


def run_groups(args, overrides, methods, out: Path, table: dict, fields: dict):
    for group in table_groups(args.goals):
        n_goals, specs = DATASETS[group]
        specs = specs[args.datasets]
        if not specs:
            raise SystemExit(f"--datasets: no dataset of group {group} in that range")
        base = preset(args.preset, "multi_condor").replace(n_goals=n_goals, **overrides)
        prepared, runs = group_runs(specs, base, args.seeds, Path(args.lair))
        names = [p.name for p in prepared]
        table["rows"][group] = {"datasets": names, "units": [data_unit(spec) for spec in specs]}
        for method in methods:
            config, model, result, ev, per_run, eval_s = run_method(method, n_goals, runs, args.seeds, args, overrides)
            row = summarize(per_run, args.seeds, names)
            row.update(train_seconds=result.seconds, eval_seconds=eval_s, iterations=config.iterations,
                       by_construction=BY_CONSTRUCTION.get(method, "?"))
            table["rows"][group][method] = row
            fields[(group, method)] = (model, result.params, runs, prepared)
            if args.save_params:
                save_run(params_dir(out, group, method), result.params, config,
                         {"group": group, "datasets": names, "specs": list(specs),
                          "resolved_specs": [s.format(lair=Path(args.lair).resolve()) for s in specs],
                          "seed": args.seed,
                          "seeds": args.seeds, "run_order": "dataset-major: run r = dataset r // seeds, "
                                                            "seed seed + r % seeds"})
            print(f"group {group} {method}: " + ", ".join(f"{k} {row[k]['mean']:.3g}" for k in METRICS), flush=True)
            jsonio.write(out.with_suffix(".json"), table, indent=2)  # partial results survive
    if args.scaling:
        table["scaling"] = {}
        scaling(args, overrides, [int(g) for g in args.scaling.split(",")], out, table["scaling"])


def scaling(args, overrides, goal_counts, out: Path, rows: dict):
    """multi_condor with many goals (synthetic rings): spurious %, goal distance, training time, into rows."""
    for n_goals in goal_counts:
        spec = SCALING[n_goals]
        base = preset(args.preset, "multi_condor").replace(n_goals=n_goals, **overrides)
        prepared, runs = group_runs([spec], base, args.seeds, Path(args.lair))
        config, model, result, ev, per_run, eval_s = run_method("multi_condor", n_goals, runs, args.seeds, args,
                                                                overrides)
        rows[str(n_goals)] = {**summarize(per_run, args.seeds, [prepared[0].name]),
                              "train_seconds": result.seconds, "eval_seconds": eval_s}
        figure_fields(out.with_name(f"{out.name}_scaling_{n_goals}.png"),
                      {(n_goals, "multi_condor"): (model, result.params, runs, prepared)}, args.seeds)


def fmt(cell: dict) -> str:
    return f"{cell['mean']:.2f} ± {cell['std']:.2f}"


def fmt_if(row: dict, key: str) -> str:
    """``fmt`` of a column that tables written by older runs may lack ('-' there)."""
    return fmt(row[key]) if key in row else "-"


def per_dataset_table(datasets: list[str], units: list[str] | None, methods: dict) -> list[str]:
    """Markdown lines: each dataset's means ± std over its seeds, in its own unit (no mm and px averaged)."""
    columns = [("rmse", "RMSE"), ("rmse_relative", "RMSE (rel.) %"), ("frechet", "FD"),
               ("spurious_pct", "% spurious"), ("spurious_edge_pct", "at the edge"),
               ("held_own_goal_pct", "held there %"), ("goal_distance", "goal dist.")]
    lines = ["Per dataset (means ± std over its seeds, distances in the dataset's unit):", "",
             "| dataset | unit | method | " + " | ".join(name for _, name in columns) + " |",
             "|---|---|---|" + "---:|" * len(columns)]
    for i, name in enumerate(datasets):
        unit = units[i] if units else "-"
        for method, row in methods.items():
            per = row["per_dataset"].get(name, {})
            cells = [fmt({"mean": float(np.mean(per[k])), "std": float(np.std(per[k]))}) if k in per else "-"
                     for k, _ in columns]
            lines.append(f"| `{name}` | {unit} | {method} | " + " | ".join(cells) + " |")
    return lines + [""]


def _threshold_words(threshold) -> str:
    """``12.5 data units``, or a relative threshold's own words (``1 % of the workspace diagonal``)."""
    return f"{threshold} data units" if isinstance(threshold, (int, float)) else str(threshold)


def markdown(table: dict) -> str:
    s = table["summary"]
    lines = ["# Table 1: multi-goal methods (means ± std over seeds and datasets)", "",
             f"Preset `{s['preset']}`" + (f" with {s['iterations']} iterations" if s.get("iterations") else "")
             + f", {s['seeds']} seeds per dataset, trained on {s['device']}. "
             + (f"Demonstrations subsampled in time to about {s['max_points']} points at most (one stride per "
                f"dataset). " if s.get("max_points") else "")
             + "Grid "
             f"{s['grid']}x{s['grid']} over each dataset's workspace, {s['grid_steps']} Euler steps; a start is "
             f"spurious if it ends farther than {_threshold_words(s['threshold'])} from every goal (data units: mm for "
             f"synthetic and LASA sets, pixels for LAIR, neither for a mix of both, scaled to its parts' mean size)"
             + "; 'of which still moving': spurious starts that one more step still moves by more than "
               "1/1000 of the threshold (late, not trapped); 'at the edge': spurious starts held on the workspace "
               "box's boundary, where the field points out of the box (a trap of the saturation, not an "
               "equilibrium of the field; '-' for runs made before it was counted); 'held there': demonstrations "
               "whose reproduction, "
               "continued for the grid's number of steps, still ends within the threshold of its own goal; "
               "'smallest basin': the share of the grid ending at the goal that fewest starts reach (near 0 "
               "when the field flows past a goal, which no spurious start shows)"
             + (f"; the '% spurious (rel.)' column uses {100 * s['relative_threshold']:g} % of the workspace "
                "diagonal instead (scale-free)" if "relative_threshold" in s else "")
             + "; 'RMSE (rel.)': the RMSE as a percentage of the workspace diagonal, which a mean over mm and "
               "px sets can be taken of (the LAIR drawings have no physical scale to give their pixels in mm)"
             + f". Overrides: {s['overrides'] or 'none'}. {s['date']}."
             + (f" Built from {s['from_runs']} `mamp train` run folders (train s: their training times summed)."
                if "from_runs" in s else "")
             + (f" Seeds run in parts ({', '.join(s['seed_parts'])}), one call each." if "seed_parts" in s else "")
             + (f" Total wall time {s['wall_seconds']:.0f} s" + (f" over {s['parts']} calls" if s.get("parts", 1) > 1
                                                                 else "")
                + (f", {s['workers']} worker processes at once on one machine"
                   + (f" over {s['gpus']} GPUs" if s.get("gpus", 1) > 1 else "") + " (each worker's own wall time: "
                   + ", ".join(f"{w:.0f}" for w in s["worker_wall_seconds"] if w is not None) + " s)"
                   if "workers" in s else "") + " (compiles included)."
                if "wall_seconds" in s else ""), ""]
    for n_goals, group in table["rows"].items():
        title = f"{n_goals} goals" if n_goals.isdigit() else f"{n_goals.split('-')[0]} goals, looping demonstrations"
        lines += [f"## {title}", "", "Datasets: " + ", ".join(f"`{d}`" for d in group["datasets"]), "",
                  "| method | RMSE | RMSE (rel.) % | DTWD | FD | % spurious | of which still moving | at the edge | "
                  "runs with spurious | % spurious (rel.) | goal dist. | demos to own goal % | held there % | "
                  "smallest basin % | train s | stable by construction |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        methods = {m: r for m, r in group.items() if m not in GROUP_INFO}
        footnotes = []  # rows whose seconds were summed over machines that do not compare: say which
        for method, row in methods.items():
            n_runs = sum(len(per["rmse"]) for per in row["per_dataset"].values())
            by_device = row.get("train_seconds_by_device", {})
            if len(by_device) > 1:
                footnotes += [f"\\* {method}: train s summed over parts trained on different machines: "
                              + ", ".join(f"{seconds:.0f} s on {device}" for device, seconds in by_device.items())
                              + ".", ""]
            lines.append(f"| {method} | {fmt(row['rmse'])} | {fmt_if(row, 'rmse_relative')} | {fmt(row['dtwd'])} | "
                         f"{fmt(row['frechet'])} | "
                         f"{fmt(row['spurious_pct'])} | {fmt_if(row, 'spurious_moving_pct')} | "
                         f"{fmt_if(row, 'spurious_edge_pct')} | "
                         f"{row['runs_with_spurious']}/{n_runs} | {fmt_if(row, 'spurious_pct_relative')} | "
                         f"{fmt(row['goal_distance'])} | {fmt_if(row, 'own_goal_pct')} | "
                         f"{fmt_if(row, 'held_own_goal_pct')} | {fmt_if(row, 'min_basin_pct')} | "
                         f"{row['train_seconds']:.0f}{'*' if len(by_device) > 1 else ''} | "
                         f"{row['by_construction']} |")
        lines += ["", *footnotes]
        lines += per_dataset_table(group["datasets"], group.get("units"), methods)
    if "scaling" in table:
        lines += ["## Many goals (multi_condor)", "", "| goals | RMSE | % spurious | % spurious (rel.) | goal dist. | "
                  "train s |", "|---:|---:|---:|---:|---:|---:|"]
        for n_goals, row in table["scaling"].items():
            lines.append(f"| {n_goals} | {fmt(row['rmse'])} | {fmt(row['spurious_pct'])} | "
                         f"{fmt_if(row, 'spurious_pct_relative')} | "
                         f"{fmt(row['goal_distance'])} | {row['train_seconds']:.0f} |")
        lines.append("")
    return "\n".join(lines)


def figure_fields(path: Path, fields: dict, n_seeds: int):
    """Rows: datasets (first seed); columns: methods. Streamlines, demos, goals, spurious-free basins."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not fields:
        return
    methods = list(dict.fromkeys(m for _, m in fields))
    rows = []
    for (n_goals, _), (*_, prepared) in fields.items():
        for p in prepared:
            if (n_goals, p.name) not in rows:
                rows.append((n_goals, p.name))
    fig, axes = plt.subplots(len(rows), len(methods), figsize=(3.2 * len(methods), 3.0 * len(rows)), squeeze=False)
    for (n_goals, method), (model, params, _runs, prepared) in fields.items():
        c = methods.index(method)
        for i, p in enumerate(prepared):
            run = first_run(params, i * n_seeds)
            bounds = (np.asarray(run.stats.x_min), np.asarray(run.stats.x_max))
            xs, ys, vel = field_on_grid(model, run, bounds, n=40)
            field_panel(axes[rows.index((n_goals, p.name)), c], xs, ys, vel, p.demos, p.lengths,
                        np.asarray(goals_data_units(run.stats)), bounds, f"{method}\n{p.name}")
    for r in range(len(rows)):
        for c in range(len(methods)):
            if not axes[r, c].has_data():
                axes[r, c].axis("off")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()
