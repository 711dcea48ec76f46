"""Simulated iiwa arm-steps per second against the number of arms: MJX (jit + vmap + scan) and, as the
reference, MuJoCo's own batched C simulator (``mujoco.rollout``, all cores) on the same scene.

Usage: ``python benchmarks/mjx_arms.py [--arms 1,16,128,1024] [--steps 200] [--contacts 0|1] [--reference 1]``.
The arms hold the ready pose under their servos (the physics cost does not depend on the motion); compile
time is reported apart. Prints one JSON row per (simulator, arms) and appends it to
``benchmarks/results.jsonl``; the curated table is in ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import time

from mamp_jax.robot.job import simulation_flags

simulation_flags()  # before JAX starts (MJX on the CPU, see mamp_jax.robot.job)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import report  # noqa: E402


def mjx_rate(model, n_arms: int, steps: int, repeats: int = 2) -> dict:
    from mujoco import mjx

    mx = mjx.put_model(model)
    ready = model.key("ready")
    data = mjx.make_data(mx).replace(qpos=jnp.asarray(ready.qpos), ctrl=jnp.asarray(ready.ctrl))
    noise = jax.random.uniform(jax.random.key(0), (n_arms, 7), minval=-0.05, maxval=0.05)

    def one(dq):
        d = data.replace(qpos=data.qpos.at[:7].add(dq))
        d = jax.lax.fori_loop(0, steps, lambda _, dd: mjx.step(mx, dd), d)
        return d.qpos

    program = jax.jit(jax.vmap(one))
    start = time.perf_counter()
    compiled = program.lower(noise).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(noise))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(compiled(noise))
        best = min(best, time.perf_counter() - start)
    return {"arm_steps_per_second": n_arms * steps / best, "seconds": best, "compile_seconds": compile_s,
            "finite": bool(np.isfinite(np.asarray(out)).all())}


def rollout_rate(model, n_arms: int, steps: int, repeats: int = 2) -> dict:
    import mujoco
    from mujoco import rollout

    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(model) for _ in range(threads)]
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("ready").id)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state, spec)
    states = np.tile(state, (n_arms, 1))
    control = np.tile(model.key("ready").ctrl, (n_arms, steps, 1))
    best = np.inf
    for _ in range(repeats + 1):
        start = time.perf_counter()
        out, _ = rollout.rollout(model, datas, states, control, persistent_pool=True)
        best = min(best, time.perf_counter() - start)
    return {"arm_steps_per_second": n_arms * steps / best, "seconds": best, "threads": threads,
            "finite": bool(np.isfinite(out).all())}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--arms", default="1,16,128,1024")
    ap.add_argument("--steps", type=int, default=200, help="physics steps per arm")
    ap.add_argument("--contacts", type=int, choices=(0, 1), default=0)
    ap.add_argument("--reference", type=int, choices=(0, 1), default=1, help="also time mujoco.rollout")
    args = ap.parse_args()
    from mamp_jax.robot.scene import build_scene

    model = build_scene(contacts=bool(args.contacts))
    for n in [int(a) for a in args.arms.split(",") if a]:
        report("mjx_arms", {"simulator": "mjx", "arms": n, "steps": args.steps, "contacts": bool(args.contacts),
                            **mjx_rate(model, n, args.steps)})
        if args.reference:
            report("mjx_arms", {"simulator": "mujoco.rollout (C)", "arms": n, "steps": args.steps,
                                "contacts": bool(args.contacts), **rollout_rate(model, n, args.steps)})


if __name__ == "__main__":
    main()
