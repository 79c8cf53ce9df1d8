"""Reconstruction error: world joint positions, local rotations, and ACL's virtual-vertex shell.

All distances come back in millimetres (the clip's unit times `Unit.mm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .kinematics import forward_kinematics
from .skeleton import Skeleton

__all__ = ["PoseError", "pose_error", "shell_errors", "matrix_columns", "ACL_SHELL_MM"]

# ACL's default metric: virtual vertices 3 cm along each bone's local axes.
ACL_SHELL_MM = 30.0


@dataclass(frozen=True)
class PoseError:
    """Errors of a reconstruction against the original.

    Attributes:
        max_mm, mean_mm: world joint position error (joints and end sites), over all frames.
        max_rotation_deg: largest local joint rotation error.
        per_frame_mm: ``(T,)`` worst joint position error of each frame.
        worst_joint, worst_frame: where ``max_mm`` happens (joint name; end sites as ``name/end``).
    """

    max_mm: float
    mean_mm: float
    max_rotation_deg: float
    per_frame_mm: np.ndarray
    worst_joint: str
    worst_frame: int

    def to_dict(self) -> dict:
        return {
            "max_mm": self.max_mm,
            "mean_mm": self.mean_mm,
            "max_rotation_deg": self.max_rotation_deg,
            "worst_joint": self.worst_joint,
            "worst_frame": self.worst_frame,
        }


def world_points(skeleton: Skeleton, rotations, translations) -> np.ndarray:
    wr, wp = forward_kinematics(skeleton, rotations, translations)
    if skeleton.end_site_parents.size == 0:
        return wp
    par = skeleton.end_site_parents
    tips = wp[:, par] + quat.rotate(wr[:, par], skeleton.end_site_offsets[None])
    return np.concatenate([wp, tips], axis=1)


def vertex_names(skeleton: Skeleton) -> list[str]:
    return list(skeleton.names) + [skeleton.names[p] + "/end" for p in skeleton.end_site_parents]


def pose_error(clip, rotations: np.ndarray, translations: np.ndarray) -> PoseError:
    """Errors of motion ``rotations (T, J, 4)``, ``translations (T, J, 3)`` against ``clip``."""
    sk = clip.skeleton
    mm = clip.unit.mm
    a = world_points(sk, clip.rotations, clip.translations)
    b = world_points(sk, rotations, translations)
    dist = np.linalg.norm(a - b, axis=-1) * mm  # (T, V)
    rel = quat.mul(quat.conj(clip.rotations), rotations)
    rot_err = np.degrees(quat.angle(rel))
    t, v = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return PoseError(
        max_mm=float(dist.max()),
        mean_mm=float(dist.mean()),
        max_rotation_deg=float(rot_err.max()),
        per_frame_mm=dist.max(axis=1),
        worst_joint=vertex_names(sk)[v],
        worst_frame=int(t),
    )


def matrix_columns(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(..., 4)``, component-major: ``(3, 3, ...)`` with
    ``m[r, k]`` the r-th coordinate of the image of axis k. Component-major keeps every entry a
    contiguous array, which is what the shell metric reads."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty((3, 3) + q.shape[:-1])
    m[0, 0] = 1 - 2 * (yy + zz)
    m[0, 1] = 2 * (xy - wz)
    m[0, 2] = 2 * (xz + wy)
    m[1, 0] = 2 * (xy + wz)
    m[1, 1] = 1 - 2 * (xx + zz)
    m[1, 2] = 2 * (yz - wx)
    m[2, 0] = 2 * (xz - wy)
    m[2, 1] = 2 * (yz + wx)
    m[2, 2] = 1 - 2 * (xx + yy)
    return m


def shell_errors(skeleton: Skeleton, rot_a, tr_a, rot_b, tr_b, shell: float) -> np.ndarray:
    """ACL's error per bone and frame ``(T, J)``, in the units of the translations.

    Each bone's object-space transform moves three virtual vertices at distance ``shell`` along
    its local x, y and z axes; the error is the largest distance between a vertex moved by the
    original (a) and by the decoded (b) transform.
    """
    wra, wpa = forward_kinematics(skeleton, rot_a, tr_a)
    wrb, wpb = forward_kinematics(skeleton, rot_b, tr_b)
    return shell_from_world(wra, wpa, wrb, wpb, shell)


def shell_from_world(wra, wpa, wrb, wpb, shell: float) -> np.ndarray:
    """`shell_errors` from world rotations and positions already computed; ``wra`` may be given
    as its `matrix_columns` already (the encoder checks many candidates against one original)."""
    ma = wra if wra.ndim == wpa.ndim + 1 else matrix_columns(wra)
    mb = matrix_columns(wrb)
    dp = wpa - wpb
    worst = None
    for k in range(3):  # the vertex on axis k
        sq = None
        for r in range(3):
            d = (ma[r, k] - mb[r, k]) * shell + dp[..., r]
            sq = d * d if sq is None else sq + d * d
        worst = sq if worst is None else np.maximum(worst, sq)
    return np.sqrt(worst)


def shell_worst(wra, wpa, wrb, wpb, shell: float) -> np.ndarray:
    """Like `shell_from_world` (quaternions ``(..., 4)`` and positions ``(..., 3)``), but exact
    only where a bone-frame could be the worst: elsewhere it holds a cheap upper bound that is
    below the true maximum. ``max`` and ``argmax`` of the result are exact; the encoder's bound
    check needs nothing else.

    The bound: a vertex moves by at most ``|ΔR v| + |Δp| <= 2 shell sin(θ/2) + |Δp|``, with θ the
    angle between the two rotations, ``sin(θ/2) = sqrt(1 - (qa·qb)²)``.
    """
    dot = np.abs(np.einsum("...k,...k->...", wra, wrb))
    dp = wpa - wpb
    upper = 2.0 * shell * np.sqrt(np.maximum(0.0, 1.0 - dot * dot)) + np.sqrt(np.einsum("...k,...k->...", dp, dp))
    out = upper.copy()
    done = np.zeros(upper.shape, dtype=bool)
    level = 0.5 * float(upper.max())
    while True:  # exact where the bound reaches the level; then everything above the exact max
        todo = (upper >= level) & ~done
        if todo.any():
            idx = np.nonzero(todo)
            out[idx] = shell_from_world(wra[idx], wpa[idx], wrb[idx], wpb[idx], shell)
            done[idx] = True
        exact_max = float(out[done].max()) if done.any() else 0.0
        if not ((upper > exact_max) & ~done).any():
            return out
        level = exact_max
