"""State spaces for PUMA-style learning with orientation: R^n, spheres S^n and their products.

Conventions
-----------
* A state is a flat vector ``(..., space.dim)``; every function works on the last axis and broadcasts over any
  leading (batch) axes, so nothing needs ``vmap`` (everything is also ``vmap``/``jit``/``grad`` friendly). A
  :class:`Space` is a frozen dataclass (hashable), so it can be a static argument of ``jax.jit``.
* A space is a tuple of :class:`Part` s laid out one after the other: ``product(euclidean(3), sphere(3))`` is
  R^3 x S^3, a 7-vector ``(px, py, pz, qw, qx, qy, qz)`` with slices ``[0:3]`` and ``[3:7]``.
* ``sphere(n)`` is S^n embedded in R^(n+1): S^2 has 3 coordinates (unit vectors), S^3 has 4 (unit quaternions).
* Sphere operations take points that are (close to) unit norm; they normalise their inputs and outputs, so a
  slightly drifted state is pulled back to the sphere. ``project`` does the normalisation explicitly.
* ``exp(x, v)``: Euclidean parts ``x + v``; sphere parts move along the tangent component ``v_t = v - <x, v> x`` by
  its norm, ``cos|v_t| x + sin|v_t| v_t / |v_t|``, with a Taylor branch near ``|v_t| = 0`` (value and gradient
  are exact there). ``v`` is a displacement (velocity times the time step).
* ``step(x, v, mode)``: ``"exp"`` is the exponential map, ``"projected"`` the projected Euler step
  ``normalise(x + v)`` on sphere parts (``x + v`` on Euclidean parts).
* ``distance(a, b)``: Euclidean norm on R parts; great-circle ``arccos(clip(cos_sim(a, b), -1 + eps, 1 - eps))``
  on sphere parts (cosine similarity, so unnormalised inputs are fine). The clamp keeps the gradient finite at
  identical (and antipodal) points; its price is a floor: ``distance(a, a) = arccos(1 - eps)``, about 5e-4 rad
  in float32 (``1 - 1e-7`` rounds to ``1 - 1.2e-7``), and a zero gradient closer than that. Parts are combined as
  ``sqrt(sum_i (w_i d_i)^2)`` with the per-part weights ``w_i`` (a weight scales its part's distance linearly).
* Quaternion sign: by default an S^3 part is a plain sphere (q and -q are far apart, distance up to pi), which is
  what the latent/state dynamics on S^3 see and what makes ``exp`` consistent with ``distance``; preprocess the
  demonstrations with :func:`continuous_quaternions` so that consecutive quaternions share a hemisphere. With
  ``sphere(3, antipodal=True)`` the part uses ``arccos(|cos_sim|)`` instead, so q and -q are the same rotation
  (values in [0, pi/2], half the rotation angle).

Quaternions
-----------
Scalar first, ``(w, x, y, z)``, Hamilton product, right-handed, active rotations: ``matrix_from_quat(q) @ v``
rotates the vector ``v`` by ``q``; ``matrix_from_quat(quat_multiply(p, q)) == matrix_from_quat(p) @
matrix_from_quat(q)``. :func:`quat_from_matrix` returns the representative with ``w >= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

_TINY = 1e-24  # squared-norm floor: keeps sqrt and division differentiable at zero
_TAYLOR = 1e-8  # below this |v_t|^2 the exponential map uses its Taylor expansion (error ~ |v_t|^4 / 24)
MODES = ("exp", "projected")


# ----------------------------------------------------------------------------------------------------- helpers


def _safe_norm(x, keepdims=False):
    """``|x|`` over the last axis, with a zero (not NaN) gradient at ``x = 0``."""
    sq = jnp.sum(x * x, axis=-1, keepdims=keepdims)
    positive = sq > _TINY
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def normalize(x):
    """``x / |x|`` over the last axis (``0`` stays ``0``)."""
    return x / jnp.sqrt(jnp.maximum(jnp.sum(x * x, axis=-1, keepdims=True), _TINY))


def euclidean_distance(a, b):
    """``|a - b|`` over the last axis (broadcasting), gradient zero (finite) at ``a = b``."""
    return _safe_norm(jnp.asarray(a) - jnp.asarray(b))


def great_circle(a, b, eps: float = 1e-7, antipodal: bool = False):
    """``arccos(clip(cos_sim(a, b), -1 + eps, 1 - eps))`` over the last axis; ``|cos_sim|`` if ``antipodal``."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    cos = jnp.sum(normalize(a) * normalize(b), axis=-1)
    if antipodal:
        cos = jnp.abs(cos)
    return jnp.arccos(jnp.clip(cos, -1.0 + eps, 1.0 - eps))


