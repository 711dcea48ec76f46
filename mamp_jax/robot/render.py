"""Rendered frames of a few simulated arms: the iiwa's collision spheres, the table, the box with its two
handles and the gripper, as one image grid (rows = arms, columns = frames).

The Menagerie's visual meshes are placeholders in this project, so the robot is drawn by its collision
spheres: geom group :data:`COLLISION_GROUP` (3, the Menagerie's ``collision`` class) is shown, group
:data:`VISUAL_GROUP` (2, its ``visual`` class of meshes) is hidden, and the geoms the scene adds (floor,
table, box, handles and posts, palm and fingers) are in group :data:`SCENE_GROUP` (0).

Two renderers draw the same geoms from the same free camera:

* ``"mujoco"``: :class:`mujoco.Renderer`, offscreen OpenGL. The OpenGL backend is the one ``MUJOCO_GL``
  names; when it is unset on a Linux machine without a display, EGL (MuJoCo's default there, GLFW, needs a
  display, and its failed attempt leaves MuJoCo unable to make any context later in the process).
* ``"matplotlib"``: a 3-D drawing of each visible geom as shaded polygons (spheres, capsules, boxes, the
  floor), for machines where no OpenGL context can be made; the shapes' quads are
  :mod:`~mamp_jax.robot.render_geometry`'s.

``renderer="auto"`` tries the first and falls back to the second; the figure's title says which one drew it.
mujoco and matplotlib are imported inside the functions, so ``import mamp_jax`` stays free of both.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .render_geometry import _local_polygons, _normals, _plane, _view_direction

SCENE_GROUP = 0  # the geoms scene.py adds: floor, table, box, handles, gripper
VISUAL_GROUP = 2  # the Menagerie's visual meshes (placeholders here): hidden
COLLISION_GROUP = 3  # the Menagerie's collision spheres: the robot as drawn
SHOWN_GROUPS = (SCENE_GROUP, COLLISION_GROUP)
RENDERERS = ("auto", "mujoco", "matplotlib")
# A free camera in front of the robot and to its right (MuJoCo's convention: azimuth and elevation of the
# viewing direction, degrees): the box between the arm and the camera, both handles (y = +-0.17 m) in view.
DEFAULT_CAMERA = {"lookat": (0.4, 0.0, 0.52), "distance": 2.0, "azimuth": 145.0, "elevation": -20.0}
# Alternating shades per link, so that neighbouring links' spheres can be told apart.
_SPHERE_SHADES = ((1.0, 0.6, 0.2, 1.0), (0.8, 0.33, 0.1, 1.0))
_DPI = 100  # figure pixels per inch: panels at their rendered size
# Cache of why no OpenGL context could be made in this process: a failed context leaves MuJoCo's GL loader
# unusable, so it is not tried again.
_GL_FAILURE_CACHE: dict[str, str] = {}


class Frames(NamedTuple):
    images: np.ndarray  # (n_arms, n_frames, height, width, 3) uint8
    renderer: str  # "mujoco" or "matplotlib"
    note: str  # the OpenGL backend, or why the fallback was used


def render_frames(model, qpos, path, *, titles=None, width: int = 320, height: int = 240, camera=None,
                  renderer: str = "auto", title: str | None = None) -> Path:
    """Renders ``qpos`` ``(n_arms, n_frames, model.nq)`` (arm joints, fingers, the box's free joint) and writes
    one PNG grid to ``path`` (rows = arms, columns = frames); returns ``path``.

    ``titles``: ``(n_arms, n_frames)`` panel titles (default ``"arm i, frame j"``; :func:`frame_titles` makes
    ``"arm 3, t = 2.0 s"``). ``width``, ``height``: pixels per panel. ``camera``: overrides of
    :data:`DEFAULT_CAMERA`'s keys. ``renderer``: one of :data:`RENDERERS`. ``title``: the figure's title,
    followed by the renderer used. Bad input raises ``ValueError`` before anything is written."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path={str(path)!r}: must end in .png")
    qpos = check_qpos(model, qpos)
    titles = _check_titles(titles, qpos.shape[:2])
    frames = render_images(model, qpos, width=width, height=height, camera=camera, renderer=renderer)
    label = (f"MuJoCo renderer ({frames.note})" if frames.renderer == "mujoco"
             else f"matplotlib 3-D fallback ({frames.note})")
    heading = f"{title or 'iiwa collision spheres, table, box and handles'} - {label}"
    return _save_grid(frames.images, titles, heading, path)


