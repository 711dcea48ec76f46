"""Formulas of the analytic closed curves (circle, ellipse, triangle, star, heart), in data units.

Shared by the analytic shapes (:func:`~mamp_jax.data.shapes.analytic_contour`) and the built-in drawings
(:func:`~mamp_jax.data.contour_image.builtin_image`), so the star and the heart look the same in both.
"""

from __future__ import annotations

import numpy as np

_STAR_INNER_RATIO = 0.4  # inner / outer radius of the five-pointed star (analytic and built-in)


def _star_vertices(outer_radius: float, inner_ratio: float = _STAR_INNER_RATIO) -> np.ndarray:
    """(10, 2) vertices of a five-pointed star, a tip straight up, counter-clockwise."""
    angle = np.pi / 2 + np.arange(10) * np.pi / 5
    radius = np.where(np.arange(10) % 2 == 0, outer_radius, inner_ratio * outer_radius)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def _heart_curve(width: float, n: int = 4096) -> np.ndarray:
    """(n, 2) points of the classic heart curve, ``width`` wide, counter-clockwise."""
    t = 2 * np.pi * np.arange(n) / n
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return (width / 32.0) * np.stack([-x, y], axis=1)  # -x: counter-clockwise


def _analytic_points(name: str, size: float) -> np.ndarray:
    if name == "circle":
        t = 2 * np.pi * np.arange(4096) / 4096
        return 0.5 * size * np.stack([np.cos(t), np.sin(t)], axis=1)
    if name == "ellipse":  # `size` wide, 0.6 x as tall
        t = 2 * np.pi * np.arange(4096) / 4096
        return 0.5 * size * np.stack([np.cos(t), 0.6 * np.sin(t)], axis=1)
    if name == "triangle":  # equilateral, a vertex up, `size` wide
        angle = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        radius = size / np.sqrt(3.0)
        return radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    if name == "star":  # outer tips span `size` horizontally: 2 R cos(18 deg) = size
        return _star_vertices(size / (2 * np.cos(np.pi / 10)))
    return _heart_curve(size)
