"""Many simulated iiwa arms driven by a learned field: one jitted control step, ``vmap`` over arms, ``lax.scan``
over time.

Control step (thesis section 4, "robot experiments"): the learned policy gives the next TCP position from the
measured one (in the box's frame: the box's measured displacement from its trained position is taken off
the input and added to the target, like the thesis' motion-capture set-up), that target ``x_d`` and the
grasp orientation go through one damped-least-squares IK step with the MJX Jacobian, and the joint command
is integrated by the controller itself (``q_cmd += dq``: sending the measured angles plus the increment
would let gravity sag win against the servos' finite stiffness). The servos then run ``substeps`` physics
steps. A grasp state machine per arm is array state: reach -> close the gripper once within ``reach_tol_mm``
of a handle -> lift -> hold. Scenarios: ``static``; ``perturbed`` (random start configurations and a push on
the wrist through ``xfrc_applied`` mid-motion); ``moving_target`` (the box slides on the table during the
motion, ``target_shift`` in a random direction per arm, as an operator moving it would).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import kinematics as kin
from .scene import GRASP_ROTATION, MM_PER_M, N_JOINTS, READY_QPOS, SceneConfig

SCENARIOS = ("static", "perturbed", "moving_target")
REACH, CLOSE, LIFT, HOLD = 0, 1, 2, 3


@dataclasses.dataclass(frozen=True)
class SimConfig:
    scenario: str = "static"
    arms: int = 64
    steps: int = 300  # control steps
    control_dt: float = 0.02  # s; the demonstrations' sample period (one model step per control step)
    reach_tol_mm: float = 10.0
    close_steps: int = 25
    lift_height: float = 0.1  # m
    lift_steps: int = 50
    ik_damping: float = 0.05
    sag_gain: float = 0.1  # per control step: low-pass gain of the servo-offset estimate
    sag_limit: float = 0.05  # m
    orientation_weight: float = 0.3
    start_noise: float = 0.5  # rad, perturbed: uniform joint offsets of the start configuration
    start_box_low: tuple[float, float, float] = (0.35, -0.35, 0.45)  # static: random start TCP positions (m)
    start_box_high: tuple[float, float, float] = (0.65, 0.35, 0.62)
    push_force: float = 30.0  # N on the wrist, perturbed
    push_window: tuple[int, int] = (40, 55)  # control steps of the push
    target_shift: float = 0.08  # m, moving_target: the box slides this far, in a random horizontal direction
    target_window: tuple[int, int] = (25, 125)  # control steps of the slide (minimum-jerk profile)
    singular_threshold: float = 0.01  # manipulability below this counts as near-singular
    seed: int = 0

    def __post_init__(self):
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario={self.scenario!r} (valid: {', '.join(SCENARIOS)})")
        if self.arms < 1 or self.steps < 1:
            raise ValueError(f"arms={self.arms}, steps={self.steps}: both must be >= 1")


class ArmState(NamedTuple):
    data: object  # mjx.Data
    q_cmd: jax.Array  # (7,) the controller's own joint command
    phase: jax.Array  # int: REACH, CLOSE, LIFT, HOLD
    phase_steps: jax.Array  # control steps spent in the phase
    handle: jax.Array  # int: the handle reached (-1: none yet)
    reach_step: jax.Array  # control step of the reach (-1: none)
    grasp_pos: jax.Array  # (3,) m, TCP position at the reach
    min_manip: jax.Array
    limit_hits: jax.Array  # control steps with a joint within 1 mrad of a limit
    sag: jax.Array  # (3,) m, low-passed servo offset (commanded - measured TCP), added to the IK target
    shift: jax.Array  # (3,) m, moving_target: this arm's box displacement


class Trace(NamedTuple):
    tcp: jax.Array  # (3,) m
    angle: jax.Array  # degrees between the TCP orientation and the grasp orientation
    phase: jax.Array
    box: jax.Array  # (3,) box centre, m


def substeps_of(model, config: SimConfig) -> int:
    n = round(config.control_dt / model.opt.timestep)
    if n < 1 or abs(n * model.opt.timestep - config.control_dt) > 1e-9:
        raise ValueError(f"control_dt={config.control_dt} is not a multiple of the timestep {model.opt.timestep}")
    return n


def make_simulation(model, policy: Callable, config: SimConfig, scene: SceneConfig | None = None):
    """``(init(key) -> ArmState, run(states) -> (states, traces))`` for one arm; ``vmap`` them over arms.

    ``policy(x_mm (3,)) -> next x_mm (3,)`` is the learned field's step in millimetres (the model's
    ``policy`` with its params closed over)."""
    scene = scene or SceneConfig()
    import mujoco
    from mujoco import mjx

    mx = mjx.put_model(model)
    arm = kin.arm_of(model)
    n_sub = substeps_of(model, config)
    base = mjx.make_data(mx)
    key_qpos = jnp.asarray(model.key("ready").qpos, jnp.float32)
    box_body = int(model.body("box").id)
    box_qpos = int(model.jnt_qposadr[model.joint("box_free").id])
    box_dof = int(model.jnt_dofadr[model.joint("box_free").id])
    wrist = int(model.body("link6").id)
    box0 = jnp.asarray(scene.box_center, jnp.float32)
    handles0 = jnp.asarray(scene.handle_positions(), jnp.float32)
    rot_d = jnp.asarray(GRASP_ROTATION, jnp.float32)
    travel = scene.finger_travel
    # Without contacts nothing holds the box up, and a moving target is moved by the scenario: the box is
    # then placed kinematically at every physics step (its measured offset still comes from the simulator).
    contacts = not (model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT))
    hold_box = (not contacts) or config.scenario == "moving_target"

    def init(key) -> ArmState:
        k_pos, k_q, k_shift = jax.random.split(key, 3)
        heading = jax.random.uniform(k_shift, (), minval=0.0, maxval=2 * jnp.pi)
        shift = config.target_shift * jnp.array([jnp.cos(heading), jnp.sin(heading), 0.0])
        data = base.replace(qpos=key_qpos)
        if config.scenario == "perturbed":
            noise = jax.random.uniform(k_q, (N_JOINTS,), minval=-1, maxval=1) * config.start_noise
            q0 = jnp.asarray(READY_QPOS) + noise
            q0 = jnp.clip(q0, arm.q_lower + 0.05, arm.q_upper - 0.05)
        else:
            start = jax.random.uniform(k_pos, (3,), minval=jnp.asarray(config.start_box_low),
                                       maxval=jnp.asarray(config.start_box_high))
            q0 = kin.solve_ik(mx, arm, data, jnp.asarray(READY_QPOS), start, rot_d, iterations=60)
        data = mjx.forward(mx, kin.with_arm(data, q0).replace(ctrl=jnp.concatenate([q0, jnp.array([travel])])))
        zero_i = jnp.zeros((), jnp.int32)
        return ArmState(data, q0, zero_i, zero_i, zero_i - 1, zero_i - 1, jnp.zeros(3), jnp.asarray(jnp.inf),
                        zero_i, jnp.zeros(3), shift)

    def box_offset(shift, step):
        """Where the scenario has moved the box at ``step`` (m): the arm's ``shift``, eased in over the window."""
        if config.scenario != "moving_target":
            return jnp.zeros(3)
        start, end = config.target_window
        u = jnp.clip((step - start) / (end - start), 0.0, 1.0)
        return shift * (10 * u**3 - 15 * u**4 + 6 * u**5)

    def control(state: ArmState, step):
        data = state.data
        d = kin.positions(mx, data)
        pos, rot = kin.tcp_pose(arm, d)
        jac = kin.tcp_jacobian(mx, arm, d)
        offset = d.xpos[box_body] - box0  # the box's measured displacement (motion capture)
        # Reach: the learned field in the box's frame. Lift: straight up from the grasp. Hold: stay.
        x_field = (policy((pos - offset) * MM_PER_M) / MM_PER_M) + offset
        lifted = jnp.where(state.phase == HOLD, 1.0, jnp.minimum(1.0, state.phase_steps / config.lift_steps))
        lift_target = state.grasp_pos + jnp.array([0.0, 0.0, config.lift_height]) * lifted
        x_d = jnp.where(state.phase == REACH, x_field, jnp.where(state.phase == CLOSE, state.grasp_pos, lift_target))
        # IK on the command itself (stable whatever the servos' lag), aimed past x_d by a low-passed estimate
        # of the servos' offset (commanded minus measured TCP), which cancels their gravity sag without the
        # wind-up of an integral on the measured error.
        d_cmd = kin.positions(mx, kin.with_arm(data, state.q_cmd))
        pos_cmd = kin.tcp_pose(arm, d_cmd)[0]
        sag = jnp.clip(state.sag + config.sag_gain * (pos_cmd - pos - state.sag), -config.sag_limit, config.sag_limit)
        q_cmd = kin.ik_step(mx, arm, d_cmd, state.q_cmd, x_d + sag, rot_d, config.ik_damping,
                            config.orientation_weight)
        grip = jnp.where(state.phase == REACH, travel, 0.0)

        handles = handles0 + offset
        distance = jnp.linalg.norm(handles - pos, axis=-1) * MM_PER_M
        nearest = jnp.argmin(distance)
        reached = (state.phase == REACH) & (distance[nearest] <= config.reach_tol_mm)
        steps_in = state.phase_steps + 1
        advance = reached | ((state.phase == CLOSE) & (steps_in >= config.close_steps)) | (
            (state.phase == LIFT) & (steps_in >= config.lift_steps))
        phase = jnp.where(advance, jnp.minimum(state.phase + 1, HOLD), state.phase)

        push = jnp.zeros((model.nbody, 6))
        if config.scenario == "perturbed":
            on = (step >= config.push_window[0]) & (step < config.push_window[1])
            push = push.at[wrist, 1].set(jnp.where(on, config.push_force, 0.0))
        data = data.replace(ctrl=jnp.concatenate([q_cmd, grip[None]]), xfrc_applied=push)
        box_now = box0 + box_offset(state.shift, step + 1)

        def physics_step(_, dd):
            if hold_box:  # placed by the scenario, not by physics: free joint set, velocity zeroed
                dd = dd.replace(qpos=dd.qpos.at[box_qpos:box_qpos + 3].set(box_now).at[box_qpos + 3:box_qpos + 7].set(
                    jnp.array([1.0, 0.0, 0.0, 0.0])), qvel=dd.qvel.at[box_dof:box_dof + 6].set(0.0))
            return mjx.step(mx, dd)

        data = jax.lax.fori_loop(0, n_sub, physics_step, data)

        q = data.qpos[:N_JOINTS]
        at_limit = jnp.any((q - arm.q_lower < 1e-3) | (arm.q_upper - q < 1e-3))
        new = ArmState(
            data, q_cmd, phase, jnp.where(advance, 0, steps_in),
            jnp.where(reached, nearest, state.handle), jnp.where(reached, step, state.reach_step),
            jnp.where(reached, pos, state.grasp_pos), jnp.minimum(state.min_manip, kin.manipulability(jac)),
            state.limit_hits + at_limit.astype(jnp.int32), sag, state.shift)
        cos = jnp.clip((jnp.trace(rot.T @ rot_d) - 1.0) / 2.0, -1.0, 1.0)
        return new, Trace(pos, jnp.degrees(jnp.arccos(cos)), state.phase, d.xpos[box_body])

    def run(state: ArmState):
        return jax.lax.scan(control, state, jnp.arange(config.steps))

    return init, run