def render_images(model, qpos, *, width: int = 320, height: int = 240, camera=None,
                  renderer: str = "auto") -> Frames:
    """The frames of ``qpos`` ``(n_arms, n_frames, model.nq)`` as images ``(n_arms, n_frames, height, width,
    3)`` uint8, with the renderer that drew them (see :func:`render_frames` for the arguments)."""
    qpos = check_qpos(model, qpos)
    if renderer not in RENDERERS:
        raise ValueError(f"renderer={renderer!r} (valid: {', '.join(RENDERERS)})")
    if not all(isinstance(n, (int, np.integer)) and n >= 16 for n in (width, height)):
        raise ValueError(f"width={width!r}, height={height!r}: both must be integers >= 16 (pixels)")
    cam = camera_params(camera)
    shown = _display_model(model, width, height)
    note = "forced"
    if renderer != "matplotlib":
        try:
            images, backend = _mujoco_images(shown, qpos, width, height, cam)
            return Frames(images, "mujoco", backend)
        except RuntimeError as e:  # no OpenGL context: "auto" draws with matplotlib instead
            if renderer == "mujoco":
                raise
            note = str(e)
    return Frames(_matplotlib_images(shown, qpos, width, height, cam), "matplotlib", note)


def frame_titles(arm_ids, times) -> list[list[str]]:
    """Panel titles ``"arm 3, t = 2.0 s"`` for arms ``arm_ids`` ``(n_arms,)`` at ``times`` ``(n_frames,)`` s."""
    return [[f"arm {int(a)}, t = {float(t):.1f} s" for t in times] for a in arm_ids]


def check_qpos(model, qpos) -> np.ndarray:
    """``qpos`` as a float64 ``(n_arms, n_frames, model.nq)`` array; ``ValueError`` naming the problem."""
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 3:
        raise ValueError(f"qpos must have shape (n_arms, n_frames, nq={model.nq}), got rank {q.ndim} "
                         f"(shape {q.shape})")
    if q.shape[2] != model.nq:
        raise ValueError(f"qpos has last dimension {q.shape[2]}, the model has nq={model.nq} "
                         f"(7 arm joints, 2 fingers, 7 for the box's free joint)")
    if q.shape[0] == 0 or q.shape[1] == 0:
        raise ValueError(f"qpos has shape {q.shape}: no arms or no frames to render")
    bad = ~np.isfinite(q)
    if bad.any():
        arm, frame, _ = np.argwhere(bad)[0]
        raise ValueError(f"qpos has {int(bad.sum())} non-finite entries (NaN or inf), the first at arm {arm}, "
                         f"frame {frame}")
    return q


def camera_params(camera=None) -> dict:
    """:data:`DEFAULT_CAMERA` with the keys of ``camera`` (a mapping) replaced."""
    cam = dict(DEFAULT_CAMERA)
    if camera is not None:
        unknown = set(camera) - set(cam)
        if unknown:
            raise ValueError(f"camera has unknown keys {sorted(unknown)} (valid: {', '.join(cam)})")
        cam.update(camera)
    cam["lookat"] = np.asarray(cam["lookat"], dtype=np.float64)
    if cam["lookat"].shape != (3,) or not float(cam["distance"]) > 0:
        raise ValueError(f"camera: lookat must be 3 numbers and distance > 0, got {camera}")
    return cam


def _check_titles(titles, shape) -> list[list[str]]:
    if titles is None:
        return [[f"arm {i}, frame {j}" for j in range(shape[1])] for i in range(shape[0])]
    if np.shape(np.asarray(titles, dtype=object)) != tuple(shape):
        raise ValueError(f"titles must have shape {tuple(shape)} (n_arms, n_frames), got "
                         f"{np.shape(np.asarray(titles, dtype=object))}")
    return [[str(t) for t in row] for row in titles]


def _display_model(model, width: int, height: int):
    """A copy of ``model`` to draw: spheres coloured by link, a brighter head light, an offscreen buffer of at
    least the panel size."""
    import copy

    shown = copy.copy(model)  # a deep copy: the caller's model keeps its colours
    spheres = np.flatnonzero(shown.geom_group == COLLISION_GROUP)
    for g in spheres:
        shown.geom_rgba[g] = _SPHERE_SHADES[int(shown.geom_bodyid[g]) % 2]
    shown.vis.headlight.ambient[:] = 0.3  # the scene's one light is a spot from above: lift the shadows
    shown.vis.headlight.diffuse[:] = 0.5
    shown.vis.global_.offwidth = max(int(shown.vis.global_.offwidth), width)
    shown.vis.global_.offheight = max(int(shown.vis.global_.offheight), height)
    return shown


