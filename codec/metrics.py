"""Reconstruction error: world joint positions, local rotations, and ACL's virtual-vertex shell.

The encoder's bound is `bound_errors`: ACL's shell (three virtual vertices ``shell`` along
each joint's local axes, object space) and the world position of every joint and end site, on
every frame. In the encoder's own checks each joint carries the points that move rigidly with it
(`JointPoints`: its origin, its shell vertices, the end sites hanging from it), so one number
per bone-frame covers all of them.

Public functions return millimetres (the clip's unit times `Unit.mm`); the ``points_*`` ones
work in the clip's units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .kinematics import forward_kinematics
from .skeleton import Skeleton

__all__ = ["PoseError", "pose_error", "BoundErrors", "bound_errors", "shell_errors", "matrix_columns", "JointPoints",
           "point_errors", "points_worst", "world_points", "vertex_names", "ACL_SHELL_MM"]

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
    """World positions of every joint, then every end site: ``(T, J + E, 3)``."""
    return _with_end_sites(skeleton, *forward_kinematics(skeleton, rotations, translations))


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


@dataclass(frozen=True)
class BoundErrors:
    """What the encoder's bound covers, measured on a decoded clip (millimetres).

    Attributes:
        shell_mm: ``(T, J)`` ACL's shell error of every joint and frame.
        position_mm: ``(T, J + E)`` world position error of every joint, then every end site.
        point_names: the ``J + E`` names of ``position_mm``'s columns (end sites as ``name/end``).
        joint_names: the ``J`` names of ``shell_mm``'s columns.
    """

    shell_mm: np.ndarray
    position_mm: np.ndarray
    point_names: tuple
    joint_names: tuple

    @property
    def max_mm(self) -> float:
        """The number the bound limits: the larger of the two maxima."""
        return max(float(self.shell_mm.max()), float(self.position_mm.max()))

    def worst(self) -> tuple[str, str, int, float]:
        """``(metric, joint or end site, frame, mm)`` where ``max_mm`` happens; metric is
        ``"shell"`` or ``"position"``."""
        shell = np.unravel_index(int(np.argmax(self.shell_mm)), self.shell_mm.shape)
        pos = np.unravel_index(int(np.argmax(self.position_mm)), self.position_mm.shape)
        if self.shell_mm[shell] >= self.position_mm[pos]:
            return "shell", self.joint_names[shell[1]], int(shell[0]), float(self.shell_mm[shell])
        return "position", self.point_names[pos[1]], int(pos[0]), float(self.position_mm[pos])


def bound_errors(source, decoded, shell_mm: float = ACL_SHELL_MM) -> BoundErrors:
    """The errors the encoder's bound holds on: ``decoded`` (a `Clip`, or ``(rotations (T, J,
    4), translations (T, J, 3))``) against the clip ``source``, every frame."""
    sk = source.skeleton
    rot, tr = (decoded.rotations, decoded.translations) if hasattr(decoded, "rotations") else decoded
    mm = source.unit.mm
    wra, wpa = forward_kinematics(sk, source.rotations, source.translations)
    wrb, wpb = forward_kinematics(sk, rot, tr)
    shell = shell_from_world(wra, wpa, wrb, wpb, shell_mm / mm) * mm
    dist = np.linalg.norm(_with_end_sites(sk, wra, wpa) - _with_end_sites(sk, wrb, wpb), axis=-1) * mm
    return BoundErrors(shell, dist, tuple(vertex_names(sk)), tuple(sk.names))


def _with_end_sites(skeleton, wr, wp):
    par = skeleton.end_site_parents
    if par.size == 0:
        return wp
    return np.concatenate([wp, wp[:, par] + quat.rotate(wr[:, par], skeleton.end_site_offsets[None])], axis=1)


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


@dataclass(frozen=True, eq=False)
class JointPoints:
    """The points each joint carries in the encoder's bound check, in its own frame: its origin
    (the joint's world position), ACL's three shell vertices, and the end sites hanging from it.

    Attributes:
        shell: the shell distance, clip units.
        ends: ``(J, K, 3)`` each joint's end-site offsets, padded with zeros (the origin, which
            is checked anyway); K is the most end sites any joint has, 0 when none has one.
        has_ends: ``(J,)`` joints with at least one end site.
        reach: ``(J,)`` the farthest of a joint's points from its origin.
    """

    shell: float
    ends: np.ndarray
    has_ends: np.ndarray
    reach: np.ndarray

    @classmethod
    def of(cls, skeleton: Skeleton, shell: float) -> "JointPoints":
        count = skeleton.joint_count
        par = skeleton.end_site_parents
        per = np.bincount(par, minlength=count)
        ends = np.zeros((count, int(per.max(initial=0)), 3))
        if par.size:
            order = np.argsort(par, kind="stable")
            slot = np.arange(par.size) - np.searchsorted(par[order], par[order])  # rank among its joint's end sites
            ends[par[order], slot] = skeleton.end_site_offsets[order]
        reach = np.maximum(shell, np.linalg.norm(ends, axis=-1).max(axis=1, initial=0.0))
        return cls(float(shell), ends, per > 0, reach)


def point_errors(wra, wpa, wrb, wpb, points: JointPoints, joints) -> np.ndarray:
    """Per bone-frame, the largest distance between a point of the joint (`JointPoints`) moved
    by the original (a) and by the decoded (b) world transform. ``joints``: each element's
    joint index, an integer array broadcasting to the output shape (``wra.shape[:-1]``
    broadcast with ``wrb.shape[:-1]``)."""
    dp = wpa - wpb
    err = np.maximum(shell_from_world(wra, wpa, wrb, wpb, points.shell), np.sqrt(np.einsum("...k,...k->...", dp, dp)))
    if points.ends.shape[1]:
        jb = np.broadcast_to(joints, err.shape)
        idx = np.nonzero(points.has_ends[jb])
        if idx[0].size:
            shape = err.shape
            qa, qb = np.broadcast_to(wra, shape + (4,))[idx], np.broadcast_to(wrb, shape + (4,))[idx]
            o = points.ends[jb[idx]]  # (n, K, 3)
            d = quat.rotate(qa[:, None], o) - quat.rotate(qb[:, None], o) + np.broadcast_to(dp, shape + (3,))[idx][:, None]
            err[idx] = np.maximum(err[idx], np.sqrt(np.einsum("nkr,nkr->nk", d, d)).max(axis=1))
    return err


def points_worst(wra, wpa, wrb, wpb, points: JointPoints, joints, top: int = 1) -> np.ndarray:
    """Like `point_errors` (all four arrays of one shape), but exact only where a bone-frame
    could be among the ``top`` worst: elsewhere it holds a cheap upper bound that is at most the
    ``top``-th largest value. ``max`` and ``argmax`` of the result are exact (and the ``top``
    largest values); the encoder's bound check needs nothing else.

    The bound: a point at distance r from the joint moves by at most
    ``|ΔR v| + |Δp| <= 2 r sin(θ/2) + |Δp|``, with θ the angle between the two rotations,
    ``sin(θ/2) = sqrt(1 - (qa·qb)²)``, and r the joint's reach.
    """
    dot = np.abs(np.einsum("...k,...k->...", wra, wrb))
    dp = wpa - wpb
    jb = np.broadcast_to(joints, dot.shape)
    upper = 2.0 * points.reach[jb] * np.sqrt(np.maximum(0.0, 1.0 - dot * dot)) + np.sqrt(np.einsum("...k,...k->...", dp, dp))
    out = upper.copy()
    done = np.zeros(upper.shape, dtype=bool)
    level = 0.5 * float(upper.max())
    while True:  # exact where the bound reaches the level; then everything above the exact top-th
        todo = (upper >= level) & ~done
        if todo.any():
            idx = np.nonzero(todo)
            out[idx] = point_errors(wra[idx], wpa[idx], wrb[idx], wpb[idx], points, jb[idx])
            done[idx] = True
        exact = out[done]
        if exact.size == out.size:
            return out
        if exact.size < top:  # fewer than top known exactly: lower the level
            level *= 0.5
            continue
        kth = float(exact.max()) if top == 1 else float(np.partition(exact, exact.size - top)[exact.size - top])
        if not ((upper > kth) & ~done).any():
            return out
        level = kth
