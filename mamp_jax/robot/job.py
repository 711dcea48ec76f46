"""``mamp simulate`` and ``mamp robot-demos``: the jobs behind the commands, with their figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import jsonio
from .scene import MM_PER_M, SceneConfig

SIM_FLAG = "--xla_cpu_use_fusion_emitters=false"


def simulation_flags() -> None:
    """MJX on the CPU is ~100x slower with XLA's fusion emitters (jaxlib 0.10): switch them off for this
    process, before JAX compiles anything (the flag slows other JAX code, so only simulation jobs set it)."""
    from importlib.metadata import version

    # XLA 0.11 (jaxlib 0.11.2 on the GPU machine) no longer knows the flag and aborts on it.
    if tuple(int(x) for x in version("jaxlib").split(".")[:2]) >= (0, 11):
        return
    from ..xla_options import add_xla_flags

    add_xla_flags([SIM_FLAG])


def demos_job(out, n_per_handle: int = 5, n_points: int = 200, seed: int = 0, joints_from: str | None = None) -> dict:
    """Records ``2 * n_per_handle`` demonstrations in simulation into ``out`` (see :mod:`.demos`) and draws them;
    with ``joints_from`` (a file, folder or glob of recorded joint trajectories ``(T, 7)`` radians), converts
    those instead, through the same forward kinematics."""
    from ..data.files import load_files
    from . import demos
    from .scene import build_scene

    model = build_scene(contacts=False)
    if joints_from is not None:
        joints = load_files(joints_from)
        try:
            poses = demos.joints_to_poses(model, list(joints))
        except ValueError as error:
            raise ValueError(f"{joints_from}: {error}") from None
        handles_mm = SceneConfig().handle_positions() * MM_PER_M
        handle = np.array([int(np.argmin(np.linalg.norm(handles_mm - p[-1, :3], axis=-1))) for p in poses])
        title = f"{len(joints)} recorded joint trajectories ({joints_from})"
    else:
        config = demos.DemoConfig(demos_per_handle=n_per_handle, n_points=n_points, seed=seed)
        joints, poses, handle = demos.generate(model, config=config)
        title = "recorded demonstrations"
    demos.save(out, joints, poses, handle)
    paths_figure(Path(out) / "demos.png", [p[:, :3] / MM_PER_M for p in poses], SceneConfig(), title)
    summary = {"demos": int(len(joints)), "points": [int(len(j)) for j in joints],
               "handles": [int(np.sum(handle == h)) for h in (0, 1)],
               "positions": str(Path(out) / "positions"), "poses": str(Path(out) / "poses"),
               "joints": str(Path(out) / "joints")}
    jsonio.write(Path(out) / "demos.json", summary, indent=2)
    return summary


def policy_of(run_dir):
    """The simulation policy (:func:`.simulate.position_policy` / :func:`.simulate.pose_policy`) of a trained
    3-D position model or 7-D pose model (``R3xS3``) in ``run_dir``, and its kind."""
    from ..checkpoint import load_run
    from ..methods import build_model
    from ..run_metrics import first_run
    from . import simulate as sim

    params, config, _ = load_run(run_dir)
    params = first_run(params, 0)  # runs hold every seed on a leading axis: drive with the first
    dim = int(np.asarray(params.stats.x_min).shape[-1])
    model = build_model(config, dim)
    step = lambda x: model.policy(params, x)
    if dim == 3:
        return sim.position_policy(step), "position"
    from ..manifolds import POSE, space_for

    if dim == 7 and space_for(config.space, dim).names == POSE.names:
        from ..model import goals_data_units

        return sim.pose_policy(step, np.asarray(goals_data_units(params.stats))), "pose"
    raise ValueError(f"run {run_dir}: a {dim}-D model in space {config.space!r}; mamp simulate drives the TCP with "
                     "a 3-D position model (train one on files:DEMOS/positions) or a 7-D R3xS3 pose model "
                     "(files:DEMOS/poses with --set space=R3xS3)")


def simulate_job(run_dir, arms: int, scenario: str, steps: int | None = None, out=None, contacts: bool = False,
                 seed: int = 0, frames: int = 4, arm_batch: int | None = None) -> dict:
    """Drives ``arms`` simulated arms with the position or pose model of ``run_dir``; writes
    ``sim_metrics.json``, the TCP paths (``sim_paths.png``) and rendered frames of ``frames`` arms
    (``sim_frames.png``) into ``out`` (default ``RUN/sim_SCENARIO``). ``arm_batch``: arms per compiled call
    (default: 128 on the CPU, all at once elsewhere)."""
    from . import simulate as sim
    from .scene import build_scene

    policy, kind = policy_of(run_dir)
    if arm_batch is None:  # see SimConfig.arm_batch
        import jax

        arm_batch = 128 if jax.default_backend() == "cpu" else 0
    sim_config = sim.SimConfig(scenario=scenario, arms=arms, seed=seed, arm_batch=arm_batch,
                               **({"steps": steps} if steps else {}))
    mj_model = build_scene(contacts=contacts)
    result = sim.simulate(mj_model, policy, sim_config)
    metrics = {**sim.metrics(result, sim_config, mj_model), "contacts": contacts, "policy": kind,
               "run": str(run_dir)}
    out = Path(out or Path(run_dir) / f"sim_{scenario}")
    out.mkdir(parents=True, exist_ok=True)
    jsonio.write(out / "sim_metrics.json", metrics, indent=2)
    tcp = np.swapaxes(np.asarray(result.traces.tcp), 0, 1)  # (arms, steps, 3)
    reached = np.asarray(result.states.reach_step) >= 0
    paths_figure(out / "sim_paths.png", list(tcp[: min(arms, 200)]), SceneConfig(),
                 f"{scenario}: {metrics['success_pct']:.1f} % of {arms} arms reached a handle",
                 ok=list(reached[:200]))
    if frames:
        frames_figure(out / "sim_frames.png", mj_model, result, sim_config, min(frames, arms))
    return metrics


def frame_times(reach_step: int, steps: int, config) -> np.ndarray:
    """Control steps worth a frame for one arm: the start, half-way to the handle, the gripper closed, the
    box lifted, back home; evenly spaced over the run for an arm that never reached a handle."""
    if reach_step < 0:
        return np.linspace(0, steps - 1, 5).round().astype(int)
    closed = reach_step + config.close_steps + 1  # the first step of the next phase
    events = [0, reach_step // 2, closed, closed + config.lift_steps, closed + config.lift_steps + config.home_steps]
    return np.minimum(events, steps - 1)


def frames_figure(path, mj_model, result, config, n_arms: int):
    """Rendered frames (collision spheres, table, box) of the first ``n_arms`` arms at their key moments."""
    from .render import render_frames
    from .simulate import PHASES

    qpos = np.swapaxes(np.asarray(result.traces.qpos[:, :n_arms]), 0, 1)  # (arms, steps, nq)
    phases = np.asarray(result.traces.phase)
    times = [frame_times(int(result.states.reach_step[a]), qpos.shape[1], config) for a in range(n_arms)]
    titles = [[f"arm {a}, t = {t * config.control_dt:.1f} s ({PHASES[int(phases[t, a])]})" for t in times[a]]
              for a in range(n_arms)]
    frames = np.stack([qpos[a, times[a]] for a in range(n_arms)])
    return render_frames(mj_model, frames, path, titles=titles)


def paths_figure(path, paths, scene: SceneConfig, title: str, ok=None):
    """TCP paths (metres) over the scene: a 3-D view and a top view, handles as stars, failures in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import save_figure

    handles = scene.handle_positions()
    fig = plt.figure(figsize=(11, 5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    c, h = np.asarray(scene.table_center), np.asarray(scene.table_half)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * h[:2] + c[:2]
    top.fill(corners[:, 0], corners[:, 1], color="0.85", label="table")
    b, bh = scene.box_center, np.asarray(scene.box_half)
    box = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * bh[:2] + b[:2]
    top.fill(box[:, 0], box[:, 1], color="tab:blue", alpha=0.4, label="box")
    for i, p in enumerate(paths):
        color = "tab:gray" if ok is None or ok[i] else "tab:red"
        ax3.plot(*np.asarray(p).T, color=color, lw=0.6, alpha=0.7)
        top.plot(np.asarray(p)[:, 0], np.asarray(p)[:, 1], color=color, lw=0.6, alpha=0.7)
        ax3.scatter(*np.asarray(p)[0], color="k", s=4)
    ax3.scatter(*handles.T, marker="*", s=160, color="gold", edgecolor="k", zorder=5)
    top.scatter(handles[:, 0], handles[:, 1], marker="*", s=160, color="gold", edgecolor="k", zorder=5, label="handles")
    ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    top.set(xlabel="x (m)", ylabel="y (m)", aspect="equal", title="top view")
    top.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
