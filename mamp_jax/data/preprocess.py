"""Turns raw demonstrations into a normalised, windowed :class:`~mamp_jax.data.types.Dataset`.

Pipeline of :func:`prepare`: validate -> (smooth) -> (resample by arc length) -> workspace bounds ->
normalise to ``[-1, 1]`` -> edge pad -> imitation windows -> goals by k-means -> velocity bounds.

The steps live in :mod:`~mamp_jax.data.validate`, :mod:`~mamp_jax.data.transforms`,
:mod:`~mamp_jax.data.workspace` and :mod:`~mamp_jax.data.kmeans`; this module chains them, handles sphere
parts of the state, stacks datasets for ``vmap``, and re-exports the steps' public names.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .kmeans import kmeans_goals
from .transforms import (
    _MAX_SPLINE_DIM,
    bend_to_goals,
    imitation_windows,
    pad_edge,
    resample_arclength,
    smooth_spline,
    subsample_time,
)
from .types import Dataset, normalize
from .validate import _is_int, _is_real, validate_demo, validate_demos
from .workspace import check_workspace, workspace_bounds

__all__ = [
    "validate_demo",
    "validate_demos",
    "workspace_bounds",
    "resample_arclength",
    "smooth_spline",
    "pad_edge",
    "imitation_windows",
    "kmeans_goals",
    "prepare",
    "subsample_time",
]


def _check_settings(source: str, n_goals, window, margin, resample, smoothing, seed) -> None:
    """The hyperparameters of :func:`prepare`, named as the config keys they come from."""
    if not _is_int(n_goals) or n_goals < 1:
        raise ValueError(f"{source}: n_goals must be an integer >= 1, got {n_goals!r}")
    if not _is_int(window) or window < 1:
        raise ValueError(f"{source}: window must be an integer >= 1, got {window!r}")
    if not _is_real(margin) or not 0 <= margin < np.inf:
        raise ValueError(f"{source}: workspace margin must be a finite number >= 0, got {margin!r}")
    if resample is not None and (not _is_int(resample) or resample < 2):
        raise ValueError(f"{source}: resample must be None or an integer >= 2, got {resample!r}")
    if not _is_real(smoothing) or not 0 <= smoothing < np.inf:
        raise ValueError(f"{source}: smoothing must be a finite number >= 0, got {smoothing!r}")
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"{source}: seed must be an integer >= 0, got {seed!r}")


def _check_goals(source: str, end_points: np.ndarray, n_goals: int) -> None:
    n_demos, n_distinct = len(end_points), len(np.unique(end_points, axis=0))
    if n_goals > n_demos:
        raise ValueError(f"{source}: cannot find more goals (n_goals={n_goals}) than demonstrations ({n_demos})")
    if n_goals > n_distinct:
        raise ValueError(f"{source}: cannot find {n_goals} goals (n_goals): only {n_distinct} distinct end points "
                         f"among the {n_demos} demonstrations")


def _as_f32(array) -> np.ndarray:
    return np.asarray(array, dtype=np.float32)


def _step_bounds(demos: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis min/max of consecutive differences of the demonstrations, with 0 included.

    Equal to the min/max over ``windows[:, :, 1:] - windows[:, :, :-1]`` at real points ``t < length``
    for any window of 2 or more points: those differences are demonstration steps, or 0 where the
    window is clipped at the goal (which always happens at ``t = length - 1``).
    """
    steps = np.concatenate([np.diff(demo, axis=0) for demo in demos], axis=0)
    return np.minimum(steps.min(axis=0), 0.0), np.maximum(steps.max(axis=0), 0.0)


