"""End-to-end jobs used by the CLI and the experiments: data spec -> train -> evaluate -> files."""

from __future__ import annotations

import os
import platform
import re
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import jsonio, plot
from .checkpoint import (
    CONFIG_FILE,
    PARAMS_FILE,
    TRAIN_STATE_FILE,
    atomic_write,
    load_progress,
    load_run,
    save_progress,
    save_run,
    write_meta,
)
from .config import Config
from .data import Dataset, denormalize, load_spec, prepare
from .data.crossings import crossing_pairs
from .distributed import is_main_process
from .evaluate import Evaluation, evaluate, summarize
from .methods import build_model
from .metrics.latent import model_latent_attractors, summarize_latent
from .metrics.threshold import ThresholdWarning, threshold_pct, threshold_value, threshold_warning
from .model import Model, Params, goals_data_units
from .run_folder import RunFolder, check_out_dir, claim, give_back, release_previous, run_status
from .run_size import check_run_size
from .train import FitResult, NumericalFault, Progress, fit_method, seed_keys

# Methods whose latent system is a designed field with one attractor per goal (the Multi-Condor family).
MULTI_LATENT = ("multi_condor", "multi_condor_no_tf", "multi_condor_stability_tf", "multi_condor_bc")


class Prepared(NamedTuple):
    dataset: Dataset  # normalised, for training (a ContinuousData for the continuous case)
    demos: np.ndarray  # (n_demos, T, dim) the same demonstrations in data units, edge-padded
    lengths: np.ndarray  # (n_demos,)
    name: str
    contour: Any = None  # the Contour of the continuous case, else None


def prepare_spec(spec: str, config: Config) -> Prepared:
    """Loads a data spec (``lasa:NAME``, ``synthetic:NAME``, ``files:GLOB``; for the continuous method
    ``image:PATH``, ``image:builtin/NAME`` or ``shape:NAME``) and preprocesses it."""
    if config.method == "continuous":
        return _prepare_contour(spec, config)
    raw, name = load_spec(spec)
    dataset = prepare(raw, n_goals=config.n_goals, window=config.window, margin=config.workspace_margin,
                      resample=config.resample or None, smoothing=config.smoothing, source=spec, space=config.space,
                      max_points=config.max_points or None, end_at_goal=config.end_at_goal)
    demos = np.asarray(denormalize(dataset.demos, dataset.x_min[None, None], dataset.x_max[None, None]))
    return Prepared(dataset, demos, np.asarray(dataset.lengths), name)


CONTOUR_PREFIXES = ("image:", "shape:")


def _prepare_contour(spec: str, config: Config) -> Prepared:
    """A contour spec (``image:``/``shape:``), or demonstrations: then the goal curve is the circle through
    their ``n_goals`` goals (the thesis' Fig. 31) and the demonstrations are imitated too."""
    from .data.shapes import load_contour_spec
    from .methods.continuous import circle_through_goals, continuous_data

    if spec.startswith(CONTOUR_PREFIXES):
        contour, name = load_contour_spec(spec, n_points=config.contour_points)
        empty = np.zeros((0, 2, 2), np.float32)
        return Prepared(continuous_data(contour, config), empty, np.zeros(0, np.int32), name, contour)
    raw, name = load_spec(spec)
    dataset = prepare(raw, n_goals=config.n_goals, window=config.window, margin=config.workspace_margin,
                      resample=config.resample or None, smoothing=config.smoothing, source=spec,
                      max_points=config.max_points or None, end_at_goal=config.end_at_goal)
    contour, dataset = circle_through_goals(dataset, config, source=spec)
    demos = np.asarray(denormalize(dataset.demos, dataset.x_min[None, None], dataset.x_max[None, None]))
    return Prepared(continuous_data(contour, config, dataset), demos, np.asarray(dataset.lengths),
                    f"{name} (circle through {config.n_goals} goals)", contour)


