"""The grasping scene: MuJoCo Menagerie's KUKA iiwa 14, a table, a box with two handles, a two-finger gripper.

The robot is loaded through the ``mujoco_menagerie`` package exactly as a user online would
(``mujoco_menagerie.get("kuka_iiwa_14").spec("iiwa14")``; offline, ``MENAGERIE_ROOT`` names a local copy of
the Menagerie). Its PD position servos (``general`` actuators, kp 2000, kd 200), its ``implicitfast``
integrator and its collision spheres are kept as they are; the project adds, with :class:`mujoco.MjSpec`:

* a table in front of the robot and, on it, a box (free joint) with two horizontal handle bars on opposite
  sides (``y = +-``), held by posts at their ends, the two grasp targets (sites ``handle_0``, ``handle_1``);
* a gripper at ``attachment_site``: a palm and two fingers on slide joints, coupled by an equality so that one
  position actuator (``gripper``) opens and closes both; the site ``tcp`` between the finger tips is the
  tool centre point that the controller and the demonstrations use.

Collision filtering: the robot's spheres keep their geometry but collide with nothing (``contype =
conaffinity = 0``): the reaching motions never touch the table, and self-contacts cost 40x the simulation
speed. The fingers, the box, its handles, the table and the floor collide among themselves
(bit 2), so a grasp has real contacts; :func:`build_scene` with ``contacts=False`` switches contacts off
altogether for reaching-only runs.

Units: metres in the simulator; the demonstrations and learned models use millimetres
(:data:`MM_PER_M`).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

MM_PER_M = 1000.0
ROBOT = "kuka_iiwa_14"
N_JOINTS = 7
HANDLE_SITES = ("handle_0", "handle_1")
# The grasp orientation: tool z pointing down, fingers closing along world y (columns: tool x, y, z axes).
GRASP_ROTATION = np.diag([-1.0, 1.0, -1.0])
_ENV_BITS = 2


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Geometry of the scene (metres). The box centre is on the table, the handles ``handle_offset`` to
    either side of it along y, ``handle_height`` above the box centre."""

    table_center: tuple[float, float, float] = (0.55, 0.0, 0.1)
    table_half: tuple[float, float, float] = (0.3, 0.4, 0.1)
    box_half: tuple[float, float, float] = (0.06, 0.1, 0.06)
    box_mass: float = 0.4
    handle_offset: float = 0.17
    handle_height: float = 0.03
    handle_radius: float = 0.01
    handle_half_length: float = 0.05
    finger_travel: float = 0.03  # each finger's opening (m)
    gripper_kp: float = 2000.0

    @property
    def box_center(self) -> np.ndarray:
        top = self.table_center[2] + self.table_half[2]
        return np.array([self.table_center[0], self.table_center[1], top + self.box_half[2]])

    def handle_positions(self) -> np.ndarray:
        """``(2, 3)`` handle bar centres in the world at the box's initial position (metres)."""
        c = self.box_center
        return np.array([c + [0.0, s * self.handle_offset, self.handle_height] for s in (-1.0, 1.0)])


def menagerie_spec():
    """The iiwa 14 as a :class:`mujoco.MjSpec`, through ``mujoco_menagerie`` (``MENAGERIE_ROOT`` offline)."""
    import mujoco_menagerie

    try:
        return mujoco_menagerie.get(ROBOT).spec("iiwa14")
    except mujoco_menagerie.MenagerieError as e:
        root = os.environ.get("MENAGERIE_ROOT")
        hint = (f"MENAGERIE_ROOT={root} has no {ROBOT}/ folder" if root else
                "online, the package downloads it on first use; offline, set MENAGERIE_ROOT to a Menagerie checkout")
        raise RuntimeError(f"cannot load {ROBOT} from mujoco_menagerie: {e} ({hint})") from e