def _sphere_tangent(x, v):
    return v - jnp.sum(x * v, axis=-1, keepdims=True) * x


def _sphere_exp(x, v):
    x = normalize(x)
    vt = _sphere_tangent(x, v)
    sq = jnp.sum(vt * vt, axis=-1, keepdims=True)
    small = sq < _TAYLOR
    theta = jnp.sqrt(jnp.where(small, 1.0, sq))
    cos = jnp.where(small, 1.0 - sq / 2.0, jnp.cos(theta))
    sinc = jnp.where(small, 1.0 - sq / 6.0, jnp.sin(theta) / theta)
    return normalize(cos * x + sinc * vt)


# ------------------------------------------------------------------------------------------------------ spaces


@dataclass(frozen=True)
class Part:
    """One factor of a state space: ``kind`` ``"R"`` (Euclidean) or ``"S"`` (sphere), ``size`` coordinates."""

    kind: str
    size: int
    weight: float = 1.0
    antipodal: bool = False  # sphere parts only: distance with |cos_sim| (q ~ -q)
    eps: float = 1e-7  # sphere parts only: the arccos clamp

    def __post_init__(self):
        if self.kind not in ("R", "S"):
            raise ValueError(f"Part kind must be 'R' or 'S', got {self.kind!r}")
        if self.size < (2 if self.kind == "S" else 1):
            raise ValueError(f"Part {self.kind} needs at least {2 if self.kind == 'S' else 1} coordinates")
        if self.antipodal and self.kind != "S":
            raise ValueError("antipodal applies to sphere parts only")

    @property
    def name(self) -> str:
        """``"R3"`` for R^3, ``"S2"`` for S^2 (3 coordinates), ``"S3"`` for S^3 (4 coordinates)."""
        return f"R{self.size}" if self.kind == "R" else f"S{self.size - 1}"


@dataclass(frozen=True)
class Space:
    """A product of :class:`Part` s; states are flat ``(..., dim)`` vectors, parts laid out in order."""

    parts: tuple[Part, ...]

    @property
    def dim(self) -> int:
        return sum(p.size for p in self.parts)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    @property
    def slices(self) -> tuple[slice, ...]:
        out, start = [], 0
        for p in self.parts:
            out.append(slice(start, start + p.size))
            start += p.size
        return tuple(out)

    def split(self, x) -> list[jax.Array]:
        """The parts of ``x`` (``(..., dim)``) as a list of ``(..., part.size)`` arrays."""
        x = jnp.asarray(x)
        if x.shape[-1] != self.dim:
            raise ValueError(f"state has {x.shape[-1]} coordinates, space {self.names} needs {self.dim}")
        return [x[..., s] for s in self.slices]

    def _join(self, pieces):
        return pieces[0] if len(pieces) == 1 else jnp.concatenate(pieces, axis=-1)

    def project(self, x):
        """Normalise the sphere parts of ``x``."""
        return self._join([normalize(xi) if p.kind == "S" else xi for p, xi in zip(self.parts, self.split(x))])

    def tangent(self, x, v):
        """The tangent component of ``v`` at ``x``: ``v - <x, v> x`` on sphere parts, ``v`` on R parts."""
        v = jnp.asarray(v)
        vs = self.split(v)
        return self._join([
            _sphere_tangent(normalize(xi), vi) if p.kind == "S" else vi
            for p, xi, vi in zip(self.parts, self.split(x), vs)
        ])

    def exp(self, x, v):
        """The exponential map at ``x`` applied to the displacement ``v`` (its normal part is ignored)."""
        v = jnp.asarray(v)
        return self._join([
            _sphere_exp(xi, vi) if p.kind == "S" else xi + vi
            for p, xi, vi in zip(self.parts, self.split(x), self.split(v))
        ])

    def step(self, x, v, mode: str = "exp"):
        """One integration step by the displacement ``v``: ``"exp"`` (exponential map) or ``"projected"``."""
        if mode == "exp":
            return self.exp(x, v)
        if mode == "projected":
            return self.project(jnp.asarray(x) + jnp.asarray(v))
        raise ValueError(f"step mode must be one of {MODES}, got {mode!r}")

    def part_distances(self, a, b) -> list[jax.Array]:
        """Unweighted distance per part, each ``(...)`` (broadcast of ``a`` and ``b`` leading axes)."""
        return [
            great_circle(ai, bi, p.eps, p.antipodal) if p.kind == "S" else euclidean_distance(ai, bi)
            for p, ai, bi in zip(self.parts, self.split(a), self.split(b))
        ]

    def distance(self, a, b):
        """``sqrt(sum_i (w_i d_i)^2)`` over the parts (a single part: ``w d``); broadcasts leading axes."""
        ds = self.part_distances(a, b)
        if len(ds) == 1:
            return self.parts[0].weight * ds[0]
        sq = sum((p.weight * d) ** 2 for p, d in zip(self.parts, ds))
        positive = sq > _TINY
        return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)

    def __call__(self, a, b):  # a Space is usable wherever a ``distance(a, b)`` callable is expected
        return self.distance(a, b)


