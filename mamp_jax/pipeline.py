"""End-to-end jobs used by the CLI and the experiments: data spec -> train -> evaluate -> files."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import jsonio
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
from .device import device_description
from .distributed import is_main_process
from .evaluate import Evaluation
from .methods import build_model
from .model import Model, Params
from .prepared import Prepared, prepare_spec
from .progress import Reporter, as_reporter, clock
from .run_cells import cell_runs, run_spec, safe_name
from .run_folder import RunFolder, check_out_dir, claim, give_back, release_previous, run_status
from .run_metrics import (
    announce_data,
    data_entry,
    evaluate_run,
    latent_entry,
    summarize_any,
    threshold_entry,
    warn_threshold,
    workspace_scale,
)
from .run_plots import write_plots
from .run_size import check_run_size
from .training import FitResult, NumericalFault, Progress, fit_method, seed_keys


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
    data: dict | None  # metrics.json's "data" entry (crossings, data notes), found once before training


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
    return _Job(config, spec, prepared, model, {"data": spec, "seed": seed, "n_seeds": n_seeds, **(extra_info or {})},
                data_entry(prepared, spec, config))


def train_job(config: Config, spec: str, out_dir, *, n_seeds: int = 1, seed: int = 0,
              progress: bool | Reporter = True, resume: Progress | None = None, devices=None,
              on_progress: Callable[[int, int], None] | None = None, overwrite: bool = False) -> dict:
    """Trains ``n_seeds`` models in one vmapped program (sharded over ``devices``, see
    :func:`~mamp_jax.training.fit`), evaluates them and writes the run folder ``out_dir``.

    Every check (data, config, sizes, the folder) runs before anything is written. A folder that holds a
    run is refused unless ``overwrite``; then that run is moved to ``out_dir.previous-<time>`` and removed
    once the new run has written its parameters (put back if the new one ends before its first chunk).

    Writes ``config.json`` first (``"status": "training"``), then, every ``config.checkpoint_every``
    iterations, ``train_state.npz`` (everything :func:`resume_job` needs); as soon as training ends,
    ``params.msgpack`` (leading seed axis) and ``losses.npz`` (status ``"evaluating"``); then
    ``metrics.json``, the plots under ``plots/`` and the status ``"complete"``. Every file is written
    atomically. On Ctrl-C the last finished chunk is checkpointed (status ``"interrupted"``) and
    :class:`RunInterrupted` is raised; on a NaN/inf the last good state stays checkpointed, ``fault.json``
    says where it happened (status ``"diverged"``) and :class:`~mamp_jax.training.NumericalFault` is raised.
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
                      progress: bool | Reporter, devices, on_progress) -> dict:
    reporter = as_reporter(progress)  # one display for the whole job: training, then the phases after it
    try:
        return _train_then_evaluate(job, folder, job_start, fresh=fresh, resume=resume, reporter=reporter,
                                    devices=devices, on_progress=on_progress)
    finally:
        reporter.close()


def _train_then_evaluate(job: _Job, folder: RunFolder, job_start: float, *, fresh: bool, resume: Progress | None,
                         reporter: Reporter, devices, on_progress) -> dict:
    config, prepared, run_info, out_dir = job.config, job.prepared, job.run_info, folder.path
    # Several processes (jax.distributed): all train and evaluate, process 0 alone writes the run folder.
    multi, main = jax.process_count() > 1, is_main_process()
    if main:
        announce_data(job.data, say=reporter.note)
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
                                       progress=reporter, desc=f"{config.method} {prepared.name}", resume=resume,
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
        reporter.phase("saving the parameters")
        save_run(out_dir, result.params, config, {**run_info, "status": "evaluating", "training": training})
        _save_losses(out_dir / "losses.npz", result.logs)
        (out_dir / TRAIN_STATE_FILE).unlink(missing_ok=True)
        release_previous(folder)
    return _evaluate_and_write(job, out_dir, result.params, result.logs, training, job_start, reporter)


def _evaluate_and_write(job: _Job, out_dir: Path, params: Params, logs: dict, training: dict,
                        job_start: float, reporter: Reporter) -> dict:
    """Evaluates trained ``params`` and writes ``metrics.json``, the figures and the status ``"complete"``."""
    config, prepared, model, run_info = job.config, job.prepared, job.model, job.run_info
    main = is_main_process()
    try:
        start = time.perf_counter()
        reporter.phase(_evaluation_phase(config, int(np.shape(params.stats.x_min)[0]), prepared.dataset.dim))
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
        if job.data is not None:
            metrics["data"] = job.data
        if isinstance(evaluation, Evaluation):
            metrics.update(workspace_scale(prepared.dataset, metrics))
        start = time.perf_counter()
        reporter.phase("checking the latent attractors")
        metrics.update(latent_entry(model, params, config))
        metrics["run"]["latent_check_seconds"] = time.perf_counter() - start
        if not main:
            return metrics
        start = time.perf_counter()
        reporter.phase(f"drawing the plots into {out_dir / 'plots'}")
        write_plots(out_dir, model, params, prepared, evaluation, logs)
        # Where a call's wall time went beyond training and evaluation (a seed sweep's files and figures).
        metrics["run"]["write_seconds"] = time.perf_counter() - start
        metrics["run"]["job_seconds"] = time.perf_counter() - job_start
        reporter.phase(f"writing {out_dir / 'metrics.json'}")
        jsonio.write(out_dir / "metrics.json", metrics, indent=2)
        write_meta(out_dir, config, {**run_info, "status": "complete", "training": training})
        reporter.note(f"done in {clock(time.perf_counter() - job_start)}: {out_dir}", always=False)
    except KeyboardInterrupt:
        if not main or jax.process_count() > 1:
            raise
        write_meta(out_dir, config, {**run_info, "status": "interrupted", "iterations_done": config.iterations,
                                     "training": training})
        raise RunInterrupted(f"interrupted after training, during the evaluation; the trained parameters are saved "
                             f"in {out_dir / PARAMS_FILE}", resumable=True, run_dir=out_dir) from None
    return metrics


