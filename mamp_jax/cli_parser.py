"""The ``mamp`` command line: its subcommands and options (:func:`parser`); :mod:`mamp_jax.cli` runs them."""

from __future__ import annotations

import argparse

from .config import METHODS, PRESETS
from .names import resolve


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``mamp``."""
    p = argparse.ArgumentParser(prog="mamp", description="Multistable motion primitives in JAX.", epilog=EXIT_CODES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train a model, evaluate it and write metrics, checkpoint and plots")
    t.add_argument("--method", default="multi_condor", type=_method, metavar="METHOD",
                   help=f"learning method: {', '.join(METHODS)} (default: multi_condor)")
    t.add_argument("--data", default="synthetic:two_goals",
                   help="lasa:NAME | synthetic:NAME | files:GLOB | mix:A+B | poses:NAME; for --method continuous: "
                        "image:PATH | image:builtin/NAME | shape:NAME (default: synthetic:two_goals)")
    t.add_argument("--preset", default="auto", type=_preset, metavar="PRESET", help=PRESET_HELP)
    t.add_argument("--goals", type=_goal_count, default=None,
                   help="number of goals, found by k-means of the demos' end points, or 'auto' (from the end "
                        "points' clusters; default: 1 for condor, the set's own number for synthetic data, else 2)")
    t.add_argument("--iterations", type=int, default=None, help="training iterations")
    t.add_argument("--seeds", type=int, default=1, help="train this many seeds in one vmapped call")
    t.add_argument("--devices", default=None, metavar="N|all",
                   help="shard the seeds over N devices (or all), e.g. every GPU of the machine; the seed count "
                        "must be a multiple of N")
    t.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="several machines: address of process 0 (jax.distributed); with --num-processes and "
                        "--process-id, the same command on every machine, --devices all")
    t.add_argument("--num-processes", type=int, default=None, metavar="N", help="processes (machines) taking part")
    t.add_argument("--process-id", type=int, default=None, metavar="I", help="this process's index, 0..N-1")
    t.add_argument("--distributed", action="store_true",
                   help="join a cluster that JAX detects by itself (SLURM, Open MPI, Kubernetes)")
    t.add_argument("--seed", type=int, default=0, help="first seed")
    t.add_argument("--out", default=None,
                   help="run folder (default: runs/METHOD-DATA, or runs/METHOD-DATA-N where that holds a run)")
    t.add_argument("--overwrite", action="store_true",
                   help="replace the run in --out (it is kept until the new run has written its parameters)")
    t.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    t.add_argument("--no-progress", "--quiet", action="store_true", dest="no_progress",
                   help="no progress output (errors and the final table only)")
    t.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")
    t.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the interrupted run in DIR with its config and data (--set may change "
                        "learning_rate, iterations and grad_clip; other options are refused)")

    tu = sub.add_parser("tune", help="hyperparameter search with Optuna: many trainings, pruned early when poor")
    tu.add_argument("--method", default="multi_condor", type=_method, metavar="METHOD",
                    help=f"learning method: {', '.join(METHODS)} (default: multi_condor)")
    tu.add_argument("--data", default="synthetic:two_goals", help="data spec, as for 'mamp train'")
    tu.add_argument("--trials", type=int, required=True, help="trials this process runs (added to the study)")
    tu.add_argument("--storage", default=None, metavar="URL",
                    help="Optuna storage (default: sqlite:///OUT/optuna.db); processes with the same --storage and "
                         "--study share one study, e.g. postgresql://user:pass@host/db across machines")
    tu.add_argument("--study", default=None, metavar="NAME", help="study name (default: METHOD-DATA)")
    tu.add_argument("--iterations", type=int, default=None, help="training iterations per trial")
    tu.add_argument("--preset", default="auto", type=_preset, metavar="PRESET",
                    help="base hyperparameter preset, as for 'mamp train' (default: auto)")
    tu.add_argument("--goals", type=_goal_count, default=None, help="number of goals, as for 'mamp train'")
    tu.add_argument("--space", default=None, metavar="FILE.json",
                    help="search space (default: the method's, see mamp_jax.tune.default_space)")
    tu.add_argument("--out", default=None, help="report folder (default: runs/tune-METHOD-DATA)")
    tu.add_argument("--seed", type=int, default=0, help="training seed of every trial")
    tu.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override base config fields")
    tu.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    e = sub.add_parser("evaluate", help="re-evaluate a saved run, optionally on other data")
    e.add_argument("--run", required=True, help="run folder written by 'mamp train'")
    e.add_argument("--data", default=None, help="data spec (default: the run's training data)")
    e.add_argument("--grid", type=int, default=None, help="grid points per axis")
    e.add_argument("--steps", type=int, default=None, help="Euler steps of the grid rollout")
    e.add_argument("--out", default=None, help="JSON file (default: RUN/evaluation.json)")
    e.add_argument("--json", action="store_true", help="print all the metrics as JSON instead of the short table")
    e.add_argument("--dataset", default=None, metavar="NAME",
                   help="for a Table 1 cell (table1.py --save-params): the dataset (name or index) whose runs to "
                        "evaluate, on its own data unless --data is given")

    pl = sub.add_parser("plot", help="redraw the figures of a saved run")
    pl.add_argument("--run", required=True, help="run folder written by 'mamp train'")
    pl.add_argument("--seed", type=int, default=None,
                    help="which seed of a --seeds N run to draw (default: the first); writes RUN/plots/seed<K>/")
    pl.add_argument("--steps", type=int, default=None,
                    help="Euler steps of the grid rollout (default: the run's grid_steps)")
    pl.add_argument("--dataset", default=None, metavar="NAME",
                    help="for a Table 1 cell: the dataset (name or index) whose runs to draw, under RUN/plots/NAME/")
    pl.add_argument("--out", default=None, metavar="DIR",
                    help="write the figures to DIR (default: the run's plots/ folder, or a subfolder of it for --seed, "
                         "--steps or --dataset); the run's own figures are never replaced by a --out elsewhere")

    s = sub.add_parser("simulate", help="drive many simulated iiwa arms (MuJoCo MJX) with a trained position or pose "
                                        "model")
    s.add_argument("--run", required=True, help="run folder of a 3-D position model or a 7-D R3xS3 pose model (e.g. "
                                                "trained on robot-demos' positions/ or poses/)")
    s.add_argument("--arms", type=int, default=64, help="arms simulated at once (vmapped)")
    s.add_argument("--scenario", default="static", choices=("static", "perturbed", "moving_target"))
    s.add_argument("--steps", type=int, default=None, help="control steps (50 Hz; default 500)")
    s.add_argument("--contacts", action="store_true", help="simulate contacts (grasp and lift the box; slower)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--frames", type=int, default=4, help="arms shown in the rendered frames (0: none)")
    s.add_argument("--arm-batch", type=int, default=None,
                   help="arms per compiled call (default: 128 on the CPU, all at once on a GPU; 0: all at once)")
    s.add_argument("--out", default=None, help="output folder (default: RUN/sim_SCENARIO)")

    rd = sub.add_parser("robot-demos", help="record kinesthetic-like iiwa demonstrations of the two-handle grasp")
    rd.add_argument("--out", default="runs/robot_demos", help="output folder (positions/, poses/, joints/)")
    rd.add_argument("--per-handle", type=int, default=5, help="demonstrations per handle")
    rd.add_argument("--points", type=int, default=200, help="samples per demonstration (50 Hz)")
    rd.add_argument("--seed", type=int, default=0)
    rd.add_argument("--joints", default=None, metavar="GLOB",
                    help="convert these recorded joint trajectories ((T, 7) radians per file: .npy/.npz/.csv, a "
                         "folder or a glob) instead of recording new ones")

    rec = sub.add_parser("record", help="draw demonstrations in the browser, train on them and view the learned field")
    rec.add_argument("--out", required=True, metavar="DIR",
                     help="folder for the demonstrations (demo_000.npy, ... and recording.json) and the run (DIR/run)")
    rec.add_argument("--canvas", default=None, metavar="WxH",
                     help="canvas size in pixels (default: the saved recording's, else 640x480)")
    _server_args(rec)
    vw = sub.add_parser("view", help="show a saved 2-D run in the browser: field, goals, grid ends, rollouts")
    vw.add_argument("--run", required=True, metavar="DIR", help="run folder written by 'mamp train'")
    _server_args(vw)
    return p


EXIT_CODES = """exit codes:
  0  done
  1  no command ran
  2  bad input (the message names the input and the problem), a missing optional extra, a folder that
     cannot be written, out of memory
  3  training diverged (NaN/inf; the run folder keeps the last good checkpoint, see fault.json)
  4  mamp tune: no trial finished
  130  interrupted (Ctrl-C); the run folder says what was kept and how to resume"""

PRESET_HELP = ("hyperparameter preset: auto (default: quick on a CPU, condor on a GPU), condor (CONDOR's "
               "published settings, 41 000 iterations: hours on a CPU), fast, quick (a few minutes on a 2-core "
               "CPU), tiny (seconds, for smoke tests); any case")


def _name_of(what: str, choices):
    """An argparse ``type``: one of ``choices`` in any case (:func:`mamp_jax.names.resolve`)."""
    def parse(text: str) -> str:
        try:
            return resolve(text, choices, what)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
    return parse


_method = _name_of("method", list(METHODS))  # --method: a registered method
_preset = _name_of("preset", ["auto", *PRESETS])  # --preset: auto (resolved when the command runs) or a preset


def _server_args(parser) -> None:
    parser.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default 0: a free one)")
    parser.add_argument("--no-browser", action="store_true", help="only print the address, do not open a browser")


def _goal_count(text: str):
    """``--goals``: a whole number (the config checks its range) or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r} (a whole number of goals, or 'auto')") from None


__all__ = ["parser"]
