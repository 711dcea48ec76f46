"""The robot: the iiwa scene from mujoco_menagerie, the grasp's frame times, the simulation's input checks.

The MJX simulation itself (kinematics, recorded demonstrations, the closed loop) is checked in its own process
by tests/integration/test_robot_simulation.py (slow).
"""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from mamp_jax.robot import scene as scene_mod  # noqa: E402


def test_scene_keeps_the_menagerie_robot_and_adds_the_task():
    model = scene_mod.build_scene()
    assert model.nu == 8 and model.actuator("gripper").trntype == mujoco.mjtTrn.mjTRN_JOINT
    np.testing.assert_allclose(model.actuator_gainprm[:7, 0], 2000.0)  # the iiwa's own PD servos
    np.testing.assert_allclose(model.actuator_biasprm[:7, 1:3], [[-2000.0, -200.0]] * 7)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    robot_bodies = {model.body(f"link{i}").id for i in range(1, 8)} | {model.body("base").id}
    spheres = [g for g in range(model.ngeom) if model.geom_bodyid[g] in robot_bodies
               and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    assert len(spheres) > 40 and all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 for g in spheres)
    assert model.geom_contype[model.geom("finger_l").id] & model.geom_conaffinity[model.geom("handle_0").id]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("ready").id)
    mujoco.mj_forward(model, data)
    expected = scene_mod.SceneConfig().handle_positions()
    np.testing.assert_allclose([data.site(s).xpos for s in scene_mod.HANDLE_SITES], expected, atol=1e-9)
    assert data.site("tcp").xpos[2] > expected[0, 2] + 0.1  # the ready pose is clear above the handles
    assert scene_mod.build_scene(contacts=False).opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT


def test_missing_menagerie_names_the_variable(tmp_path, monkeypatch):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(RuntimeError, match="MENAGERIE_ROOT"):
        scene_mod.menagerie_spec()


def test_frame_times_follow_the_grasp():
    from mamp_jax.robot.job import frame_times
    from mamp_jax.robot.simulate import SimConfig

    c = SimConfig()
    assert list(frame_times(100, 500, c)) == [0, 50, 126, 176, 251]
    assert list(frame_times(400, 500, c)) == [0, 200, 426, 476, 499]  # clipped to the run
    assert list(frame_times(-1, 101, c)) == [0, 25, 50, 75, 100]


def test_sim_config_rejects_unknown_scenario():
    from mamp_jax.robot.simulate import SimConfig

    with pytest.raises(ValueError, match="scenario='flying'"):
        SimConfig(scenario="flying")


def test_simulate_cli_names_a_bad_run_folder(tmp_path, capsys):
    from mamp_jax.cli import main

    assert main(["simulate", "--run", str(tmp_path / "missing"), "--arms", "2"]) == 2
    assert "no config.json" in capsys.readouterr().err
