"""The ``mamp`` command: ``train``, ``tune``, ``evaluate``, ``plot``, ``simulate``, ``robot-demos``, ``record`` and
``view``."""

from __future__ import annotations

import sys
import warnings
from collections import Counter

from . import jsonio
from .cli_parser import parser as _parser
from .config import parse_overrides
from .extras import MissingExtra, require


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # `mamp train` shows its progress from the start (importing JAX takes seconds) to the end; one display
    # for the whole command, which warnings and notes print above.
    reporter = None
    if args.command == "train":
        from .progress import Reporter

        reporter = Reporter(None if args.no_progress else sys.stderr)
        reporter.phase("starting: loading JAX")
    from .compile_cache import use_compilation_cache
    from .xla_options import use_gpu_defaults

    use_gpu_defaults()  # before the first JAX computation of a `mamp` process; see mamp_jax.xla_options
    use_compilation_cache()  # a later call with the same programs loads them (mamp_jax.compile_cache)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _warning_printer(args.command, warnings.showwarning, reporter)
            return _command(args, reporter)
    finally:
        if reporter is not None:
            reporter.close()


def _warning_printer(command: str, fallback, reporter=None):
    """``warnings.showwarning`` that prints the library's own warnings as one line, ``mamp CMD: warning: ...``
    (the message names the input and the problem), and any other warning as Python does; above the live
    progress lines of ``reporter`` when it shows them."""
    def show(message, category, filename, lineno, file=None, line=None):
        live = reporter is not None and reporter.live and file is None
        if category.__module__.startswith("mamp_jax"):
            text = f"mamp {command}: warning: {message}"
            reporter.note(text) if live else print(text, file=sys.stderr if file is None else file)
        elif live:
            reporter.note(warnings.formatwarning(message, category, filename, lineno, line).rstrip("\n"))
        else:
            fallback(message, category, filename, lineno, file, line)
    return show


