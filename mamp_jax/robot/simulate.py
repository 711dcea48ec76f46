"""Many simulated iiwa arms driven by a learned field: one jitted control step, ``vmap`` over arms, ``lax.scan``
over time.

Control step (thesis section 4, "robot experiments"): the learned policy gives the next TCP position from the
measured one (in the box's frame: the box's measured displacement from its trained position is taken off
the input and added to the target, like the thesis' motion-capture set-up); that target ``x_d`` and the
orientation (the pose model's, or the fixed grasp orientation for a position model) go through one
damped-least-squares IK step with the MJX Jacobian, and the joint command is integrated by the controller
itself (``q_cmd += dq``: sending the measured angles plus the increment would let gravity sag win against
the servos' finite stiffness), plus a gravity feed-forward ``qfrc_bias / kp`` so that the arm settles on the
command rather than below it. The servos then run ``substeps`` physics steps. A grasp state machine per
arm is array state: reach -> close the gripper once within ``reach_tol_mm`` of a handle (the field keeps
driving while the fingers close) -> lift -> return home with the box -> done. Scenarios: ``static``;
``perturbed`` (random start configurations and a push on the wrist through ``xfrc_applied`` mid-motion);
``moving_target`` (the box slides on the table during the motion, ``target_shift`` in a random direction
per arm, as an operator moving it would).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import kinematics as kin
from .scene import GRASP_ROTATION, MM_PER_M, N_JOINTS, READY_QPOS, SceneConfig

SCENARIOS = ("static", "perturbed", "moving_target")
REACH, CLOSE, LIFT, HOME, DONE = 0, 1, 2, 3, 4
PHASES = ("reach", "close", "lift", "home", "done")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    scenario: str = "static"
    arms: int = 64
    steps: int = 500  # control steps
    control_dt: float = 0.02  # s; the demonstrations' sample period (one model step per control step)
    reach_tol_mm: float = 10.0
    close_steps: int = 25
    lift_height: float = 0.1  # m
    lift_steps: int = 50
    home_steps: int = 75  # control steps of the way back to the home position, with the box
    home_position: tuple[float, float, float] | None = None  # m; None: the TCP at the ready configuration
    home_tol_mm: float = 20.0
    ik_damping: float = 0.05
    gravity_feedforward: bool = True  # add qfrc_bias / kp to the servo set-points
    orientation_weight: float = 0.3
    start_noise: float = 0.5  # rad, perturbed: uniform joint offsets of the start configuration
    start_box_low: tuple[float, float, float] = (0.35, -0.35, 0.45)  # static: random start TCP positions (m)
    start_box_high: tuple[float, float, float] = (0.65, 0.35, 0.62)
    start_tilt_deg: float = 20.0  # static: start orientations tilted from the grasp orientation by up to this
    push_force: float = 30.0  # N on the wrist, perturbed
    push_window: tuple[int, int] = (40, 55)  # control steps of the push
    target_shift: float = 0.08  # m, moving_target: the box slides this far, in a random horizontal direction
    target_window: tuple[int, int] = (25, 125)  # control steps of the slide (minimum-jerk profile)
    singular_threshold: float = 0.01  # manipulability below this counts as near-singular
    # Arms per compiled call (0: all in one). On the 2-core CPU (jaxlib 0.10) one call of 256 or more arms
    # stalled in block_until_ready with every thread idle; 128 at a time ran.
    arm_batch: int = 0
    seed: int = 0

    def __post_init__(self):
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario={self.scenario!r} (valid: {', '.join(SCENARIOS)})")
        if self.arms < 1 or self.steps < 1 or self.arm_batch < 0:
            raise ValueError(f"arms={self.arms}, steps={self.steps}, arm_batch={self.arm_batch}: arms and steps "
                             "must be >= 1, arm_batch >= 0")


class ArmState(NamedTuple):
    data: object  # mjx.Data
    q_cmd: jax.Array  # (7,) the controller's own joint command
    phase: jax.Array  # int: REACH, CLOSE, LIFT, HOME, DONE
    phase_steps: jax.Array  # control steps spent in the phase
    handle: jax.Array  # int: the handle reached (-1: none yet)
    reach_step: jax.Array  # control step of the reach (-1: none)
    grasp_pos: jax.Array  # (3,) m, TCP position once the gripper has closed (where the lift starts)
    grasp_error: jax.Array  # (2,) TCP position (mm) and orientation (deg) error to the handle once closed; NaN before
    min_manip: jax.Array
    limit_hits: jax.Array  # control steps with a joint within 1 mrad of a limit
    shift: jax.Array  # (3,) m, moving_target: this arm's box displacement


class Trace(NamedTuple):
    tcp: jax.Array  # (3,) m
    angle: jax.Array  # degrees between the TCP orientation and the grasp orientation
    phase: jax.Array
    box: jax.Array  # (3,) box centre, m
    qpos: jax.Array  # (nq,) the whole configuration (arm, fingers, box), for rendered frames


def position_policy(step: Callable) -> Callable:
    """The simulation's policy from a position model's step ``x_mm (3,) -> next x_mm (3,)``: the orientation
    target is the fixed grasp orientation."""
    rot_d = jnp.asarray(GRASP_ROTATION, jnp.float32)
    return lambda x, rot: (step(x), rot_d)


def pose_policy(step: Callable, goals) -> Callable:
    """The simulation's policy from a pose model's step ``(x_mm, q) (7,) -> next (7,)`` (unit quaternion
    ``(w, x, y, z)``): the measured rotation goes in as the quaternion of the sign the goals' quaternions
    have (``goals (n_goals, 7)``), the model's next orientation comes out as the rotation target."""
    from ..manifolds import POSE, canonical_quaternions, matrix_from_quat, quat_from_matrix

    goals = jnp.asarray(goals, jnp.float32)

    def policy(x, rot):
        state = canonical_quaternions(jnp.concatenate([x, quat_from_matrix(rot)]), goals, POSE)
        nxt = step(state)
        return nxt[:3], matrix_from_quat(nxt[3:])

    return policy