def prepare(
    demos: Sequence,
    *,
    n_goals: int = 1,
    window: int = 15,
    margin: float = 0.3,
    resample: int | None = None,
    smoothing: float = 0.0,
    seed: int = 0,
    source: str = "demos",
    space: str = "euclidean",
    max_points: int | None = None,
    end_at_goal: bool = False,
) -> Dataset:
    """Builds a training :class:`Dataset` from raw demonstrations.

    Parameters
    ----------
    demos : sequence of array_like
        ``n_demos`` arrays ``(T_i, dim)`` in data units.
    n_goals : int
        Number of goals to find by k-means on the normalised end points.
    window : int
        Points per imitation window.
    margin : float
        Workspace margin, see :func:`workspace_bounds`.
    resample : int or None
        If given, resample every demonstration to this many points equally spaced in arc length.
    smoothing : float
        Smoothing factor of :func:`smooth_spline` (0 = none); applied before resampling.
    seed : int
        Seed of the k-means initialisation.
    source : str
        Name of the data used in error messages.
    max_points : int or None
        If given, demonstrations longer than this are subsampled in time, all with one stride
        ``ceil(longest / max_points)`` (the last point kept), so their relative speeds stay as recorded:
        :func:`subsample_time`. Applied after smoothing, before resampling.
    end_at_goal : bool
        Bend each demonstration so that it ends exactly on its goal (the centroid of its cluster of end
        points): :func:`bend_to_goals`. Hand-drawn demonstrations of one goal end a few units apart (LAIR:
        up to 6.6 px from their centroid); left as they are, imitation asks the field to stop at each end
        while the stability loss pulls every start to the centroid. Euclidean coordinates only.
    space : str
        State space (:func:`mamp_jax.manifolds.space_for`): ``"euclidean"``, or parts such as ``"R3xS3"``.
        Sphere parts are normalised to unit length (a part of zero norm is an error), S^3 parts (quaternions)
        made sign-continuous along each demonstration, and left out of the workspace normalisation (their
        bounds are ``[-1, 1]``, so normalising leaves them unchanged); their per-step velocity bounds are
        symmetric, ``+-`` the largest step of any sphere coordinate, so the field can turn either way.

    Returns
    -------
    Dataset
        numpy arrays: float32 ``demos (n_demos, T, dim)``, ``windows (n_demos, T, window, dim)``,
        ``goals (n_goals, dim)``, ``x_min``/``x_max``/``vel_min``/``vel_max (dim,)``; int32
        ``lengths`` and ``goal_ids (n_demos,)``.

    Raises
    ------
    ValueError
        Prefixed with ``source``: anything :func:`validate_demos` rejects; an out-of-range setting
        (``n_goals``/``window`` < 1, negative or non-finite margin or smoothing, ``resample`` < 2); a
        demonstration shorter than ``window`` (after resampling) or one that does not move; coordinates
        whose workspace does not fit float32; more goals than demonstrations or distinct end points.
    """
    _check_settings(source, n_goals, window, margin, resample, smoothing, seed)
    checked = validate_demos(demos, source)
    if smoothing > 0:
        if checked[0].shape[1] > _MAX_SPLINE_DIM:
            raise ValueError(f"{source}: smoothing works on at most {_MAX_SPLINE_DIM} coordinates (a FITPACK "
                             f"limit), the demonstrations have {checked[0].shape[1]}; use smoothing=0")
        checked = [smooth_spline(demo, smoothing) for demo in checked]
    if max_points is not None:
        if not _is_int(max_points) or max_points < 2:
            raise ValueError(f"{source}: max_points must be an integer >= 2, got {max_points!r}")
        checked = subsample_time(checked, max_points)
    sphere_parts = _sphere_parts(space, checked[0].shape[1], source)
    on_sphere = np.zeros(checked[0].shape[1], bool)
    for part, _ in sphere_parts:
        on_sphere[part] = True
    checked = [_on_spheres(demo, sphere_parts, f"{source}: demo {i}") for i, demo in enumerate(checked)]
    if resample is not None:
        checked = [_on_spheres(resample_arclength(demo, resample), sphere_parts, source) for demo in checked]
    checked = _align_quaternion_signs(checked, sphere_parts)
    for i, demo in enumerate(checked):
        if len(demo) < window:
            raise ValueError(f"{source}: demo {i} has {len(demo)} points, fewer than the training window "
                             f"(window={window}); use a smaller window or longer demonstrations")
    x_min, x_max = workspace_bounds(checked, margin)
    for part, _ in sphere_parts:
        x_min[part], x_max[part] = -1.0, 1.0
    check_workspace(source, x_min, x_max)
    normalised = [normalize(demo, x_min, x_max) for demo in checked]
    for i, demo in enumerate(normalised):
        as_f32 = demo.astype(np.float32)
        if (as_f32 == as_f32[0]).all():
            raise ValueError(f"{source}: demo {i} does not move (all its {len(demo)} points are equal, within "
                             f"float32 precision of the workspace); remove it")
    end_points = np.stack([demo[-1] for demo in normalised])
    _check_goals(source, end_points, n_goals)
    goals, goal_ids = kmeans_goals(end_points, n_goals, seed)
    for part, _ in sphere_parts:  # a centroid of unit vectors lies inside the sphere: put it back on
        goals[:, part] /= np.linalg.norm(goals[:, part], axis=1, keepdims=True)
    if end_at_goal:
        normalised = bend_to_goals(normalised, goals[goal_ids], ~on_sphere)
    padded, lengths = pad_edge(normalised)
    windows = imitation_windows(padded, lengths, window)
    vel_min, vel_max = _step_bounds(normalised)
    if sphere_parts:
        largest = max(np.abs(vel_min[on_sphere]).max(), np.abs(vel_max[on_sphere]).max())
        vel_min, vel_max = np.where(on_sphere, -largest, vel_min), np.where(on_sphere, largest, vel_max)
    return Dataset(
        demos=_as_f32(padded),
        lengths=lengths.astype(np.int32),
        windows=_as_f32(windows),
        goals=_as_f32(goals),
        goal_ids=goal_ids.astype(np.int32),
        x_min=_as_f32(x_min),
        x_max=_as_f32(x_max),
        vel_min=_as_f32(vel_min),
        vel_max=_as_f32(vel_max),
    )