def _evaluation_phase(config: Config, n_seeds: int, dim: int) -> str:
    """What the evaluation after training does, in a few words (the progress display's phase)."""
    models = f" {n_seeds} models" if n_seeds > 1 else ""
    starts = f"the {config.grid} x {config.grid} grid" if dim == 2 else "the start states"
    return f"evaluating{models}: {starts}, {config.grid_steps} steps"


def _last_chunk(config: Config, p: Progress) -> int:
    from .training import chunk_lengths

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


def resume_job(run_dir, *, progress: bool | Reporter = True, overrides: dict | None = None) -> dict:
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
        with as_reporter(progress) as reporter:
            return _evaluate_and_write(job, run_dir, jax.tree.map(jnp.asarray, params), logs, meta["training"],
                                       job_start, reporter)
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


def _check_steps(steps: int | None) -> None:
    if steps is not None and steps < 0:
        raise ValueError(f"--steps {steps}: must be >= 0")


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
    params, spec, selection = cell_runs(run_dir, params, meta, dataset, spec)
    spec = spec or run_spec(run_dir, meta)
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
             dataset: str | None = None, out_dir=None) -> list[Path]:
    """Redraws the figures of a saved run from its checkpoint and data.

    A run trained with ``--seeds N`` holds N models (seeds ``seed .. seed + N - 1`` of its config.json); the
    figures of ``train`` show the first. ``seed`` picks another, ``steps`` re-rolls the grid (or the random
    starts) with that many Euler steps instead of the config's ``grid_steps``. Either writes the figures under
    ``RUN/plots/seed<K>[_steps<S>]/`` and leaves the training figures as they are. ``dataset`` picks one
    dataset's runs of a Table 1 cell (see :func:`select_cell_dataset`), drawn under ``RUN/plots/<NAME>/``.
    ``out_dir``: write the figures there instead (a folder; made if missing).
    """
    if out_dir is not None and Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise ValueError(f"--out {out_dir}: exists and is not a folder")
    params, config, meta = load_run(run_dir)
    params, spec, selection = cell_runs(run_dir, params, meta, dataset, None, data_option=False)
    first_seed = int(meta.get("seed", 0))
    n_seeds = np.shape(params.stats.x_min)[0]  # saved params always carry the leading run axis
    if seed is not None and not first_seed <= seed < first_seed + n_seeds:
        raise ValueError(f"--seed {seed}: run {run_dir} holds seeds {first_seed}..{first_seed + n_seeds - 1}")
    _check_steps(steps)
    prepared = prepare_spec(spec or run_spec(run_dir, meta, data_option=False), config)
    model = build_model(config, prepared.dataset.dim)
    params = jax.tree.map(jnp.asarray, params)
    evaluation = evaluate_run(model, params, prepared, config, grid_steps=steps)
    if selection is not None and len(meta["specs"]) > 1:  # one dataset of several: never the cell's own figures
        subdir = safe_name(selection.name) + ("" if seed is None else f"/seed{seed}") + (
            "" if steps is None else f"_steps{steps}")
        seed = first_seed if seed is None else seed
        return write_plots(run_dir, model, params, prepared, evaluation, None, run=seed - first_seed, subdir=subdir,
                           steps=steps, plots_dir=out_dir)
    if seed is None and steps is None:
        logs = None
        losses_path = Path(run_dir) / "losses.npz"
        if losses_path.is_file():
            with np.load(losses_path) as f:
                logs = {k: f[k] for k in f.files}
        return write_plots(run_dir, model, params, prepared, evaluation, logs, plots_dir=out_dir)
    seed = first_seed if seed is None else seed
    subdir = f"seed{seed}" + ("" if steps is None else f"_steps{steps}")
    return write_plots(run_dir, model, params, prepared, evaluation, None, run=seed - first_seed, subdir=subdir,
                       steps=steps, plots_dir=out_dir)


__all__ = ["RunInterrupted", "evaluate_job", "plot_job", "resume_job", "train_job"]