class SimResult(NamedTuple):
    states: ArmState  # final states, batched over arms
    traces: Trace  # (steps, arms, ...): time first
    seconds: float
    compile_seconds: float


def simulate(model, policy: Callable, config: SimConfig, scene: SceneConfig | None = None) -> SimResult:
    """Runs ``config.arms`` arms for ``config.steps`` control steps as one compiled program."""
    scene = scene or SceneConfig()
    import time

    init, run = make_simulation(model, policy, config, scene)
    keys = jax.random.split(jax.random.key(config.seed), config.arms)
    program = jax.jit(lambda ks: jax.vmap(run)(jax.vmap(init)(ks)))
    start = time.perf_counter()
    compiled = program.lower(keys).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    states, traces = jax.block_until_ready(compiled(keys))
    traces = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), traces)
    return SimResult(states, traces, time.perf_counter() - start, compile_s)


def metrics(result: SimResult, config: SimConfig, model, scene: SceneConfig | None = None) -> dict:
    """``sim_metrics.json``'s content: success %, handles, reach times, errors, limit hits, NaNs, singularities."""
    scene = scene or SceneConfig()
    s = result.states
    reached = np.asarray(s.reach_step) >= 0
    handle = np.asarray(s.handle)
    tcp = np.asarray(result.traces.tcp)  # (steps, arms, 3)
    finite = np.isfinite(tcp).all(axis=(0, 2)) & np.isfinite(np.asarray(s.data.qpos)).all(axis=-1)
    handles = scene.handle_positions()
    box = np.asarray(result.traces.box)  # (steps, arms, 3)
    to_handles = tcp[:, :, None, :] - (handles[None, None] + (box - scene.box_center)[:, :, None, :])
    distance = np.min(np.linalg.norm(to_handles, axis=-1), axis=-1) * MM_PER_M  # (steps, arms)
    approaching = np.where(np.asarray(result.traces.phase) <= CLOSE, distance, np.inf)
    # The grasp error: the closest approach to a handle before the lift, and the orientation error there.
    at = np.argmin(approaching, axis=0)
    grasp_err = approaching[at, np.arange(tcp.shape[1])]
    grasp_angle = np.asarray(result.traces.angle)[at, np.arange(tcp.shape[1])]
    # Lifted: the box's centre ends at least 2 cm above its resting height, held between the fingers (grasped
    # by one handle the box tilts about its far edge, so its centre rises less than the hand).
    holding = np.asarray(s.data.qpos[:, N_JOINTS]) > 1e-3
    lifted = ((box[-1, :, 2] - scene.box_center[2]) > 0.02) & holding
    reach_time = np.where(reached, np.asarray(s.reach_step) * config.control_dt, np.nan)
    manip = np.asarray(s.min_manip)
    arm_steps = config.arms * config.steps * substeps_of(model, config)
    return {
        "scenario": config.scenario, "arms": config.arms, "control_steps": config.steps,
        "control_dt": config.control_dt, "reach_tol_mm": config.reach_tol_mm,
        "success_pct": float(100 * np.mean(reached & finite)),
        "handle_counts": [int(np.sum(reached & (handle == h))) for h in range(len(handles))],
        "reach_time_s_median": float(np.nanmedian(reach_time)) if reached.any() else None,
        "reach_time_s_max": float(np.nanmax(reach_time)) if reached.any() else None,
        "grasp_position_error_mm_median": float(np.median(grasp_err[finite])) if finite.any() else None,
        "grasp_position_error_mm_max": float(np.max(grasp_err[finite])) if finite.any() else None,
        "grasp_orientation_error_deg_median": float(np.median(grasp_angle[finite])) if finite.any() else None,
        "lifted_pct": float(100 * np.mean(lifted & finite)),
        "joint_limit_hit_arms": int(np.sum(np.asarray(s.limit_hits) > 0)),
        "nan_arms": int(np.sum(~finite)),
        "min_manipulability": float(np.nanmin(manip)),
        "near_singular_arms": int(np.sum(manip < config.singular_threshold)),
        "simulate_seconds": result.seconds, "compile_seconds": result.compile_seconds,
        "arm_steps_per_second": arm_steps / result.seconds,
        "device": jax.devices()[0].platform,
    }