def _forward(model, data, q: np.ndarray) -> None:
    """Positions of everything at joint positions ``q`` ``(nq,)`` (velocities zero)."""
    import mujoco

    data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)


# ---------------------------------------------------------------------------------------------- MuJoCo (OpenGL)


def _mujoco_images(model, qpos: np.ndarray, width: int, height: int, cam: dict):
    """``(images (n_arms, n_frames, height, width, 3) uint8, backend name)``; ``RuntimeError`` without GL."""
    import mujoco

    renderer, backend = _gl_renderer(model, width, height)
    data = mujoco.MjData(model)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    for g in SHOWN_GROUPS:
        option.geomgroup[g] = 1
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = cam["lookat"]
    camera.distance, camera.azimuth, camera.elevation = cam["distance"], cam["azimuth"], cam["elevation"]
    images = np.empty(qpos.shape[:2] + (height, width, 3), np.uint8)
    with renderer:  # closes the GL context
        for idx in np.ndindex(*qpos.shape[:2]):
            _forward(model, data, qpos[idx])
            renderer.update_scene(data, camera=camera, scene_option=option)
            images[idx] = renderer.render()
    return images, backend


def _gl_renderer(model, width: int, height: int):
    """A :class:`mujoco.Renderer` and its backend's name; ``RuntimeError`` when no context can be made."""
    if "reason" in _GL_FAILURE_CACHE:
        raise RuntimeError(f"no OpenGL context: {_GL_FAILURE_CACHE['reason']}")
    import mujoco

    gl_module = sys.modules[mujoco.Renderer.__module__].gl_context  # where Renderer finds its context class
    saved = getattr(gl_module, "GLContext", None)
    try:
        context_class = _gl_context_class(saved)
        gl_module.GLContext = context_class
        try:
            renderer = mujoco.Renderer(model, height, width)
        finally:
            gl_module.GLContext = saved
    except Exception as e:  # EGL, GLFW, OSMesa and MuJoCo itself fail with unrelated exception types
        _GL_FAILURE_CACHE["reason"] = f"{type(e).__name__}: {str(e).splitlines()[0][:80] if str(e) else ''}"
        raise RuntimeError(f"no OpenGL context: {_GL_FAILURE_CACHE['reason']}") from e
    return renderer, context_class.__module__.rsplit(".", 1)[-1].upper()


def _gl_context_class(default):
    """``MUJOCO_GL``'s context class (``default``), or EGL when it is unset on Linux without a display."""
    unset = not os.environ.get("MUJOCO_GL")
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if unset and headless and sys.platform.startswith("linux"):
        from mujoco.egl import GLContext

        return GLContext
    if default is None:
        raise RuntimeError(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} disables rendering")
    return default


# ---------------------------------------------------------------------------------------------- matplotlib 3-D


def _matplotlib_images(model, qpos: np.ndarray, width: int, height: int, cam: dict) -> np.ndarray:
    """``(n_arms, n_frames, height, width, 3)`` uint8: each frame drawn with matplotlib's 3-D axes."""
    import mujoco

    data = mujoco.MjData(model)
    images = np.empty(qpos.shape[:2] + (height, width, 3), np.uint8)
    for idx in np.ndindex(*qpos.shape[:2]):
        _forward(model, data, qpos[idx])
        images[idx] = _matplotlib_frame(model, data, width, height, cam)
    return images


