"""Vectorized unit-quaternion arithmetic on plain arrays, scalar-last ``(x, y, z, w)`` like scipy.

Why not `scipy.spatial.transform.Rotation` here: composing 310,000 rotations through Rotation
objects took 0.4 s on the dev machine (object construction and normalisation on every call),
forty times the forward-kinematics budget. These few formulas on ``(..., 4)`` arrays do the same
in a few milliseconds. Everything else (Euler angles, matrices) goes through scipy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mul", "conj", "rotate", "normalize", "continuous", "log", "exp", "identity", "angle", "from_euler", "to_mrp", "from_mrp", "left_matrix"]


def identity(shape: tuple[int, ...]) -> np.ndarray:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 3] = 1.0
    return q


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b, then a), broadcasting over leading axes."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def left_matrix(a: np.ndarray) -> np.ndarray:
    """The 4 x 4 matrices ``(..., 4, 4)`` with ``left_matrix(a) @ b == mul(a, b)`` for xyzw
    columns ``b``: one matmul applies a fixed rotation to many quaternions."""
    return a[..., _LEFT_INDEX] * _LEFT_SIGN


# rows of left_matrix: (w, -z, y, x), (z, w, -x, y), (-y, x, w, z), (-x, -y, -z, w)
_LEFT_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_LEFT_SIGN = np.array([[1.0, -1, 1, 1], [1, 1, -1, 1], [-1, 1, 1, 1], [-1, -1, -1, 1]])


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate, the inverse of a unit quaternion."""
    out = q.copy()
    out[..., :3] *= -1.0
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # t = 2 (u x v); v' = v + w t + u x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale to unit length along the last axis."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions have a non-negative dot.

    q and -q are the same rotation; interpolation and prediction need the nearer one.
    """
    q = np.moveaxis(np.array(q, dtype=float, copy=True), axis, 0)
    if q.shape[0] > 1:
        dots = np.einsum("t...k,t...k->t...", q[1:], q[:-1])
        flips = np.cumsum(dots < 0.0, axis=0) % 2 == 1
        q[1:][flips] *= -1.0
    return np.moveaxis(q, 0, axis)


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians) of unit quaternions, ``(..., 3)``.

    Takes the shorter of q and -q, so the angle is in [0, pi].
    """
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    # angle / sin(angle / 2) -> 2 as s -> 0; use the series there to stay exact near identity
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(q[..., 3], 1e-300), angle / np.where(small, 1.0, s))
    return q[..., :3] * scale[..., None]


def exp(v: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation vectors ``v (..., 3)``."""
    theta = np.linalg.norm(v, axis=-1)
    half = 0.5 * theta
    small = theta < 1e-8
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    out = np.empty(v.shape[:-1] + (4,))
    out[..., :3] = v * k[..., None]
    out[..., 3] = np.cos(half)
    return out


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in radians, in [0, pi], of unit quaternions."""
    return 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))


def from_euler(angles: np.ndarray, axes: str, degrees: bool = True) -> np.ndarray:
    """Quaternions of Euler angles ``(..., len(axes))``.

    Upper-case ``axes`` (``"ZXY"``) are intrinsic, ``R = Rz · Rx · Ry``, the BVH reading;
    lower-case are extrinsic (about fixed axes, the first applied first), as scipy's
    `Rotation.from_euler` defines them. Same results as scipy, about 50 times faster on the
    hundreds of thousands of triples a mocap file holds.
    """
    a = np.asarray(angles, dtype=np.float64)
    if degrees:
        a = np.deg2rad(a)
    half = 0.5 * a
    s, c = np.sin(half), np.cos(half)
    order = range(len(axes)) if axes.isupper() else reversed(range(len(axes)))
    out = None
    for k in order:
        e = np.zeros(a.shape[:-1] + (4,))
        e[..., "xyz".index(axes[k].lower())] = s[..., k]
        e[..., 3] = c[..., k]
        out = e if out is None else mul(out, e)
    return out


def to_mrp(q: np.ndarray) -> np.ndarray:
    """Modified Rodrigues parameters ``xyz / (1 + w)`` (= axis * tan(angle / 4)), ``(..., 3)``.

    Defined for every rotation short of a full turn from the identity along q's sign, which is
    why the lattice takes it of sign-continuous quaternions relative to a chunk reference.
    """
    return q[..., :3] / (1.0 + q[..., 3:4])


def from_mrp(p: np.ndarray) -> np.ndarray:
    """Unit quaternions of modified Rodrigues parameters: ``(2 p, 1 - |p|²) / (1 + |p|²)``.

    Rational: no trigonometry and no square root, which makes decoding cheap.
    """
    sq = np.einsum("...k,...k->...", p, p)[..., None]
    inv = 1.0 / (1.0 + sq)
    out = np.empty(p.shape[:-1] + (4,))
    out[..., :3] = (2.0 * inv) * p
    out[..., 3:] = (1.0 - sq) * inv
    return out
