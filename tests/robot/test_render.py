"""Rendered frames of the arms (mamp_jax.robot.render): both renderers, the automatic fallback, bad input."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from mamp_jax.robot import render  # noqa: E402
from mamp_jax.robot.scene import READY_QPOS, build_scene  # noqa: E402

W, H = 160, 120  # small panels: a few tenths of a second per frame


@pytest.fixture(scope="module")
def model():
    return build_scene(contacts=False)


@pytest.fixture(scope="module")
def two_poses(model):
    """``(2, nq)``: the ready pose, and the same with joint 2 moved by 1 rad."""
    ready = model.key("ready").qpos.copy()
    assert np.allclose(ready[:7], READY_QPOS)
    moved = ready.copy()
    moved[1] += 1.0
    return np.stack([ready, moved])


@pytest.fixture(scope="module")
def gl(model):
    """Skips when this machine cannot make an OpenGL context (the matplotlib fallback is then what runs)."""
    try:
        render.render_images(model, model.key("ready").qpos[None, None], width=16, height=16, renderer="mujoco")
    except RuntimeError as e:
        pytest.skip(f"no OpenGL context on this machine, the MuJoCo renderer cannot be tested: {e}")


def test_groups_are_the_menagerie_classes(model):
    """The robot's spheres are in the collision group, its meshes in the hidden visual group."""
    spheres = model.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE
    meshes = model.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    assert spheres.sum() > 30 and set(model.geom_group[spheres]) == {render.COLLISION_GROUP}
    assert meshes.any() and set(model.geom_group[meshes]) == {render.VISUAL_GROUP}
    for name in ("table", "box", "handle_0", "handle_1", "palm", "finger_l"):
        assert model.geom_group[model.geom(name).id] == render.SCENE_GROUP


@pytest.mark.parametrize("renderer", ["matplotlib", "mujoco"])
def test_png_panels_show_the_configuration(model, two_poses, renderer, request, tmp_path):
    if renderer == "mujoco":
        request.getfixturevalue("gl")
    rgba = model.geom_rgba.copy()
    frames = render.render_images(model, two_poses[None], width=W, height=H, renderer=renderer)
    assert frames.renderer == renderer and frames.images.shape == (1, 2, H, W, 3)
    assert frames.images.dtype == np.uint8
    for image in frames.images[0]:
        assert image.std() > 10.0  # not blank
    changed = np.abs(frames.images[0, 0].astype(int) - frames.images[0, 1]).sum(-1) > 30
    assert changed.mean() > 0.01  # the arm moved by 1 rad at joint 2: a visible part of the panel changes
    assert np.array_equal(model.geom_rgba, rgba)  # the caller's model keeps its colours

    import matplotlib.image

    pngs = []
    for i, q in enumerate(two_poses):
        path = render.render_frames(model, q[None, None], tmp_path / f"{i}.png", titles=[["same"]], width=W,
                                    height=H, renderer=renderer)
        pngs.append(matplotlib.image.imread(path))
    assert pngs[0].shape == pngs[1].shape and pngs[0].ndim == 3 and pngs[0].std() > 0
    assert np.abs(pngs[0] - pngs[1]).max() > 0.1  # same titles: the rendered panels reached the file


def test_mujoco_renders_the_spheres(model, two_poses, gl):
    """The pixels the motion changes are mostly the spheres' orange, and hiding the spheres changes the image."""
    images = render.render_images(model, two_poses[None], width=W, height=H, renderer="mujoco").images[0]
    a, b = images.astype(int)
    changed = np.abs(a - b).sum(-1) > 30
    # The spheres' shades (R, 0.4-0.6 R, 0.1-0.2 R), not the table's brown, the box's blue or the handles' yellow.
    orange = lambda im: (im[..., 0] > 60) & (im[..., 2] < 0.35 * im[..., 0]) & (im[..., 1] < 0.75 * im[..., 0])
    assert changed.mean() > 0.01
    assert (orange(a) | orange(b))[changed].mean() > 0.5, "the changed pixels are not the spheres' colour"
    hidden = render._display_model(model, W, H)
    hidden.geom_group[hidden.geom_group == render.COLLISION_GROUP] = render.VISUAL_GROUP
    without, _ = render._mujoco_images(hidden, two_poses[:1, None], W, H, render.camera_params())
    assert orange(a).mean() > 0.01 and orange(without[0, 0].astype(int)).mean() < 0.1 * orange(a).mean()


def test_auto_falls_back_to_matplotlib(model, two_poses, monkeypatch, tmp_path):
    def no_gl(*args):
        raise RuntimeError("no OpenGL context: test")

    monkeypatch.setattr(render, "_gl_renderer", no_gl)
    frames = render.render_images(model, two_poses[:1, None], width=W, height=H)
    assert frames.renderer == "matplotlib" and "test" in frames.note and frames.images.std() > 10.0
    with pytest.raises(RuntimeError, match="no OpenGL"):
        render.render_images(model, two_poses[:1, None], width=W, height=H, renderer="mujoco")
    headings, save_grid = [], render._save_grid

    def recording(images, titles, heading, path):
        headings.append(heading)
        return save_grid(images, titles, heading, path)

    monkeypatch.setattr(render, "_save_grid", recording)
    path = render.render_frames(model, two_poses[:1, None], tmp_path / "auto.png", width=W, height=H)
    assert path.exists() and "matplotlib 3-D fallback" in headings[0]


def test_frame_titles():
    assert render.frame_titles([3, 5], [0.0, 2.0]) == [["arm 3, t = 0.0 s", "arm 3, t = 2.0 s"],
                                                       ["arm 5, t = 0.0 s", "arm 5, t = 2.0 s"]]


def _nan(q):
    q = q.copy()
    q[0, 1, 3] = np.nan
    return q


@pytest.mark.parametrize("make, kwargs, match", [
    (lambda q: q[0], {}, "qpos must have shape .* rank 2"),
    (lambda q: q[..., :-1], {}, "qpos has last dimension 15"),
    (_nan, {}, "qpos has 1 non-finite .* arm 0, frame 1"),
    (lambda q: q[:, :0], {}, "qpos has shape .* no arms or no frames"),
    (lambda q: q, {"titles": [["a"]]}, "titles must have shape"),
    (lambda q: q, {"renderer": "povray"}, "renderer='povray'"),
    (lambda q: q, {"camera": {"zoom": 2}}, "camera has unknown keys"),
    (lambda q: q, {"width": 0}, "width=0"),
])
def test_bad_input(model, two_poses, tmp_path, make, kwargs, match):
    kwargs = {"renderer": "matplotlib"} | kwargs
    with pytest.raises(ValueError, match=match):
        render.render_frames(model, make(two_poses[None]), tmp_path / "bad.png", **kwargs)
    with pytest.raises(ValueError, match="must end in .png"):
        render.render_frames(model, two_poses[None], tmp_path / "bad.jpg")
    assert list(tmp_path.iterdir()) == []  # nothing written