def cpu_model(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The host CPU's model name (Linux ``/proc/cpuinfo``, else :func:`platform.processor`), or ``"unknown"``.

    Records name it because XLA compiles for the host's instruction set: the same seed trains to a
    different model on another CPU model (bit-identical only on the same one)."""
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def device_description() -> str:
    """``platform:kind xN (host)``, e.g. ``gpu:NVIDIA H200 x1 (vm)``; on CPU the kind is the CPU model and its
    core count, e.g. ``cpu:AMD EPYC (2 cores) x1 (vm)``."""
    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", dev.platform)
    if dev.platform == "cpu":
        kind = f"{cpu_model()} ({os.cpu_count()} cores)"
    where = f"{jax.process_count()} processes" if jax.process_count() > 1 else platform.node()
    return f"{dev.platform}:{kind} x{jax.device_count()} ({where})"


def evaluate_run(model: Model, params: Params, prepared: Prepared, config: Config, *, grid=None,
                 grid_steps=None) -> Evaluation:
    if config.space != "euclidean":  # sphere parts: random start poses instead of a grid
        from .evaluate_pose import evaluate_pose

        return evaluate_pose(model, params, prepared.demos, prepared.lengths, config, steps=grid_steps)
    if prepared.contour is not None:
        from .evaluate_contour import evaluate_contour

        return evaluate_contour(model, params, prepared.contour.theta, grid=grid or config.grid,
                                grid_steps=config.grid_steps if grid_steps is None else grid_steps,
                                threshold=run_threshold(config, prepared), grid_batch=config.grid_batch,
                                run_axes=1)
    return evaluate(model, params, prepared.demos, prepared.lengths, grid=grid or config.grid,
                    grid_steps=config.grid_steps if grid_steps is None else grid_steps,
                    threshold=run_threshold(config, prepared), grid_batch=config.grid_batch, run_axes=1)


def run_threshold(config: Config, prepared: Prepared) -> float:
    """The spurious threshold in data units on ``prepared``'s workspace (:mod:`mamp_jax.metrics.threshold`)."""
    return threshold_value(config, prepared.dataset.x_min, prepared.dataset.x_max)


def threshold_entry(config: Config, prepared: Prepared) -> dict:
    """``metrics.json``'s record of the threshold: in data units, as % of the workspace diagonal, and whether
    it was given in data units (``absolute``) or as that percentage."""
    x_min, x_max = prepared.dataset.x_min, prepared.dataset.x_max
    return {"threshold": run_threshold(config, prepared), "threshold_pct": threshold_pct(config, x_min, x_max),
            "threshold_absolute": config.threshold > 0}


def warn_threshold(config: Config, prepared: Prepared, stacklevel: int = 3) -> None:
    """A :class:`~mamp_jax.metrics.threshold.ThresholdWarning` where an absolute threshold does not fit the
    data (``stacklevel`` frames up: the caller of the public job)."""
    problem = threshold_warning(config, prepared.dataset.x_min, prepared.dataset.x_max)
    if problem:
        warnings.warn(f"{prepared.name}: {problem}", ThresholdWarning, stacklevel=stacklevel)


def data_crossings(prepared: Prepared) -> dict | None:
    """For planar multi-goal demonstrations, how many pairs of demonstrations with different goals cross
    (:func:`mamp_jax.data.crossings.crossing_pairs`): ``crossing_pairs`` and ``pairs_of_different_goals``.
    None for other data (one goal, a contour, more than 2 dimensions)."""
    dataset = prepared.dataset
    if not isinstance(dataset, Dataset) or dataset.dim != 2 or len(prepared.demos) < 2:
        return None
    goal_ids = np.asarray(dataset.goal_ids)
    if len(np.unique(goal_ids)) < 2:
        return None
    demos = [d[:n] for d, n in zip(prepared.demos, prepared.lengths)]
    n_ids = np.bincount(goal_ids)
    return {"crossing_pairs": len(crossing_pairs(demos, goal_ids)),
            "pairs_of_different_goals": int((len(goal_ids) ** 2 - np.sum(n_ids ** 2)) // 2)}


def latent_entry(model: Model, params: Params, config: Config) -> dict:
    """``{"latent_attractors": ...}`` for a Multi-Condor model's designed multi-goal latent field (whether
    each latent goal keeps its own attractor, :mod:`mamp_jax.metrics.latent`); empty for other methods."""
    if config.method not in MULTI_LATENT or config.n_goals < 2 or config.latent_dynamics == "single":
        return {}
    return {"latent_attractors": summarize_latent(model_latent_attractors(model, params))}


def workspace_scale(dataset: Dataset, metrics: dict) -> dict:
    """The data's scale, so distances compare across datasets of different units and sizes: ``workspace``
    (``x_min``/``x_max``, the normalisation box in data units, and its ``diagonal``) and ``rmse_relative``,
    the RMSE as a percentage of that diagonal (mean/std/per_seed like ``rmse``)."""
    x_min, x_max = np.asarray(dataset.x_min, dtype=float), np.asarray(dataset.x_max, dtype=float)
    diagonal = float(np.linalg.norm(x_max - x_min))
    per_seed = [100.0 * v / diagonal for v in metrics["rmse"]["per_seed"]]
    return {"workspace": {"x_min": x_min.tolist(), "x_max": x_max.tolist(), "diagonal": diagonal},
            "rmse_relative": {"mean": float(np.mean(per_seed)), "std": float(np.std(per_seed)),
                              "per_seed": per_seed}}


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`train_job` or :func:`resume_job`: ``message`` says what the run folder holds
    now, ``resumable`` whether ``mamp train --resume DIR`` can go on from it."""

    def __init__(self, message: str, resumable: bool, run_dir: Path):
        super().__init__(message)
        self.message, self.resumable, self.run_dir = message, resumable, run_dir


class _Job(NamedTuple):
    """What a training job works on, checked before anything is written."""

    config: Config
    spec: str
    prepared: Prepared
    model: Model
    run_info: dict  # recorded in config.json: data, seed, n_seeds (and the resumes)


def _checked_job(config: Config, spec: str, n_seeds: int, seed: int, resume: bool, extra_info=None) -> _Job:
    if n_seeds < 1:
        raise ValueError(f"--seeds {n_seeds}: must be >= 1")
    prepared = prepare_spec(spec, config)  # bad data fails here, before anything is written
    check_run_size(config, n_seeds, prepared.dataset.dim)
    warn_threshold(config, prepared, stacklevel=4)  # _checked_job <- train_job/tune <- the caller
    if jax.process_count() > 1 and (config.checkpoint_every or resume):
        raise ValueError("checkpoint_every and --resume work within one process only, not across "
                         f"{jax.process_count()} processes (jax.distributed): set checkpoint_every=0")
    model = build_model(config, prepared.dataset.dim)
    return _Job(config, spec, prepared, model, {"data": spec, "seed": seed, "n_seeds": n_seeds, **(extra_info or {})})


def train_job(config: Config, spec: str, out_dir, *, n_seeds: int = 1, seed: int = 0,
              progress: bool = True, resume: Progress | None = None, devices=None,
              on_progress: Callable[[int, int], None] | None = None, overwrite: bool = False) -> dict:
    """Trains ``n_seeds`` models in one vmapped program (sharded over ``devices``, see
    :func:`~mamp_jax.train.fit`), evaluates them and writes the run folder ``out_dir``.

    Every check (data, config, sizes, the folder) runs before anything is written. A folder that holds a
    run is refused unless ``overwrite``; then that run is moved to ``out_dir.previous-<time>`` and removed
    once the new run has written its parameters (put back if the new one ends before its first chunk).

    Writes ``config.json`` first (``"status": "training"``), then, every ``config.checkpoint_every``
    iterations, ``train_state.npz`` (everything :func:`resume_job` needs); as soon as training ends,
    ``params.msgpack`` (leading seed axis) and ``losses.npz`` (status ``"evaluating"``); then
    ``metrics.json``, the plots under ``plots/`` and the status ``"complete"``. Every file is written
    atomically. On Ctrl-C the last finished chunk is checkpointed (status ``"interrupted"``) and
    :class:`RunInterrupted` is raised; on a NaN/inf the last good state stays checkpointed, ``fault.json``
    says where it happened (status ``"diverged"``) and :class:`~mamp_jax.train.NumericalFault` is raised.
    ``on_progress(iterations_done, iterations)`` is called after every finished chunk (e.g. a progress bar
    in ``mamp record``'s page). Returns the metrics dictionary.
    """
    job_start = time.perf_counter()
    out_dir = Path(out_dir)
    job = _checked_job(config, spec, n_seeds, seed, resume is not None)
    if resume is not None:
        return _train_and_finish(job, RunFolder(out_dir, None, created=False), job_start, fresh=False, resume=resume,
                                 progress=progress, devices=devices, on_progress=on_progress)
    if is_main_process():
        check_out_dir(out_dir, overwrite=overwrite)
        folder = claim(out_dir, overwrite=overwrite)
    else:
        folder = RunFolder(out_dir)
    return _train_and_finish(job, folder, job_start, fresh=True, resume=None, progress=progress, devices=devices,
                             on_progress=on_progress)


def _train_and_finish(job: _Job, folder: RunFolder, job_start: float, *, fresh: bool, resume: Progress | None,
                      progress: bool, devices, on_progress) -> dict:
    config, prepared, run_info, out_dir = job.config, job.prepared, job.run_info, folder.path
    # Several processes (jax.distributed): all train and evaluate, process 0 alone writes the run folder.
    multi, main = jax.process_count() > 1, is_main_process()
    crossings = data_crossings(prepared)
    if main and crossings and crossings["crossing_pairs"]:
        print(f"note: {crossings['crossing_pairs']} of {crossings['pairs_of_different_goals']} pairs of "
              "demonstrations with different goals cross each other; no first-order field follows both "
              "through a crossing, so expect those reproductions to deviate there (see own_goal_pct)",
              file=sys.stderr, flush=True)
    if main:
        write_meta(out_dir, config, {**run_info, "status": "training"})
    latest: list[Progress] = []

    def on_chunk(p: Progress):
        latest[:] = [p]
        every = config.checkpoint_every
        if every and p.iterations_done // every > (p.iterations_done - _last_chunk(config, p)) // every:
            save_progress(out_dir / TRAIN_STATE_FILE, p)
        if on_progress is not None:
            on_progress(p.iterations_done, config.iterations)

    try:
        result: FitResult = fit_method(config, prepared.dataset, seed_keys(run_info["seed"], run_info["n_seeds"]),
                                       progress=progress, desc=f"{config.method} {prepared.name}", resume=resume,
                                       on_chunk=on_chunk, devices=devices)
    except (ValueError, MemoryError):
        if main and fresh and not latest:  # rejected before the first chunk: leave the folder as it was
            give_back(folder)
        raise
    except KeyboardInterrupt:
        if multi or not main:  # no checkpoint across processes
            raise
        if fresh and not latest and folder.previous is not None:
            give_back(folder)
            raise RunInterrupted(f"interrupted before the first training chunk; the run it was replacing is back in "
                                 f"{out_dir}", resumable=False, run_dir=out_dir) from None
        if latest:
            save_progress(out_dir / TRAIN_STATE_FILE, latest[0])
        done = latest[0].iterations_done if latest else (resume.iterations_done if resume is not None else 0)
        write_meta(out_dir, config, {**run_info, "status": "interrupted", "iterations_done": done})
        kept = f"; the run it replaces is kept in {folder.previous}" if folder.previous is not None else ""
        what = (f"after {done} of {config.iterations} iterations (saved in {out_dir / TRAIN_STATE_FILE})" if done
                else "before the first training chunk finished (nothing trained yet)")
        raise RunInterrupted(f"interrupted {what}{kept}", resumable=True, run_dir=out_dir) from None
    except NumericalFault as fault:
        if not main:
            raise
        if fault.last_good.chunks_done and not multi:
            save_progress(out_dir / TRAIN_STATE_FILE, fault.last_good)
        jsonio.write(out_dir / "fault.json", {"message": str(fault), "iteration": fault.iteration,
                                              "runs": fault.runs, "loss_terms": fault.terms}, indent=2)
        write_meta(out_dir, config, {**run_info, "status": "diverged", "fault_iteration": fault.iteration})
        raise
    training = {
        "train_seconds": result.seconds, "first_chunk_seconds": result.compile_seconds,
        "selected_iteration": [int(v) for v in result.selected_step],
        **({} if result.skipped_steps is None else {"skipped_steps": [int(v) for v in result.skipped_steps]}),
        "resumed_from_iteration": resume.iterations_done if resume is not None else None,
    }
    if main:  # the parameters first: from here on, Ctrl-C or a failure loses no training
        save_run(out_dir, result.params, config, {**run_info, "status": "evaluating", "training": training})
        _save_losses(out_dir / "losses.npz", result.logs)
        (out_dir / TRAIN_STATE_FILE).unlink(missing_ok=True)
        release_previous(folder)
    return _evaluate_and_write(job, out_dir, result.params, result.logs, training, job_start)


def _evaluate_and_write(job: _Job, out_dir: Path, params: Params, logs: dict, training: dict,
                        job_start: float) -> dict:
    """Evaluates trained ``params`` and writes ``metrics.json``, the figures and the status ``"complete"``."""
    config, prepared, model, run_info = job.config, job.prepared, job.model, job.run_info
    main = is_main_process()
    try:
        start = time.perf_counter()
        evaluation = jax.block_until_ready(evaluate_run(model, params, prepared, config))
        eval_seconds = time.perf_counter() - start
        metrics = summarize_any(evaluation)
        metrics["run"] = {
            "method": config.method, "data": job.spec, "name": prepared.name,
            "seeds": list(range(run_info["seed"], run_info["seed"] + run_info["n_seeds"])),
            "iterations": config.iterations, "train_seconds": training["train_seconds"],
            "first_chunk_seconds": training["first_chunk_seconds"], "eval_seconds": eval_seconds,
            "iterations_per_second": config.iterations / max(training["train_seconds"], 1e-9),
            "device": device_description(), "grid": config.grid, "grid_steps": config.grid_steps,
            **threshold_entry(config, prepared), "selected_iteration": training["selected_iteration"],
            **({"skipped_steps": training["skipped_steps"]} if "skipped_steps" in training else {}),
            "resumed_from_iteration": training["resumed_from_iteration"],
            # A warm persistent cache (mamp_jax.compile_cache) takes the compile time out of train_seconds.
            "compilation_cache": jax.config.jax_compilation_cache_dir,
        }
        crossings = data_crossings(prepared)
        if crossings is not None:
            metrics["data"] = crossings
        if isinstance(evaluation, Evaluation):
            metrics.update(workspace_scale(prepared.dataset, metrics))
        start = time.perf_counter()
        metrics.update(latent_entry(model, params, config))
        metrics["run"]["latent_check_seconds"] = time.perf_counter() - start
        if not main:
            return metrics
        start = time.perf_counter()
        write_plots(out_dir, model, params, prepared, evaluation, logs)
        # Where a call's wall time went beyond training and evaluation (a seed sweep's files and figures).
        metrics["run"]["write_seconds"] = time.perf_counter() - start
        metrics["run"]["job_seconds"] = time.perf_counter() - job_start
        jsonio.write(out_dir / "metrics.json", metrics, indent=2)
        write_meta(out_dir, config, {**run_info, "status": "complete", "training": training})
    except KeyboardInterrupt:
        if not main or jax.process_count() > 1:
            raise
        write_meta(out_dir, config, {**run_info, "status": "interrupted", "iterations_done": config.iterations,
                                     "training": training})
        raise RunInterrupted(f"interrupted after training, during the evaluation; the trained parameters are saved "
                             f"in {out_dir / PARAMS_FILE}", resumable=True, run_dir=out_dir) from None
    return metrics


def _last_chunk(config: Config, p: Progress) -> int:
    from .train import chunk_lengths

    return chunk_lengths(config)[p.chunks_done - 1]


# What `mamp train --resume DIR --set ...` may change: none of them shapes the saved state or the data.
RESUME_OVERRIDES = ("learning_rate", "iterations", "grad_clip")


def _resume_config(run_dir: Path, config: Config, overrides: dict, done: int) -> Config:
    bad = sorted(set(overrides) - set(RESUME_OVERRIDES))
    if bad:
        raise ValueError(f"--resume {run_dir}: --set {bad[0]} cannot change when resuming (it shapes the saved "
                         f"state or the data); only {', '.join(RESUME_OVERRIDES)} can")
    if "grad_clip" in overrides and (overrides["grad_clip"] > 0) != (config.grad_clip > 0):
        raise ValueError(f"--resume {run_dir}: grad_clip={overrides['grad_clip']} turns gradient clipping "
                         f"{'on' if overrides['grad_clip'] > 0 else 'off'}, which changes the optimiser's saved "
                         f"state; resuming can only change a clip that is on (grad_clip={config.grad_clip})")
    if overrides.get("iterations", config.iterations) < done:
        raise ValueError(f"--resume {run_dir}: iterations={overrides['iterations']} is fewer than the "
                         f"{done} already trained")
    return config.replace(**overrides)


def resume_job(run_dir, *, progress: bool = True, overrides: dict | None = None) -> dict:
    """Continues an interrupted ``mamp train`` run to the end: from its ``train_state.npz`` (the result is
    the one the uninterrupted run gives, bit for bit on CPU), from the start where it was interrupted
    before its first chunk, or, where training had finished, by evaluating its saved parameters.

    ``overrides``: config fields to change from here on (:data:`RESUME_OVERRIDES`); recorded in
    ``config.json``'s ``resumes``."""
    job_start = time.perf_counter()
    run_dir = Path(run_dir)
    status = run_status(run_dir)
    if status is None:
        raise ValueError(f"--resume {run_dir}: no {CONFIG_FILE} (is this a folder written by 'mamp train'?)")
    if status == "complete":
        raise ValueError(f"--resume {run_dir}: the run is already complete")
    meta = jsonio.loads((run_dir / CONFIG_FILE).read_text())
    config = Config.from_dict(meta["config"])
    state_file, trained = run_dir / TRAIN_STATE_FILE, (run_dir / PARAMS_FILE).is_file() and "training" in meta
    saved = load_progress(state_file) if state_file.is_file() and not trained else None
    done = saved.iterations_done if saved is not None else (config.iterations if trained else 0)
    if saved is None and not trained and int(meta.get("iterations_done") or 0) > 0:
        raise ValueError(f"--resume {run_dir}: {meta['iterations_done']} iterations were trained but {state_file.name} "
                         "is missing; train again (--overwrite)")
    resumes = list(meta.get("resumes", []))
    if overrides:
        if trained:
            raise ValueError(f"--resume {run_dir}: training has finished (its parameters are saved); --set cannot "
                             "change it now")
        config = _resume_config(run_dir, config, overrides, done)
        resumes.append({"from_iteration": done, "set": dict(overrides)})
    info = {"resumes": resumes} if resumes else {}
    job = _checked_job(config, meta["data"], meta.get("n_seeds", 1), meta.get("seed", 0), resume=True,
                       extra_info=info)
    if trained:  # interrupted during the evaluation: the parameters and losses are saved
        params, _, _ = load_run(run_dir)
        with np.load(run_dir / "losses.npz") as f:
            logs = {k: f[k] for k in f.files}
        return _evaluate_and_write(job, run_dir, jax.tree.map(jnp.asarray, params), logs, meta["training"],
                                   job_start)
    if saved is None:
        print(f"note: {run_dir} was interrupted before its first training chunk finished; training starts from "
              "iteration 0 with its recorded config and data", file=sys.stderr, flush=True)
    return _train_and_finish(job, RunFolder(run_dir, None, created=False), job_start, fresh=False, resume=saved,
                             progress=progress, devices=None, on_progress=None)


def _save_losses(path: Path, logs: dict) -> None:
    import io

    buffer = io.BytesIO()
    # Uncompressed: loss curves shrink by only about a quarter, and compressing a 64-seed sweep's
    # (64 x 41 000 x 5 float32, 52 MB) took 4 s.
    np.savez(buffer, **logs)
    atomic_write(path, buffer.getvalue())


def first_run(tree, index: int = 0):
    """The ``index``-th run of a pytree with a leading run axis."""
    return jax.tree.map(lambda a: a[index], tree)


def field_on_grid(model: Model, params: Params, bounds, n: int = 60):
    """``(xs, ys, velocity (n, n, 2))`` of a 2-D model on an ``n x n`` grid over ``bounds`` (data units)."""
    lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
    xs = np.linspace(lo[0], hi[0], n)
    ys = np.linspace(lo[1], hi[1], n)
    X, Y = np.meshgrid(xs, ys)
    points = jnp.asarray(np.stack([X, Y], -1), jnp.float32)
    velocity = jax.jit(model.velocity)(params, points)
    return xs, ys, np.asarray(velocity)


def summarize_any(evaluation) -> dict:
    """:func:`~mamp_jax.evaluate.summarize`, or its continuous-case counterpart for a contour evaluation."""
    from .evaluate_contour import ContourEvaluation, summarize_contour
    from .evaluate_pose import PoseEvaluation, summarize_pose

    if isinstance(evaluation, PoseEvaluation):
        return summarize_pose(evaluation)
    return summarize_contour(evaluation) if isinstance(evaluation, ContourEvaluation) else summarize(evaluation)


def write_plots(out_dir, model: Model, params: Params, prepared: Prepared, evaluation: Evaluation,
                logs: dict | None = None, run: int = 0, subdir: str | None = None,
                steps: int | None = None) -> list[Path]:
    """Writes the standard figures of run ``run`` (seed index) under ``out_dir/plots`` (``/subdir`` if given).

    ``steps``: the Euler steps the evaluation was rolled for, when not the config's ``grid_steps`` (the pose
    figure rolls its paths again and must match)."""
    plots_dir = Path(out_dir) / "plots" / (subdir or "")
    if prepared.contour is not None:
        return _write_contour_plots(plots_dir, model, params, prepared, evaluation, logs, run)
    if model.config.space != "euclidean":
        return _write_pose_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps)
    p = first_run(params, run)
    ev = jax.device_get(first_run(evaluation, run))
    goals = np.asarray(goals_data_units(p.stats))
    bounds = (np.asarray(p.stats.x_min), np.asarray(p.stats.x_max))
    demos, lengths = prepared.demos, prepared.lengths
    written = [
        plot.demonstrations(plots_dir / "demonstrations.png", demos, lengths, goals, bounds,
                            title=f"{prepared.name}: demonstrations"),
        plot.reproductions(plots_dir / "reproductions.png", demos, lengths, np.asarray(ev.reproductions), goals,
                           bounds, title=f"{prepared.name}: reproductions"),
        plot.basins(plots_dir / "grid_basins.png", np.asarray(ev.grid.starts), np.asarray(ev.grid.ends),
                    np.asarray(ev.grid.nearest_goal), np.asarray(ev.grid.spurious), goals, bounds,
                    title=f"{prepared.name}: grid",
                    still_moving=ev.grid.still_moving, at_edge=ev.grid.at_edge),
    ]
    if model.dim == 2:
        xs, ys, vel = field_on_grid(model, p, bounds)
        written.append(plot.vector_field(plots_dir / "vector_field.png", xs, ys, vel, demos, lengths, goals, bounds,
                                         title=f"{prepared.name}: learned vector field"))
    if logs:
        written.append(plot.losses(plots_dir / "losses.png", logs))
    return written


def _write_contour_plots(plots_dir, model, params, prepared, evaluation, logs, run) -> list[Path]:
    from .data.types import denormalize as to_data

    p = first_run(params, run)
    ev = jax.device_get(first_run(evaluation, run))
    s = p.stats
    bounds = (np.asarray(s.x_min), np.asarray(s.x_max))
    contour = np.asarray(goals_data_units(s))
    negatives = np.asarray(to_data(prepared.contour.negatives, s.x_min, s.x_max))
    latent = np.asarray(jax.jit(model.encode_normalized)(p, s.goals))
    xs, ys, vel = field_on_grid(model, p, bounds)
    written = [plot.contour_figure(plots_dir / "contour_field.png", xs, ys, vel, contour,
                                   np.asarray(prepared.contour.theta), negatives, np.asarray(ev.grid.ends),
                                   np.asarray(ev.grid.spurious), latent, bounds,
                                   title=f"{prepared.name}: learned field, grid ends",
                                   demos=prepared.demos, lengths=prepared.lengths)]
    if logs:
        written.append(plot.losses(plots_dir / "losses.png", logs))
    return written


def pose_paths_figure(path, model, params, prepared, evaluation, run: int = 0, n_paths: int = 60,
                      steps: int | None = None) -> Path:
    """``plot.pose_paths`` of run ``run``: its demonstrations and reproductions, the paths from the first
    ``n_paths`` of the evaluation's random starts (``steps`` Euler steps, default the config's ``grid_steps``),
    and their angle to the goal they reached over time."""
    from .data.types import denormalize as to_data
    from .data.types import normalize as to_norm
    from .manifolds import space_for
    from .metrics.pose import sphere_angle
    from .rollout import rollout

    p = first_run(params, run)
    ev = jax.device_get(first_run(evaluation, run))
    s, config = p.stats, model.config
    goals = np.asarray(goals_data_units(s))
    z0 = to_norm(jnp.asarray(ev.starts[:n_paths]), s.x_min, s.x_max)
    n_steps = config.grid_steps if steps is None else steps
    paths = to_data(jax.jit(lambda q, z: rollout(lambda x: model.step_normalized(q, x), z, n_steps))(p, z0),
                    s.x_min, s.x_max)
    paths = np.asarray(jnp.swapaxes(paths, 0, 1))
    reached = np.asarray(ev.errors.nearest[:n_paths])
    angles = np.asarray(sphere_angle(jnp.asarray(paths), jnp.asarray(goals[reached])[:, None],
                                     space_for(config.space, model.dim)))
    return plot.pose_paths(path, prepared.demos, prepared.lengths, np.asarray(ev.reproductions), paths, reached,
                           np.asarray(ev.errors.converged[:n_paths]), goals, angles, title=prepared.name)


def _write_pose_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps=None) -> list[Path]:
    ev = jax.device_get(first_run(evaluation, run))
    config = model.config
    written = [
        pose_paths_figure(plots_dir / "pose_paths.png", model, params, prepared, evaluation, run, steps=steps),
        plot.pose_errors(plots_dir / "pose_errors.png", np.asarray(ev.errors.position_error),
                         np.asarray(ev.errors.angle_error), run_threshold(config, prepared), config.angle_threshold,
                         title=f"{prepared.name}: {len(ev.starts)} random start poses"),
    ]
    if logs:
        written.append(plot.losses(plots_dir / "losses.png", logs))
    return written


def _check_steps(steps: int | None) -> None:
    if steps is not None and steps < 0:
        raise ValueError(f"--steps {steps}: must be >= 0")


def _run_spec(run_dir, meta: dict, data_option: bool = True) -> str:
    """The data spec a run was trained on, from its config.json; a clear error where it names none
    (``data_option``: whether the command takes ``--data`` instead)."""
    if meta.get("data"):
        return meta["data"]
    fix = "pass --data SPEC to evaluate every run on that data" if data_option else "use mamp evaluate --data SPEC"
    if meta.get("specs"):  # a Table 1 cell kept with table1.py --save-params: one block of runs per dataset
        datasets = ", ".join(meta.get("datasets", meta["specs"]))
        raise ValueError(f"run {run_dir}: a Table 1 cell (runs over {datasets}, dataset-major) names no single "
                         f"data spec; pass --dataset NAME to take one dataset's runs, or {fix}; for a "
                         f"stacked_condor cell, experiments/stacked_traps.py CELL --run R explains its traps")
    raise ValueError(f"run {run_dir}: config.json names no data; {fix}")


def _safe_name(name: str) -> str:
    """``name`` as one folder name."""
    return re.sub(r"[^\w.+=-]", "_", name)


class CellSelection(NamedTuple):
    """One dataset's block of runs in a Table 1 cell: runs ``start .. stop - 1`` of its params."""

    name: str
    index: int  # in the cell's datasets
    start: int
    stop: int
    spec: str | None  # None where the cell's spec names a folder it does not record


def select_cell_dataset(run_dir, meta: dict, dataset: str) -> CellSelection:
    """The runs of ``dataset`` (a name from the cell's ``datasets``, or its index) in a Table 1 cell written by
    ``table1.py --save-params`` (runs dataset-major: run r belongs to dataset r // seeds)."""
    specs = meta.get("specs")
    if not specs:
        raise ValueError(f"--dataset {dataset}: run {run_dir} is not a Table 1 cell (its config.json lists no "
                         f"datasets); --dataset applies to folders written by table1.py --save-params")
    names = list(meta.get("datasets", specs))
    if dataset in names:
        index = names.index(dataset)
    elif dataset.lstrip("-").isdigit() and 0 <= int(dataset) < len(names):
        index = int(dataset)
    else:
        raise ValueError(f"--dataset {dataset}: run {run_dir} holds no such dataset (valid: "
                         f"{', '.join(names)}, or an index 0..{len(names) - 1})")
    seeds = int(meta.get("seeds", 1))
    spec = meta.get("resolved_specs", specs)[index]
    return CellSelection(names[index], index, index * seeds, (index + 1) * seeds, None if "{" in spec else spec)


def _cell_runs(run_dir, params, meta: dict, dataset: str | None, spec: str | None, data_option: bool = True):
    """``(params, spec, selection)``: the params and data spec a command works on, one dataset's block of a
    Table 1 cell when ``dataset`` is given (or when the cell holds one dataset and no ``spec`` is given)."""
    chosen = dataset
    if dataset is None and spec is None and len(meta.get("specs") or ()) == 1:
        dataset = "0"  # a one-dataset cell: its runs, on its data
    if dataset is None:
        return params, spec, None
    sel = select_cell_dataset(run_dir, meta, dataset)
    n_runs = int(np.shape(params.stats.x_min)[0])
    if sel.stop > n_runs:
        raise ValueError(f"--dataset {dataset}: run {run_dir} holds {n_runs} runs, fewer than its datasets x seeds "
                         f"({len(meta['specs'])} x {meta.get('seeds', 1)})")
    if spec is None and sel.spec is None:
        what = f"--dataset {chosen}" if chosen is not None else f"run {run_dir}"
        raise ValueError(f"{what}: the cell's spec {meta['specs'][sel.index]!r} names a folder the cell does not "
                         f"record (saved before table1.py kept resolved specs); "
                         + ("pass --data SPEC with that folder" if data_option else
                            "use mamp evaluate --dataset NAME --data SPEC with that folder"))
    params = jax.tree.map(lambda a: a[sel.start:sel.stop], params)
    return params, spec or sel.spec, sel


def evaluate_job(run_dir, *, spec: str | None = None, grid: int | None = None, steps: int | None = None,
                 out_file=None, dataset: str | None = None) -> dict:
    """Re-evaluates a saved run (optionally on other data) and writes the metrics JSON.

    ``dataset``: for a Table 1 cell (``table1.py --save-params``), the name or index of the dataset whose runs
    to evaluate, on that dataset's data unless ``spec`` is given."""
    if grid is not None and grid < 2:
        raise ValueError(f"--grid {grid}: need at least 2 points per axis")
    _check_steps(steps)
    if out_file is not None and Path(out_file).is_dir():
        raise ValueError(f"--out {out_file}: is a folder; give a file name, e.g. {Path(out_file) / 'evaluation.json'}")
    params, config, meta = load_run(run_dir)
    params, spec, selection = _cell_runs(run_dir, params, meta, dataset, spec)
    spec = spec or _run_spec(run_dir, meta)
    prepared = prepare_spec(spec, config)
    model = build_model(config, prepared.dataset.dim)
    if prepared.dataset.dim != np.asarray(params.stats.x_min).shape[-1]:
        raise ValueError(f"data {spec}: dimension {prepared.dataset.dim} does not match the run's "
                         f"{np.asarray(params.stats.x_min).shape[-1]}")
    check_run_size(config.replace(grid=grid or config.grid), int(np.shape(params.stats.x_min)[0]),
                   prepared.dataset.dim)
    warn_threshold(config, prepared)
    params = jax.tree.map(jnp.asarray, params)
    evaluation = evaluate_run(model, params, prepared, config, grid=grid, grid_steps=steps)
    metrics = summarize_any(evaluation)
    if isinstance(evaluation, Evaluation):
        metrics.update(workspace_scale(prepared.dataset, metrics))
    metrics.update(latent_entry(model, params, config))
    metrics["run"] = {"run_dir": str(run_dir), "data": spec, "name": prepared.name, "grid": grid or config.grid,
                      "grid_steps": config.grid_steps if steps is None else steps, **threshold_entry(config, prepared)}
    if selection is not None:
        metrics["run"].update(dataset=selection.name, runs=[selection.start, selection.stop])
    out_file = Path(out_file) if out_file else Path(run_dir) / "evaluation.json"
    jsonio.write(out_file, metrics, indent=2)
    return metrics


def plot_job(run_dir, *, seed: int | None = None, steps: int | None = None,
             dataset: str | None = None) -> list[Path]:
    """Redraws the figures of a saved run from its checkpoint and data.

    A run trained with ``--seeds N`` holds N models (seeds ``seed .. seed + N - 1`` of its config.json); the
    figures of ``train`` show the first. ``seed`` picks another, ``steps`` re-rolls the grid (or the random
    starts) with that many Euler steps instead of the config's ``grid_steps``. Either writes the figures under
    ``RUN/plots/seed<K>[_steps<S>]/`` and leaves the training figures as they are. ``dataset`` picks one
    dataset's runs of a Table 1 cell (see :func:`select_cell_dataset`), drawn under ``RUN/plots/<NAME>/``.
    """
    params, config, meta = load_run(run_dir)
    params, spec, selection = _cell_runs(run_dir, params, meta, dataset, None, data_option=False)
    first_seed = int(meta.get("seed", 0))
    n_seeds = np.shape(params.stats.x_min)[0]  # saved params always carry the leading run axis
    if seed is not None and not first_seed <= seed < first_seed + n_seeds:
        raise ValueError(f"--seed {seed}: run {run_dir} holds seeds {first_seed}..{first_seed + n_seeds - 1}")
    _check_steps(steps)
    prepared = prepare_spec(spec or _run_spec(run_dir, meta, data_option=False), config)
    model = build_model(config, prepared.dataset.dim)
    params = jax.tree.map(jnp.asarray, params)
    evaluation = evaluate_run(model, params, prepared, config, grid_steps=steps)
    if selection is not None and len(meta["specs"]) > 1:  # one dataset of several: never the cell's own figures
        subdir = _safe_name(selection.name) + ("" if seed is None else f"/seed{seed}") + (
            "" if steps is None else f"_steps{steps}")
        seed = first_seed if seed is None else seed
        return write_plots(run_dir, model, params, prepared, evaluation, None, run=seed - first_seed, subdir=subdir,
                           steps=steps)
    if seed is None and steps is None:
        logs = None
        losses_path = Path(run_dir) / "losses.npz"
        if losses_path.is_file():
            with np.load(losses_path) as f:
                logs = {k: f[k] for k in f.files}
        return write_plots(run_dir, model, params, prepared, evaluation, logs)
    seed = first_seed if seed is None else seed
    subdir = f"seed{seed}" + ("" if steps is None else f"_steps{steps}")
    return write_plots(run_dir, model, params, prepared, evaluation, None, run=seed - first_seed, subdir=subdir,
                       steps=steps)
