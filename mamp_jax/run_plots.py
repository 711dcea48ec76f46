"""The figures of a run (``RUN/plots/``): demonstrations, reproductions, grid basins and the learned field; the
contour and pose methods' own figures."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import plot
from .evaluate import Evaluation
from .model import Model, Params, goals_data_units, stepper
from .prepared import Prepared
from .run_metrics import first_run, run_threshold


def field_on_grid(model: Model, params: Params, bounds, n: int = 60):
    """``(xs, ys, velocity (n, n, 2))`` of a 2-D model on an ``n x n`` grid over ``bounds`` (data units)."""
    lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
    xs = np.linspace(lo[0], hi[0], n)
    ys = np.linspace(lo[1], hi[1], n)
    X, Y = np.meshgrid(xs, ys)
    points = jnp.asarray(np.stack([X, Y], -1), jnp.float32)
    velocity = jax.jit(model.velocity)(params, points)
    return xs, ys, np.asarray(velocity)


def write_plots(out_dir, model: Model, params: Params, prepared: Prepared, evaluation: Evaluation,
                logs: dict | None = None, run: int = 0, subdir: str | None = None,
                steps: int | None = None, plots_dir=None) -> list[Path]:
    """Writes the standard figures of run ``run`` (seed index) under ``out_dir/plots`` (``/subdir`` if given),
    or into ``plots_dir`` if given.

    ``steps``: the Euler steps the evaluation was rolled for, when not the config's ``grid_steps`` (the pose
    figure rolls its paths again and must match)."""
    from .methods.evaluation import evaluator  # which figures: the method's (it imports this module)

    plots_dir = Path(plots_dir) if plots_dir is not None else Path(out_dir) / "plots" / (subdir or "")
    return evaluator(model.config).write_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps)


def write_grid_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps=None) -> list[Path]:
    """The figures of a grid evaluation: demonstrations, reproductions, grid basins, the field (2-D), losses."""
    p = first_run(params, run)
    ev = jax.device_get(first_run(evaluation, run))
    goals = np.asarray(goals_data_units(p.stats))
    bounds = (np.asarray(p.stats.x_min), np.asarray(p.stats.x_max))
    demos, lengths, unit = prepared.demos, prepared.lengths, prepared.unit
    grid = tuple(None if a is None else np.asarray(a) for a in (
        ev.grid.starts, ev.grid.ends, ev.grid.nearest_goal, ev.grid.spurious, ev.grid.still_moving, ev.grid.at_edge,
        ev.grid.at_displaced_goal))
    reproduced = np.asarray(ev.reproductions)
    written = [
        plot.demonstrations(plots_dir / "demonstrations.png", demos, lengths, goals, bounds,
                            title=f"{prepared.name}: demonstrations", unit=unit),
        plot.reproductions(plots_dir / "reproductions.png", demos, lengths, reproduced, goals,
                           bounds, title=f"{prepared.name}: reproductions", unit=unit),
        plot.basins(plots_dir / "grid_basins.png", *grid[:4], goals, bounds, title=f"{prepared.name}: grid",
                    still_moving=grid[4], at_edge=grid[5], at_displaced_goal=grid[6], unit=unit),
    ]
    if model.dim == 2:
        xs, ys, vel = field_on_grid(model, p, bounds)
        written.append(plot.vector_field(plots_dir / "vector_field.png", xs, ys, vel, demos, lengths, goals, bounds,
                                         title=f"{prepared.name}: learned vector field", unit=unit))
        rmse = float(np.mean(np.asarray(ev.rmse)))
        written.append(plot.summary(plots_dir / "summary.png", xs, ys, vel, demos, lengths, reproduced, goals, grid,
                                    bounds, unit=unit,
                                    title=f"{model.config.method} on {prepared.name}: {len(goals)} goals, "
                                          f"reproduction RMSE {rmse:.3g} {unit}"))
    if logs:
        written.append(plot.losses(plots_dir / "losses.png", logs))
    return written


def write_contour_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps=None) -> list[Path]:
    """The figures of a contour evaluation: the field with the contour and the grid ends, losses."""
    from .data.types import denormalize as to_data

    p = first_run(params, run)
    ev = jax.device_get(first_run(evaluation, run))
    s = p.stats
    bounds = (np.asarray(s.x_min), np.asarray(s.x_max))
    contour = np.asarray(goals_data_units(s))
    negatives = np.asarray(to_data(prepared.contour.negatives, s.x_min, s.x_max))
    latent = np.asarray(jax.jit(model.encode_normalized)(p, s.goals))
    xs, ys, vel = field_on_grid(model, p, bounds)
    covered = np.asarray(ev.covered_distance) <= float(np.asarray(ev.coverage_radius))
    written = [plot.contour_figure(plots_dir / "contour_field.png", xs, ys, vel, contour,
                                   np.asarray(prepared.contour.theta), negatives, np.asarray(ev.converged_ends),
                                   np.asarray(ev.converged_spurious), latent, bounds,
                                   title=f"{prepared.name}: learned field, grid ends where they stop",
                                   demos=prepared.demos, lengths=prepared.lengths,
                                   arc_fraction=np.asarray(ev.arc_fraction), covered=covered, unit=prepared.unit)]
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
    paths = to_data(jax.jit(lambda q, z: rollout(stepper(model, q), z, n_steps))(p, z0),
                    s.x_min, s.x_max)
    paths = np.asarray(jnp.swapaxes(paths, 0, 1))
    reached = np.asarray(ev.errors.nearest[:n_paths])
    angles = np.asarray(sphere_angle(jnp.asarray(paths), jnp.asarray(goals[reached])[:, None],
                                     space_for(config.space, model.dim)))
    return plot.pose_paths(path, prepared.demos, prepared.lengths, np.asarray(ev.reproductions), paths, reached,
                           np.asarray(ev.errors.converged[:n_paths]), goals, angles, title=prepared.name,
                           unit=prepared.unit)


def write_pose_plots(plots_dir, model, params, prepared, evaluation, logs, run, steps=None) -> list[Path]:
    """The figures of a pose evaluation: paths from random start poses, their errors, losses."""
    ev = jax.device_get(first_run(evaluation, run))
    config = model.config
    written = [
        pose_paths_figure(plots_dir / "pose_paths.png", model, params, prepared, evaluation, run, steps=steps),
        plot.pose_errors(plots_dir / "pose_errors.png", np.asarray(ev.errors.position_error),
                         np.asarray(ev.errors.angle_error), run_threshold(config, prepared), config.angle_threshold,
                         title=f"{prepared.name}: {len(ev.starts)} random start poses", unit=prepared.unit),
    ]
    if logs:
        written.append(plot.losses(plots_dir / "losses.png", logs))
    return written


__all__ = ["field_on_grid", "pose_paths_figure", "write_contour_plots", "write_grid_plots", "write_plots",
           "write_pose_plots"]