def _tilted(key, rotation, max_deg: float):
    """``rotation`` turned about a random axis by a random angle of up to ``max_deg`` degrees."""
    from ..manifolds import matrix_from_quat, normalize

    k_axis, k_angle = jax.random.split(key)
    axis = normalize(jax.random.normal(k_axis, (3,)))
    half = 0.5 * jnp.radians(max_deg) * jax.random.uniform(k_angle, ())
    return matrix_from_quat(jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * axis])) @ rotation


def _min_jerk(u):
    """The minimum-jerk profile ``10 u^3 - 15 u^4 + 6 u^5`` of ``u`` in [0, 1]."""
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def home_position(model) -> np.ndarray:
    """``(3,)`` m: the TCP at the model's ``ready`` keyframe, where arms return with the box."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = model.key("ready").qpos
    mujoco.mj_kinematics(model, data)
    return data.site("tcp").xpos.copy()


def substeps_of(model, config: SimConfig) -> int:
    n = round(config.control_dt / model.opt.timestep)
    if n < 1 or abs(n * model.opt.timestep - config.control_dt) > 1e-9:
        raise ValueError(f"control_dt={config.control_dt} is not a multiple of the timestep {model.opt.timestep}")
    return n


def make_simulation(model, policy: Callable, config: SimConfig, scene: SceneConfig | None = None):
    """``(init(key) -> ArmState, run(states) -> (states, traces))`` for one arm; ``vmap`` them over arms.

    ``policy(x_mm (3,), rot (3, 3)) -> (next x_mm (3,), desired rot (3, 3))`` is the learned field's step
    from the measured TCP pose, in millimetres (see :func:`position_policy` and :func:`pose_policy`)."""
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
    kp = jnp.asarray(model.actuator_gainprm[:N_JOINTS, 0], jnp.float32)  # the arm's position-servo gains
    home = jnp.asarray(config.home_position if config.home_position is not None else home_position(model), jnp.float32)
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
            q0 = kin.solve_ik(mx, arm, data, jnp.asarray(READY_QPOS), start, _tilted(k_q, rot_d, config.start_tilt_deg),
                              iterations=60)
        data = mjx.forward(mx, kin.with_arm(data, q0).replace(ctrl=jnp.concatenate([q0, jnp.array([travel])])))
        zero_i = jnp.zeros((), jnp.int32)
        return ArmState(data, q0, zero_i, zero_i, zero_i - 1, zero_i - 1, jnp.zeros(3), jnp.full(2, jnp.nan),
                        jnp.asarray(jnp.inf), zero_i, shift)

    def box_offset(shift, step):
        """Where the scenario has moved the box at ``step`` (m): the arm's ``shift``, eased in over the window."""
        if config.scenario != "moving_target":
            return jnp.zeros(3)
        start, end = config.target_window
        u = jnp.clip((step - start) / (end - start), 0.0, 1.0)
        return shift * _min_jerk(u)

    def control(state: ArmState, step):
        data = state.data
        d = kin.positions(mx, data)
        pos, rot = kin.tcp_pose(arm, d)
        jac = kin.tcp_jacobian(mx, arm, d)
        offset = d.xpos[box_body] - box0  # the box's measured displacement (motion capture)
        # Reach and close: the learned field in the box's frame. Lift: straight up from the grasp. Home: back to
        # the home position along a minimum-jerk path. Done: stay.
        x_field, rot_field = policy((pos - offset) * MM_PER_M, rot)
        x_field = x_field / MM_PER_M + offset
        lifted = jnp.where(state.phase >= HOME, 1.0, jnp.minimum(1.0, state.phase_steps / config.lift_steps))
        up = jnp.array([0.0, 0.0, config.lift_height])
        lift_target = state.grasp_pos + up * lifted
        u = jnp.where(state.phase == DONE, 1.0, jnp.minimum(1.0, state.phase_steps / config.home_steps))
        home_target = state.grasp_pos + up + (home - state.grasp_pos - up) * _min_jerk(u)
        # The field's velocity at the measured TCP, Euler-integrated from the desired TCP (the command's own
        # pose): the servos lag the command by about kd / kp = 0.1 s, and a target placed one step ahead of the
        # *measured* TCP would slow the arm ~6x. IK runs on the command itself (stable whatever the lag); a
        # position servo settles where kp (ctrl - q) balances gravity, so the feed-forward qfrc_bias / kp puts
        # that point on the command. (An estimate of the offset from commanded minus measured TCP also picks
        # up the lag of a moving arm and overshot the handle by 2 cm; an integral on the error wound up.)
        d_cmd = kin.positions(mx, kin.with_arm(data, state.q_cmd))
        pos_cmd = kin.tcp_pose(arm, d_cmd)[0]
        driven = state.phase <= CLOSE
        x_d = jnp.where(driven, pos_cmd + (x_field - pos), jnp.where(state.phase == LIFT, lift_target, home_target))
        q_cmd = kin.ik_step(mx, arm, d_cmd, state.q_cmd, x_d, rot_field, config.ik_damping,
                            config.orientation_weight)
        feedforward = data.qfrc_bias[:N_JOINTS] / kp if config.gravity_feedforward else 0.0
        grip = jnp.where(state.phase == REACH, travel, 0.0)

        handles = handles0 + offset
        distance = jnp.linalg.norm(handles - pos, axis=-1) * MM_PER_M
        nearest = jnp.argmin(distance)
        reached = (state.phase == REACH) & (distance[nearest] <= config.reach_tol_mm)
        steps_in = state.phase_steps + 1
        closed = (state.phase == CLOSE) & (steps_in >= config.close_steps)
        advance = reached | closed | ((state.phase == LIFT) & (steps_in >= config.lift_steps)) | (
            (state.phase == HOME) & (steps_in >= config.home_steps))
        phase = jnp.where(advance, jnp.minimum(state.phase + 1, DONE), state.phase)
        # The grasp error: where the TCP is, relative to the handle it reached, once the fingers have closed.
        cos = jnp.clip((jnp.trace(rot.T @ rot_d) - 1.0) / 2.0, -1.0, 1.0)
        angle = jnp.degrees(jnp.arccos(cos))
        error_now = jnp.stack([distance[jnp.maximum(state.handle, 0)], angle])

        push = jnp.zeros((model.nbody, 6))
        if config.scenario == "perturbed":
            on = (step >= config.push_window[0]) & (step < config.push_window[1])
            push = push.at[wrist, 1].set(jnp.where(on, config.push_force, 0.0))
        data = data.replace(ctrl=jnp.concatenate([q_cmd + feedforward, grip[None]]), xfrc_applied=push)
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
            jnp.where(closed, pos, state.grasp_pos), jnp.where(closed, error_now, state.grasp_error),
            jnp.minimum(state.min_manip, kin.manipulability(jac)),
            state.limit_hits + at_limit.astype(jnp.int32), state.shift)
        return new, Trace(pos, angle, state.phase, d.xpos[box_body], state.data.qpos)

    def run(state: ArmState):
        return jax.lax.scan(control, state, jnp.arange(config.steps))

    return init, run