def build_spec(scene: SceneConfig | None = None):
    """The full scene as an editable :class:`mujoco.MjSpec` (see the module docstring)."""
    scene = scene or SceneConfig()
    import mujoco

    spec = menagerie_spec()
    for geom in spec.geoms:  # the robot's collision spheres: kept, filtered out of collisions
        geom.contype, geom.conaffinity = 0, 0
    env = dict(contype=_ENV_BITS, conaffinity=_ENV_BITS)
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.05], rgba=[0.3, 0.35, 0.4, 1], **env)
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(scene.table_center),
                   size=list(scene.table_half), rgba=[0.55, 0.4, 0.3, 1], **env)
    box = world.add_body(name="box", pos=list(scene.box_center))
    box.add_freejoint(name="box_free")
    box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(scene.box_half), mass=scene.box_mass,
                 rgba=[0.2, 0.5, 0.8, 1], friction=[1.0, 0.01, 0.001], **env)
    for i, side in enumerate((-1.0, 1.0)):
        y = side * scene.handle_offset
        bar = [0.0, y, scene.handle_height]
        box.add_geom(name=f"handle_{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                     fromto=[-scene.handle_half_length, y, scene.handle_height,
                             scene.handle_half_length, y, scene.handle_height],
                     size=[scene.handle_radius, 0, 0], mass=0.02, rgba=[0.9, 0.8, 0.2, 1], friction=[1.5, 0.01, 0.001],
                     **env)
        # Two posts join each bar's ends to the box's side, leaving its middle free for the fingers.
        post_y = side * (scene.box_half[1] + scene.handle_offset) / 2
        for j, end in enumerate((-1.0, 1.0)):
            box.add_geom(name=f"post_{i}_{j}", type=mujoco.mjtGeom.mjGEOM_BOX,
                         pos=[end * (scene.handle_half_length - 0.006), post_y, scene.handle_height],
                         size=[0.006, (scene.handle_offset - scene.box_half[1]) / 2, 0.006], mass=0.01,
                         rgba=[0.9, 0.8, 0.2, 1], **env)
        box.add_site(name=HANDLE_SITES[i], pos=bar, size=[0.006, 0, 0], rgba=[1, 0, 0, 1])
    _add_gripper(spec, scene, env)
    spec.add_key(name="ready", qpos=list(READY_QPOS) + [0.0, 0.0] + list(scene.box_center) + [1, 0, 0, 0],
                 ctrl=list(READY_QPOS) + [scene.finger_travel])
    return spec


def _add_gripper(spec, scene: SceneConfig, env: dict):
    import mujoco

    site = spec.site("attachment_site")
    palm = site.parent.add_body(name="gripper", pos=list(site.pos))
    palm.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, 0.01], size=[0.02, 0.055, 0.01],
                  mass=0.3, rgba=[0.2, 0.2, 0.2, 1], **env)
    for name, side in (("finger_l", 1.0), ("finger_r", -1.0)):
        finger = palm.add_body(name=name, pos=[0, side * 0.004, 0.02])
        finger.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, side, 0],
                         range=[0, scene.finger_travel], damping=5.0, armature=0.01)
        finger.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, side * 0.005, 0.035],
                        size=[0.012, 0.005, 0.035], mass=0.05, rgba=[0.15, 0.15, 0.15, 1], friction=[1.5, 0.01, 0.001],
                        **env)
    palm.add_site(name="tcp", pos=[0, 0, 0.07], size=[0.005, 0, 0], rgba=[0, 1, 0, 1])
    spec.add_equality(name="finger_coupling", type=mujoco.mjtEq.mjEQ_JOINT, name1="finger_r", name2="finger_l",
                      data=[0, 1, 0, 0, 0] + [0] * 7)
    spec.add_actuator(name="gripper", target="finger_l", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                      gainprm=[scene.gripper_kp] + [0] * 9, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                      biasprm=[0, -scene.gripper_kp, -10.0] + [0] * 7, ctrlrange=[0, scene.finger_travel],
                      ctrllimited=True, forcerange=[-40, 40], forcelimited=True)


# The TCP 0.5 m above the floor, 0.45 m in front of the base, tool pointing down (the scene's IK, rounded).
READY_QPOS = (0.0, 0.15, 0.0, -1.66, 0.0, 1.33, 0.0)


def build_scene(scene: SceneConfig | None = None, contacts: bool = True):
    """The compiled :class:`mujoco.MjModel` of the scene; ``contacts=False`` disables contact detection."""
    import mujoco

    model = build_spec(scene or SceneConfig()).compile()
    if not contacts:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model