def _command(args, reporter=None) -> int:
    try:
        if args.command == "train":
            return _train(args, reporter)
        if args.command == "tune":
            require("tune", "mamp tune")
            return _tune(args)
        if args.command == "evaluate":
            from pathlib import Path

            from .pipeline import evaluate_job
            from .report import table

            metrics = evaluate_job(args.run, spec=args.data, grid=args.grid, steps=args.steps, out_file=args.out,
                                   dataset=args.dataset)
            out_file = args.out or Path(args.run) / "evaluation.json"
            title = f"{args.run} (all metrics: {out_file})"
            print(jsonio.dumps(metrics, indent=2) if args.json else table(metrics, title))
            return 0
        if args.command in ("simulate", "robot-demos"):
            require("robot", f"mamp {args.command}")
            from .robot.job import simulation_flags

            simulation_flags()
            from .robot import job

            if args.command == "simulate":
                metrics = job.simulate_job(args.run, args.arms, args.scenario, args.steps, args.out,
                                           contacts=args.contacts, seed=args.seed, frames=args.frames,
                                           arm_batch=args.arm_batch)
            else:
                metrics = job.demos_job(args.out, args.per_handle, args.points, args.seed, joints_from=args.joints)
            print(jsonio.dumps(metrics, indent=2))
            return 0
        if args.command in ("record", "view"):
            return _serve(args)
        if args.command == "plot":
            from .pipeline import plot_job

            for path in plot_job(args.run, seed=args.seed, steps=args.steps, dataset=args.dataset, out_dir=args.out):
                print(path)
            return 0
    except (ValueError, MissingExtra) as err:
        print(f"mamp {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a folder that cannot be written, a full disk: the path and the reason
        where = f"{err.filename}: " if err.filename else ""
        print(f"mamp {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except MemoryError as err:
        print(f"mamp {args.command}: error: out of memory ({err or 'an allocation failed'}); lower --iterations, "
              "--seeds, --set grid or --set batch_size", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print(f"mamp {args.command}: {_interrupted(args.command, err)}", file=sys.stderr)
        return 130
    except Exception as err:
        from .training import NumericalFault

        if not isinstance(err, NumericalFault):
            raise
        print(f"mamp {args.command}: error: {err}", file=sys.stderr)
        return 3
    return 1


def _interrupted(command: str, err: KeyboardInterrupt) -> str:
    """What an interrupted command says: what was kept and, only where it can work, how to go on."""
    from .pipeline import RunInterrupted

    if isinstance(err, RunInterrupted):
        hint = f"; continue with: mamp train --resume {err.run_dir}" if err.resumable else ""
        return f"{err.message}{hint}"
    if command == "tune":  # the study keeps its finished trials
        return "interrupted; run the same command again to add trials to the study"
    return "interrupted"


# `mamp train` options that a resumed run takes from its config.json instead.
_RESUME_FIXED = ("method", "data", "preset", "goals", "seeds", "devices", "seed", "out", "overwrite", "coordinator",
                 "num_processes", "process_id", "distributed")


def _resume(args, reporter) -> int:
    from .pipeline import resume_job

    defaults = _parser().parse_args(["train"])
    given = [name for name in _RESUME_FIXED if getattr(args, name) != getattr(defaults, name)]
    if given:
        option = "--" + given[0].replace("_", "-")
        raise ValueError(f"--resume {args.resume}: {option} cannot be given (a resumed run keeps the config and "
                         "data in its config.json; only --iterations and --set learning_rate/iterations/grad_clip "
                         "can change)")
    overrides = parse_overrides(args.set)
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    metrics = resume_job(args.resume, progress=reporter, overrides=overrides)
    _print_summary(args.resume, metrics, args.json)
    return 0


def _train(args, reporter) -> int:
    if args.resume:
        return _resume(args, reporter)
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: must be >= 1")
    if args.distributed or args.coordinator or args.num_processes is not None or args.process_id is not None:
        from .distributed import initialize

        initialize(args.coordinator, args.num_processes, args.process_id)  # before any JAX computation
    config = _base_config(args, reporter.note)
    reporter.phase(f"loading {args.data}")
    from .api import default_out
    from .pipeline import train_job

    out = args.out or default_out(args.method, args.data)
    devices = args.devices
    if devices is not None and devices != "all":
        if not devices.isdigit():
            raise ValueError(f"--devices {devices!r}: a device count or 'all'")
        devices = int(devices)
    metrics = train_job(config, args.data, out, n_seeds=args.seeds, seed=args.seed, progress=reporter,
                        devices=devices, overwrite=args.overwrite)
    _print_summary(out, metrics, args.json)
    return 0


def _serve(args) -> int:
    import os

    from .web.api import App
    from .web.server import serve

    if args.command == "record":
        canvas = None
        if args.canvas is not None:
            width, sep, height = args.canvas.lower().partition("x")
            if not (sep and width.isdigit() and height.isdigit()):
                raise ValueError(f"--canvas {args.canvas!r}: expected WIDTHxHEIGHT in pixels, e.g. 800x600")
            canvas = (int(width), int(height))
        app = App("record", out_dir=args.out, canvas=canvas)
    else:
        app = App("view", run_dir=args.run)
    # A browser is opened only where one can show up (on Linux: a graphical session).
    graphical = sys.platform != "linux" or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return serve(app, args.port, open_browser=graphical and not args.no_browser)


def _base_config(args, say=None):
    """The config ``mamp train``/``mamp tune`` build from --method, --preset, --data, --goals, --iterations and
    --set (:func:`mamp_jax.api.run_config`, the same rules for both, so a tuned config trains the same way);
    ``--preset auto`` is resolved here and announced."""
    from .api import expected_time, resolve_preset, run_config

    name = resolve_preset(args.preset)
    if args.preset == "auto":
        import jax

        backend = jax.default_backend()
        took = expected_time(name, backend)
        text = (f"mamp {args.command}: --preset auto: {name} ({'no GPU' if backend == 'cpu' else backend}"
                f"{'; ' + took if took else ''})")
        (say or (lambda line: print(line, file=sys.stderr, flush=True)))(text)
    return run_config(args.method, args.data, name, args.goals, args.iterations, parse_overrides(args.set), say)


def _tune(args) -> int:
    # Every input is checked (here and in tune()) before the report folder or the storage is created.
    if args.trials < 1:
        raise ValueError(f"--trials {args.trials}: must be >= 1")
    config = _base_config(args)
    from .tune import SearchSpace, best_summary, tune  # Optuna is imported only now

    space = SearchSpace.load(args.space) if args.space else None
    from .api import resolve_preset

    slug = args.data.replace(":", "_").replace("/", "_").replace("*", "x")
    out = args.out or f"runs/tune-{args.method}-{slug}"
    train_args = ["--method", args.method, "--data", args.data, "--preset", resolve_preset(args.preset),
                  "--seed", str(args.seed)]
    if args.goals is not None:
        train_args += ["--goals", str(args.goals)]
    if args.iterations is not None:
        train_args += ["--iterations", str(args.iterations)]
    if args.set:
        train_args += ["--set", *args.set]
    if not args.no_progress:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)  # the progress bar tells the per-trial story
    study = tune(config, args.data, args.trials, storage=args.storage, study_name=args.study, space=space,
                 out_dir=out, seed=args.seed, progress=not args.no_progress, train_args=train_args)
    states = dict(Counter(t.state.name.lower() for t in study.get_trials(deepcopy=False)))
    best = best_summary(study, config)
    print(jsonio.dumps({"out": str(out), "study": study.study_name, "trials": states,
                      "best_value": best["value"] if best else None, "best_params": best["params"] if best else None},
                      indent=2))
    if best is None:
        print(f"mamp tune: no trial of study {study.study_name!r} has finished (all pruned or failed)", file=sys.stderr)
        return 4
    return 0


def _print_summary(out, metrics: dict, as_json: bool = False) -> None:
    if not as_json:
        from .report import table

        print(table(metrics, f"{out} (all metrics: {out}/metrics.json)"))
        return
    keys = ("rmse", "rmse_relative", "dtwd", "frechet", "spurious_pct", "goal_distance", "held_own_goal_pct",
            "min_basin_pct",
            "chamfer_mean", "chamfer_fraction", "chamfer_converged_fraction", "coverage_pct", "largest_gap",
            "converged_spurious_pct", "converged_unstable_pct", "tangential_drift",
            "orientation_error", "converged_pct", "orientation_rmse_deg")
    summary = {k: metrics[k]["mean"] for k in keys if k in metrics}
    if "goals_stable" in metrics:
        summary["goals_stable"] = metrics["goals_stable"]
    print(jsonio.dumps({"out": str(out), **summary, "train_seconds": metrics["run"]["train_seconds"]}, indent=2))


def run() -> None:
    """The ``mamp`` command's entry point: :func:`main`, then exit with its code.

    An interrupted command exits at once (``os._exit``), skipping the interpreter's shutdown: a Ctrl-C
    during compilation leaves XLA compiling in its own thread pool, and tearing the runtime down under it
    crashes the process (a segmentation fault, exit 139). Every file is already written and closed then."""
    import os

    from .interrupts import handle_ctrl_c

    handle_ctrl_c()  # a Ctrl-C that lands in a garbage-collector callback is not swallowed
    try:
        code = main()
    except KeyboardInterrupt:  # a second Ctrl-C while the first one's checkpoint was being written
        print("mamp: interrupted", file=sys.stderr)
        code = 130
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    run()