def euclidean(n: int = 3, weight: float = 1.0) -> Space:
    """R^n (``n`` coordinates)."""
    return Space((Part("R", n, weight),))


def sphere(n: int, weight: float = 1.0, antipodal: bool = False, eps: float = 1e-7) -> Space:
    """S^n embedded in R^(n+1): ``sphere(2)`` unit 3-vectors, ``sphere(3)`` unit quaternions (4 coordinates)."""
    return Space((Part("S", n + 1, weight, antipodal, eps),))


def product(*spaces: Space) -> Space:
    """The product space, parts in the given order."""
    if not spaces:
        raise ValueError("product needs at least one space")
    return Space(tuple(p for s in spaces for p in s.parts))


def from_names(names, antipodal: bool = False) -> Space:
    """A space from component names such as ``("R3", "S3")``; ``antipodal`` applies to S3 parts."""
    parts = []
    for name in names:
        kind, n = name[:1], name[1:]
        if kind not in ("R", "S") or not n.isdigit():
            raise ValueError(f"unknown space component {name!r}; expected like 'R3', 'S2', 'S3'")
        parts.append(euclidean(int(n)) if kind == "R" else sphere(int(n), antipodal=antipodal and n == "3"))
    return product(*parts)


def space_for(name: str, dim: int) -> Space:
    """The state space of a config's ``space`` for ``dim``-coordinate states: ``"euclidean"`` is R^dim,
    otherwise parts joined by ``"x"`` (``"R3xS3"``), whose size must add up to ``dim``."""
    space = euclidean(dim) if name == "euclidean" else from_names(name.split("x"))
    if space.dim != dim:
        raise ValueError(f"space {name!r} has {space.dim} coordinates ({' x '.join(space.names)}), the data has "
                         f"{dim}; set space to match the demonstrations (e.g. 'R3xS3' for position + quaternion)")
    return space


def euclidean_mask(space: Space):
    """``(dim,)`` numpy bool (a constant under ``jit``): True on the coordinates of Euclidean parts (those
    normalised to the workspace box)."""
    return np.concatenate([np.full((p.size,), p.kind == "R") for p in space.parts])


def quaternion_parts(space: Space) -> tuple[slice, ...]:
    """Slices of the S^3 parts (unit quaternions, where q and -q are one rotation)."""
    return tuple(s for p, s in zip(space.parts, space.slices) if p.kind == "S" and p.size == 4)


def canonical_quaternions(x, goals, space: Space):
    """``x (..., dim)`` with each S^3 part's sign chosen nearest the goals' (``goals (n_goals, dim)``).

    q and -q are one rotation; a state learned from demonstrations must start in the hemisphere the
    demonstrations live in. Each quaternion keeps or flips its sign to have a positive dot product with the
    goal quaternion it is most aligned with (in ``|dot|``). Same rotations, different representatives.
    """
    x = jnp.asarray(x)
    for s in quaternion_parts(space):
        q, g = x[..., s], jnp.asarray(goals)[:, s]
        dots = jnp.einsum("...k,gk->...g", q, g)
        best = jnp.take_along_axis(dots, jnp.argmax(jnp.abs(dots), axis=-1)[..., None], axis=-1)
        x = x.at[..., s].set(jnp.where(best < 0, -q, q))
    return x


def uniform_states(key, n: int, space: Space, low=-1.0, high=1.0):
    """``(n, dim)`` random states: uniform in ``[low, high]`` on Euclidean parts, uniform on sphere parts
    (uniform rotations on S^3 parts; pass them through :func:`canonical_quaternions` to pick their sign)."""
    keys = jax.random.split(key, len(space.parts))
    pieces = []
    for k, p in zip(keys, space.parts):
        if p.kind == "R":
            pieces.append(jax.random.uniform(k, (n, p.size), minval=low, maxval=high))
        else:
            pieces.append(normalize(jax.random.normal(k, (n, p.size))))
    return space._join(pieces)


R3 = euclidean(3)
S2 = sphere(2)
S3 = sphere(3)
POSE = product(euclidean(3), sphere(3))  # R^3 x S^3: (px, py, pz, qw, qx, qy, qz)


# ------------------------------------------------------------------------------------------------- quaternions