def _matplotlib_frame(model, data, width: int, height: int, cam: dict) -> np.ndarray:
    """One frame ``(height, width, 3)`` uint8: the shown geoms as shaded polygons, depth-sorted together."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = Figure(figsize=(width / _DPI, height / _DPI), dpi=_DPI, facecolor=(0.75, 0.8, 0.85))
    canvas = FigureCanvasAgg(fig)
    # 3-D axes are square: one as wide as the frame, centred, its top and bottom cut off (not pillarboxed).
    ax = fig.add_axes((0, 0.5 - width / height / 2, 1, width / height), projection="3d")
    # MuJoCo's azimuth and elevation are those of the viewing direction, matplotlib's those of the camera.
    ax.view_init(elev=-cam["elevation"], azim=cam["azimuth"] + 180.0)
    ax.set_proj_type("persp", focal_length=1.0 / np.tan(np.radians(model.vis.global_.fovy) / 2))
    half = cam["distance"] * np.tan(np.radians(model.vis.global_.fovy) / 2)
    for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), cam["lookat"]):
        set_lim(c - half, c + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.2)
    ax.set_axis_off()
    ax.set_facecolor(fig.get_facecolor())
    ax.computed_zorder = False  # the floor first, then everything else sorted in one collection
    view = _view_direction(cam)
    for polys, colors, normals in _scene_polygons(model, data, cam, half):
        if len(polys):
            shaded = _shade(colors, normals, view)  # edges in the face colour: no seams between the cells
            ax.add_collection3d(Poly3DCollection(polys, facecolors=shaded, edgecolors=shaded, linewidths=0.3))
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    return _fit(image, height, width)


def _scene_polygons(model, data, cam: dict, half: float):
    """``[floor, others]``, each ``(polygons (n, 4, 3) in the world (m), colours (n, 4), outward normals (n,
    3))``, of every geom in :data:`SHOWN_GROUPS` (planes cut to the view; faces turned away from the camera
    left out: the shapes are convex, and painter's sorting then has fewer polygons to get wrong)."""
    import mujoco

    eye = cam["lookat"] - cam["distance"] * _view_direction(cam)
    shown = np.isin(model.geom_group, SHOWN_GROUPS) & (model.geom_rgba[:, 3] > 0)
    parts = ([], []), ([], [])
    for g in np.flatnonzero(shown):
        kind, center = model.geom_type[g], data.geom_xpos[g]
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            local, part = _plane(model.geom_size[g], center, cam["lookat"], half), parts[0]
        else:
            local, part = _local_polygons(kind, model.geom_size[g]), parts[1]
        if local is None:
            continue
        world = local @ data.geom_xmat[g].reshape(3, 3).T + center
        normals = _normals(world)
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            normals = normals * np.sign(normals @ data.geom_xmat[g].reshape(3, 3)[:, 2])[:, None]
        else:
            middle = world.mean(axis=1)
            normals = normals * np.where(np.sum(normals * (middle - center), axis=-1) < 0, -1.0, 1.0)[:, None]
            front = np.sum(normals * (middle - eye), axis=-1) < 0
            world, normals = world[front], normals[front]
        part[0].append((world, normals))
        part[1].append(np.broadcast_to(model.geom_rgba[g], (len(world), 4)))
    return [(np.concatenate([w for w, _ in polys]), np.concatenate(colors), np.concatenate([n for _, n in polys]))
            if polys else ([], [], []) for polys, colors in parts]


def _shade(colors: np.ndarray, normals: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Colours ``(n, 4)`` of faces with outward ``normals`` ``(n, 3)``, lit by a head light along ``view``
    ``(3,)`` and one from above."""
    light = 0.3 + 0.5 * np.clip(-(normals @ view), 0.0, 1.0) + 0.25 * np.clip(normals[:, 2], 0.0, 1.0)
    out = np.array(colors, dtype=np.float64)
    out[:, :3] = np.clip(out[:, :3] * light[:, None], 0.0, 1.0)
    return out


def _fit(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """``image`` cropped or edge-padded to ``(height, width, 3)`` (the canvas may round a pixel)."""
    image = image[:height, :width]
    pad = ((0, height - image.shape[0]), (0, width - image.shape[1]), (0, 0))
    return np.pad(image, pad, mode="edge")


# ---------------------------------------------------------------------------------------------- the grid


def _save_grid(images: np.ndarray, titles: list[list[str]], heading: str, path: Path) -> Path:
    """Images ``(n_arms, n_frames, h, w, 3)`` as a grid of panels with ``titles``, written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import save_figure

    n_arms, n_frames, h, w, _ = images.shape
    size = (max(n_frames * w / _DPI, 4.0), n_arms * (h / _DPI + 0.3) + 0.5)  # inches: panels at native size
    fig, axes = plt.subplots(n_arms, n_frames, squeeze=False, figsize=size)
    for (i, j), ax in np.ndenumerate(axes):
        ax.imshow(images[i, j], interpolation="nearest")
        ax.set_title(titles[i][j], fontsize=8)
        ax.set_axis_off()
    ax.set_facecolor(fig.get_facecolor())
    fig.suptitle(heading, fontsize=9)
    fig.tight_layout(pad=0.3, rect=(0, 0, 1, 1 - 0.3 / size[1]))  # room for the heading
    return save_figure(fig, path, dpi=_DPI)
