"""Geom shapes as quads for the matplotlib renderer of :mod:`~mamp_jax.robot.render`: spheres, capsules,
ellipsoids, boxes and planes as ``(n, 4, 3)`` polygons in the geom's own frame, their unit normals, and the
free camera's viewing direction.

Plain numpy; mujoco is imported inside :func:`_local_polygons` only (for its geom types).
"""

from __future__ import annotations

import numpy as np


def _normals(polys: np.ndarray) -> np.ndarray:
    """Unit normals ``(n, 3)`` of quads ``(n, 4, 3)``, from their diagonals (a quad at a sphere's pole has two
    equal corners)."""
    n = np.cross(polys[:, 2] - polys[:, 0], polys[:, 3] - polys[:, 1])
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def _local_polygons(kind, size: np.ndarray):
    """Quads ``(n, 4, 3)`` of a geom in its own frame, or ``None`` for a type not drawn (meshes, ...)."""
    import mujoco

    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return _capsule(size[0], 0.0)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return _capsule(size[0], size[1])
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return _capsule(1.0, 0.0) * size
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return _box(size)
    return None


def _capsule(radius: float, half_length: float, n_lon: int = 12, n_lat: int = 8) -> np.ndarray:
    """Quads ``(n, 4, 3)`` of a capsule along z (a sphere when ``half_length`` is 0): two hemispheres, pulled
    apart by ``half_length`` each, the band between them the cylinder."""
    lat = np.concatenate([np.linspace(-np.pi / 2, 0, n_lat // 2 + 1), np.linspace(0, np.pi / 2, n_lat // 2 + 1)])
    shift = np.where(np.arange(lat.size) <= n_lat // 2, -half_length, half_length)
    lon = np.linspace(0, 2 * np.pi, n_lon + 1)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    pts = np.stack([radius * np.cos(la) * np.cos(lo), radius * np.cos(la) * np.sin(lo),
                    radius * np.sin(la) + shift[:, None]], axis=-1)
    quads = np.stack([pts[:-1, :-1], pts[:-1, 1:], pts[1:, 1:], pts[1:, :-1]], axis=2)
    return quads.reshape(-1, 4, 3)


def _box(half: np.ndarray, cell: float = 0.1) -> np.ndarray:
    """Quads ``(n, 4, 3)`` of a box of half sizes ``half`` ``(3,)``, its faces cut into cells of about
    ``cell`` m (small polygons sort better against the spheres)."""
    quads = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        face = _cells(-half[[u, v]], half[[u, v]], cell)
        for side in (-1.0, 1.0):
            quad = np.zeros(face.shape[:2] + (3,))
            quad[..., axis] = side * half[axis]
            quad[..., u], quad[..., v] = face[..., 0], face[..., 1]
            quads.append(quad)
    return np.concatenate(quads)


def _plane(size: np.ndarray, center: np.ndarray, lookat: np.ndarray, half: float) -> np.ndarray:
    """Quads ``(n, 4, 3)`` of a horizontal plane in its own frame, cut to the camera's view (an infinite
    plane has size 0)."""
    extent = 4.0 * half
    bound = np.array([s if s > 0 else np.inf for s in size[:2]])
    lo = np.maximum(-bound, lookat[:2] - center[:2] - extent)
    hi = np.minimum(bound, lookat[:2] - center[:2] + extent)
    face = _cells(lo, hi, np.inf)  # one quad: drawn before everything else, it needs no depth sorting
    return np.concatenate([face, np.zeros(face.shape[:2] + (1,))], axis=-1)


def _cells(lo: np.ndarray, hi: np.ndarray, cell: float) -> np.ndarray:
    """The rectangle ``lo``-``hi`` ``(2,)`` cut into quads ``(n, 4, 2)`` of about ``cell`` on a side."""
    n = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
    su, sv = np.linspace(lo[0], hi[0], n[0] + 1), np.linspace(lo[1], hi[1], n[1] + 1)
    u, v = np.meshgrid(su, sv, indexing="ij")
    pts = np.stack([u, v], axis=-1)
    return np.stack([pts[:-1, :-1], pts[1:, :-1], pts[1:, 1:], pts[:-1, 1:]], axis=2).reshape(-1, 4, 2)


def _view_direction(cam: dict) -> np.ndarray:
    """The camera's unit viewing direction ``(3,)`` (MuJoCo's free-camera convention)."""
    az, el = np.radians(cam["azimuth"]), np.radians(cam["elevation"])
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