class SimResult(NamedTuple):
    states: ArmState  # final states, batched over arms
    traces: Trace  # (steps, arms, ...): time first
    seconds: float
    compile_seconds: float


class Simulator:
    """The compiled closed loop of one (model, policy, config, scene): calling it again, with other seeds or
    arm counts, reuses the compiled program (one compilation per arm-batch size, counted in ``compilations``).

    ``Simulator(model, policy, config)()`` runs ``config.arms`` arms for ``config.steps`` control steps, in
    batches of ``config.arm_batch`` arms (all at once when 0), the last batch padded.
    """

    def __init__(self, model, policy: Callable, config: SimConfig, scene: SceneConfig | None = None):
        self.config, self.scene = config, scene or SceneConfig()
        init, run = make_simulation(model, policy, config, self.scene)
        self._program = jax.jit(lambda ks: jax.vmap(run)(jax.vmap(init)(ks)))
        self._compiled: dict[int, Any] = {}
        self.compilations = 0

    def _executable(self, keys) -> tuple[Any, float]:
        """The compiled program for a batch of ``keys`` and the seconds its compilation took (0 if cached)."""
        import time

        batch = keys.shape[0]
        if batch in self._compiled:
            return self._compiled[batch], 0.0
        start = time.perf_counter()
        self._compiled[batch] = self._program.lower(keys).compile()
        self.compilations += 1
        return self._compiled[batch], time.perf_counter() - start

    def __call__(self, seed: int | None = None, arms: int | None = None) -> SimResult:
        import time

        seed = self.config.seed if seed is None else seed
        arms = self.config.arms if arms is None else arms
        keys = jax.random.split(jax.random.key(seed), arms)
        batch = min(self.config.arm_batch or arms, arms)
        n_batches = -(-arms // batch)
        padded = jnp.concatenate([keys, keys[: n_batches * batch - arms]])  # the last batch filled up
        compiled, compile_s = self._executable(padded[:batch])
        start = time.perf_counter()
        parts = [jax.block_until_ready(compiled(padded[i * batch:(i + 1) * batch])) for i in range(n_batches)]
        seconds = time.perf_counter() - start
        states, traces = jax.tree.map(lambda *a: jnp.concatenate(a)[:arms], *parts)
        traces = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), traces)
        return SimResult(states, traces, seconds, compile_s)