def quat_conjugate(q):
    """``(w, -x, -y, -z)``, the inverse of a unit quaternion."""
    q = jnp.asarray(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_multiply(p, q):
    """Hamilton product ``p q`` of ``(..., 4)`` quaternions (scalar first); broadcasts."""
    p, q = jnp.asarray(p), jnp.asarray(q)
    pw, px, py, pz = jnp.moveaxis(p, -1, 0)
    qw, qx, qy, qz = jnp.moveaxis(q, -1, 0)
    return jnp.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], axis=-1)


def matrix_from_quat(q):
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalised first; scalar first)."""
    w, x, y, z = jnp.moveaxis(normalize(jnp.asarray(q)), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def quat_from_matrix(R):
    """Unit quaternions ``(..., 4)`` (scalar first, ``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    Shepperd's method: of ``4w^2 = 1 + tr``, ``4x^2 = 1 + 2 R00 - tr``, ``4y^2 = 1 + 2 R11 - tr`` and
    ``4z^2 = 1 + 2 R22 - tr`` (they sum to 4) the largest (>= 1) gives one component by a square root and the
    other three by division, so there is no cancellation near 180-degree rotations. All four candidates are
    computed (with clamped square roots, so the unused ones stay finite) and one is picked with ``jnp.where``;
    no Python branching on values, so it jits, vmaps and differentiates. The result is normalised, which also
    absorbs small non-orthogonality of measured matrices.
    """
    R = jnp.asarray(R)
    R = R.astype(jnp.promote_types(R.dtype, jnp.float32))
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    k = jnp.stack([1 + tr, 1 + 2 * r00 - tr, 1 + 2 * r11 - tr, 1 + 2 * r22 - tr], axis=-1)  # 4 * q_i^2
    s = jnp.sqrt(jnp.maximum(k, 1e-6))  # 2 |q_i|; clamped so the unused candidates stay finite
    sw, sx, sy, sz = jnp.moveaxis(s, -1, 0)
    a, b, c = r21 - r12, r02 - r20, r10 - r01  # 4 w x, 4 w y, 4 w z
    d, e, f = r01 + r10, r02 + r20, r12 + r21  # 4 x y, 4 x z, 4 y z
    candidates = jnp.stack([
        jnp.stack([sw / 2, a / (2 * sw), b / (2 * sw), c / (2 * sw)], axis=-1),
        jnp.stack([a / (2 * sx), sx / 2, d / (2 * sx), e / (2 * sx)], axis=-1),
        jnp.stack([b / (2 * sy), d / (2 * sy), sy / 2, f / (2 * sy)], axis=-1),
        jnp.stack([c / (2 * sz), e / (2 * sz), f / (2 * sz), sz / 2], axis=-1),
    ], axis=-2)  # (..., 4 candidates, 4)
    best = jnp.argmax(k, axis=-1)
    pick = jnp.arange(4) == best[..., None]  # (..., 4) one-hot
    q = jnp.sum(jnp.where(pick[..., None], candidates, 0.0), axis=-2)
    q = jnp.where(q[..., :1] < 0, -q, q)
    return normalize(q)


def quat_angle(q1, q2):
    """Rotation angle in radians, in ``[0, pi]``, between the rotations ``q1`` and ``q2`` (sign-invariant).

    ``2 atan2(|vec(r)|, |w(r)|)`` with ``r = conj(q1) q2`` (normalised inputs): accurate near 0 and pi (no
    arccos), and q and -q give the same angle. The gradient is finite (zero) at identical rotations.
    """
    r = quat_multiply(quat_conjugate(normalize(q1)), normalize(q2))
    return 2.0 * jnp.arctan2(_safe_norm(r[..., 1:]), jnp.abs(r[..., 0]))


def continuous_quaternions(qs):
    """Flip signs along the time axis so that consecutive quaternions have a non-negative dot product.

    ``qs`` is ``(T, 4)``, ``(n_demos, T, 4)`` or any ``(..., T, 4)``; time is axis ``-2``. The first quaternion
    of each sequence keeps its sign; quaternion ``t`` is multiplied by the product of the signs of the raw dots
    ``<q_k, q_{k-1}>``, ``k <= t`` (a zero dot counts as +1), which is a cumulative product, so there is no scan
    and it jits. The rotations are unchanged (q and -q are the same rotation).
    """
    qs = jnp.asarray(qs)
    if qs.ndim < 2 or qs.shape[-1] != 4:
        raise ValueError(f"expected quaternions (..., T, 4), got shape {qs.shape}")
    dots = jnp.sum(qs[..., 1:, :] * qs[..., :-1, :], axis=-1)
    signs = jnp.where(dots < 0, -1.0, 1.0).astype(qs.dtype)
    signs = jnp.concatenate([jnp.ones_like(signs[..., :1]), jnp.cumprod(signs, axis=-1)], axis=-1)
    return qs * signs[..., None]