def _sphere_parts(space: str, dim: int, source: str) -> list[tuple[slice, bool]]:
    """``(slice, is_quaternion)`` of each sphere part of ``space`` for ``dim``-coordinate demonstrations."""
    from ..manifolds import space_for

    try:
        parsed = space_for(space, dim)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
    return [(s, p.size == 4) for p, s in zip(parsed.parts, parsed.slices) if p.kind == "S"]


def _on_spheres(demo: np.ndarray, parts: list[tuple[slice, bool]], label: str) -> np.ndarray:
    """``demo (T, dim)`` with unit sphere parts and sign-continuous quaternions."""
    if not parts:
        return demo
    demo = demo.copy()
    for part, is_quaternion in parts:
        norms = np.linalg.norm(demo[:, part], axis=1, keepdims=True)
        if (norms < 1e-6).any():
            t = int(np.argmin(norms))
            raise ValueError(f"{label}: point {t} has a sphere part (coordinates {part.start}-{part.stop - 1}) of "
                             f"norm {float(norms[t, 0]):.3g}; unit vectors / quaternions are expected there")
        demo[:, part] /= norms
        if is_quaternion:
            dots = np.sum(demo[1:, part] * demo[:-1, part], axis=1)
            signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
            demo[:, part] *= signs[:, None]
    return demo


def _align_quaternion_signs(demos: list[np.ndarray], parts: list[tuple[slice, bool]]) -> list[np.ndarray]:
    """Whole demonstrations flipped (``q -> -q``, the same rotations) so that demonstrations ending at one
    orientation end on the same sign: each demo's last quaternion takes the sign of the most aligned (in
    ``|dot|``) last quaternion of the demos before it, if that one is within ~50 degrees (``|dot| > 0.9``;
    demos ending at other orientations keep their sign). Sign continuity along each demo leaves its end sign
    to chance when the goal has ``w`` near 0 (the iiwa's tool-down grasp): the two signs then sit 2 apart
    in R^4 and k-means would split the goals by sign instead of by place."""
    quaternions = [part for part, is_quaternion in parts if is_quaternion]
    if not quaternions:
        return demos
    out = [demo.copy() for demo in demos]
    for part in quaternions:
        ends = [out[0][-1, part]]
        for demo in out[1:]:
            dots = np.array([float(demo[-1, part] @ e) for e in ends])
            best = dots[np.argmax(np.abs(dots))]
            if best < -0.9:  # the same end orientation (within ~50 degrees) on the other sign
                demo[:, part] *= -1.0
            ends.append(demo[-1, part])
    return out


def stack_datasets(datasets: Sequence[Dataset]) -> Dataset:
    """One :class:`Dataset` with a leading axis over ``datasets`` of different sizes (for ``vmap``).

    Every dataset must have the same ``dim``, window and number of goals. Shorter demonstrations are
    edge-padded in time (their ``lengths`` keep the real size) and missing demonstrations are added as
    padding entries of length 0, which training never samples and metrics leave out.
    """
    if not datasets:
        raise ValueError("stack_datasets: no datasets given")
    shapes = {(d.dim, d.windows.shape[-2], d.n_goals) for d in datasets}
    if len(shapes) != 1:
        raise ValueError(f"stack_datasets: datasets differ in (dim, window, n_goals): {sorted(shapes)}")
    n_demos = max(d.n_demos for d in datasets)
    T = max(d.demos.shape[1] for d in datasets)

    def pad(d: Dataset) -> Dataset:
        extra_t = T - d.demos.shape[1]
        demos = np.pad(np.asarray(d.demos), ((0, 0), (0, extra_t), (0, 0)), mode="edge")
        windows = np.pad(np.asarray(d.windows), ((0, 0), (0, extra_t), (0, 0), (0, 0)), mode="edge")
        extra_n = n_demos - d.n_demos
        demos = np.concatenate([demos, np.repeat(demos[:1], extra_n, axis=0)])
        windows = np.concatenate([windows, np.repeat(windows[:1], extra_n, axis=0)])
        lengths = np.concatenate([np.asarray(d.lengths), np.zeros(extra_n, np.int32)])
        goal_ids = np.concatenate([np.asarray(d.goal_ids), np.full(extra_n, -1, np.int32)])
        return d._replace(demos=demos, windows=windows, lengths=lengths, goal_ids=goal_ids)

    padded = [pad(d) for d in datasets]
    return Dataset(*[np.stack([np.asarray(getattr(d, f)) for d in padded]) for f in Dataset._fields])