def simulate(model, policy: Callable, config: SimConfig, scene: SceneConfig | None = None) -> SimResult:
    """Runs ``config.arms`` arms for ``config.steps`` control steps (see :class:`Simulator`, which keeps the
    compiled program for further calls)."""
    return Simulator(model, policy, config, scene)()


def metrics(result: SimResult, config: SimConfig, model, scene: SceneConfig | None = None) -> dict:
    """``sim_metrics.json``'s content: success %, handles, reach times, final grasp errors, lift and return
    home, joint-limit hits, NaNs, singularities, throughput."""
    scene = scene or SceneConfig()
    s = result.states
    n_arms = config.arms
    reached = np.asarray(s.reach_step) >= 0
    handle = np.asarray(s.handle)
    tcp = np.asarray(result.traces.tcp)  # (steps, arms, 3)
    finite = np.isfinite(tcp).all(axis=(0, 2)) & np.isfinite(np.asarray(s.data.qpos)).all(axis=-1)
    handles = scene.handle_positions()
    box = np.asarray(result.traces.box)  # (steps, arms, 3)
    to_handles = tcp[:, :, None, :] - (handles[None, None] + (box - scene.box_center)[:, :, None, :])
    distance = np.min(np.linalg.norm(to_handles, axis=-1), axis=-1) * MM_PER_M  # (steps, arms)
    # Final pose error: once the fingers have closed (the pose the grasp is made in); for an arm that never
    # got there, at its last step.
    closed = np.isfinite(np.asarray(s.grasp_error)).all(axis=-1)
    final_pos = np.where(closed, np.asarray(s.grasp_error)[:, 0], distance[-1])
    final_angle = np.where(closed, np.asarray(s.grasp_error)[:, 1], np.asarray(result.traces.angle)[-1])
    # Lifted: the box's centre ends at least 2 cm above its resting height, held between the fingers (grasped
    # by one handle the box tilts about its far edge, so its centre rises less than the hand).
    holding = np.asarray(s.data.qpos[:, N_JOINTS]) > 1e-3
    lifted = ((box[-1, :, 2] - scene.box_center[2]) > 0.02) & holding
    home = np.asarray(config.home_position if config.home_position is not None else home_position(model))
    at_home = (np.asarray(s.phase) == DONE) & (np.linalg.norm(tcp[-1] - home, axis=-1) * MM_PER_M <= config.home_tol_mm)
    reach_time = np.where(reached, np.asarray(s.reach_step) * config.control_dt, np.nan)
    manip = np.asarray(s.min_manip)
    arm_steps = n_arms * config.steps * substeps_of(model, config)
    stat = lambda f, v: float(f(v[finite])) if finite.any() else None  # over the arms without NaN
    return {
        "scenario": config.scenario, "arms": n_arms, "control_steps": config.steps,
        "control_dt": config.control_dt, "reach_tol_mm": config.reach_tol_mm,
        "success_pct": float(100 * np.mean(reached & finite)),
        "handle_counts": [int(np.sum(reached & (handle == h))) for h in range(len(handles))],
        "reach_time_s_median": float(np.nanmedian(reach_time)) if reached.any() else None,
        "reach_time_s_max": float(np.nanmax(reach_time)) if reached.any() else None,
        "final_position_error_mm_median": stat(np.median, final_pos),
        "final_position_error_mm_max": stat(np.max, final_pos),
        "final_orientation_error_deg_median": stat(np.median, final_angle),
        "final_orientation_error_deg_max": stat(np.max, final_angle),
        "lifted_pct": float(100 * np.mean(lifted & finite)),
        "returned_home_pct": float(100 * np.mean(at_home & finite)),
        "phase_counts": {name: int(np.sum(np.asarray(s.phase) == i)) for i, name in enumerate(PHASES)},
        "joint_limit_hit_arms": int(np.sum(np.asarray(s.limit_hits) > 0)),
        "nan_arms": int(np.sum(~finite)),
        "min_manipulability": float(np.nanmin(manip)),
        "near_singular_arms": int(np.sum(manip < config.singular_threshold)),
        "simulate_seconds": result.seconds, "compile_seconds": result.compile_seconds,
        "arm_steps_per_second": arm_steps / result.seconds,
        "device": jax.devices()[0].platform,
    }
