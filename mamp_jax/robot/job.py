"""``mamp simulate`` and ``mamp robot-demos``: the jobs behind the commands, with their figures."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .scene import MM_PER_M, SceneConfig

SIM_FLAG = "--xla_cpu_use_fusion_emitters=false"


def simulation_flags() -> None:
    """MJX on the CPU is ~100x slower with XLA's fusion emitters (jaxlib 0.10): switch them off for this
    process, before JAX compiles anything (the flag slows other JAX code, so only simulation jobs set it)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {SIM_FLAG}".strip()


def demos_job(out, n_per_handle: int = 5, n_points: int = 200, seed: int = 0) -> dict:
    """Records ``2 * n_per_handle`` demonstrations in simulation into ``out`` (see :mod:`.demos`) and draws them."""
    from . import demos
    from .scene import build_scene

    model = build_scene(contacts=False)
    config = demos.DemoConfig(demos_per_handle=n_per_handle, n_points=n_points, seed=seed)
    joints, poses, handle = demos.generate(model, config=config)
    demos.save(out, joints, poses, handle)
    paths_figure(Path(out) / "demos.png", [p[:, :3] / MM_PER_M for p in poses], SceneConfig(),
                 "recorded demonstrations")
    summary = {"demos": int(len(joints)), "points": int(n_points),
               "handles": [int(np.sum(handle == h)) for h in (0, 1)],
               "positions": str(Path(out) / "positions"), "poses": str(Path(out) / "poses"),
               "joints": str(Path(out) / "joints")}
    (Path(out) / "demos.json").write_text(json.dumps(summary, indent=2))
    return summary


def simulate_job(run_dir, arms: int, scenario: str, steps: int | None = None, out=None, contacts: bool = False,
                 seed: int = 0) -> dict:
    """Drives ``arms`` simulated arms with the position model of ``run_dir``; writes ``sim_metrics.json`` and
    the figures into ``out`` (default ``RUN/sim_SCENARIO``)."""
    from ..checkpoint import atomic_write, load_run
    from ..methods import build_model
    from ..pipeline import first_run
    from . import simulate as sim
    from .scene import build_scene

    params, config, _ = load_run(run_dir)
    params = first_run(params, 0)  # runs hold every seed on a leading axis: drive with the first
    dim = int(np.asarray(params.stats.x_min).shape[-1])
    if dim != 3:
        raise ValueError(f"run {run_dir}: a {dim}-D model; mamp simulate drives the TCP position with a 3-D "
                         "position model (train one on files:DEMOS/positions)")
    model = build_model(config, dim)
    sim_config = sim.SimConfig(scenario=scenario, arms=arms, seed=seed, **({"steps": steps} if steps else {}))
    mj_model = build_scene(contacts=contacts)
    result = sim.simulate(mj_model, lambda x: model.policy(params, x), sim_config)
    metrics = {**sim.metrics(result, sim_config, mj_model), "contacts": contacts, "run": str(run_dir)}
    out = Path(out or Path(run_dir) / f"sim_{scenario}")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "sim_metrics.json", json.dumps(metrics, indent=2))
    tcp = np.swapaxes(np.asarray(result.traces.tcp), 0, 1)  # (arms, steps, 3)
    reached = np.asarray(result.states.reach_step) >= 0
    paths_figure(out / "sim_paths.png", list(tcp[: min(arms, 200)]), SceneConfig(),
                 f"{scenario}: {metrics['success_pct']:.1f} % of {arms} arms reached a handle",
                 ok=list(reached[:200]))
    return metrics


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
