"""A source file's channel values to local rotations and translations: the readers' math.

`formats.bvh` and `formats.acclaim` read text into a ``(T, W)`` array of channel values and call
these; a lossless clip (`codec.lossless_clip`) decodes the same values from its integers and
calls them too, so its motion is the reader's, bit for bit.
"""

from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton

__all__ = ["channel_layout", "bvh_motion", "amc_motion", "amc_columns", "ROT_DOFS", "POS_DOFS"]

ROT_DOFS = ("rx", "ry", "rz")
POS_DOFS = ("tx", "ty", "tz")

_BLOCK = 1 << 18  # channel values converted at a time: bounds the temporaries of long clips


def channel_layout(skeleton: Skeleton):
    """Every joint's channel columns, grouped for vectorized work: ``{rotation order: (joints,
    (n, k) columns)}`` with joints ascending, and ``{position axis 0-2: (joints, columns)}``."""
    chans = skeleton.channels
    first = np.cumsum([0] + [len(c) for c in chans])[:-1]
    by_layout: dict[tuple[str, ...], list[int]] = {}
    for j, ch in enumerate(chans):
        by_layout.setdefault(ch, []).append(j)
    rot: dict[str, list] = {}
    pos: dict[int, list] = {}
    for ch, joints in by_layout.items():
        joints = np.array(joints, dtype=np.int64)
        c0 = first[joints]
        ks = [k for k, c in enumerate(ch) if c in ROTATION_CHANNELS]
        if ks:
            rot.setdefault("".join(ch[k][0] for k in ks), []).append((joints, c0[:, None] + np.array(ks)))
        for k, c in enumerate(ch):
            if c in POSITION_CHANNELS:
                pos.setdefault("XYZ".index(c[0]), []).append((joints, c0 + k))
    rot_groups = {}
    for axes, parts in rot.items():
        joints = np.concatenate([p[0] for p in parts])
        order = np.argsort(joints, kind="stable")
        rot_groups[axes] = (joints[order], np.concatenate([p[1] for p in parts])[order])
    pos_groups = {a: (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])) for a, parts in pos.items()}
    return rot_groups, pos_groups


def bvh_motion(skeleton: Skeleton, values: np.ndarray):
    """BVH channel values ``(T, W)`` in skeleton channel order to ``(rotations (T, J, 4),
    translations (T, J, 3), euler hint (T, J, 3))``: rotation channels compose in file order as
    intrinsic rotations (degrees); position channels replace the OFFSET on their axes."""
    frames = values.shape[0]
    count = skeleton.joint_count
    rotations = np.zeros((frames, count, 4))
    rotations[..., 3] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (frames, count, 3)).copy()
    hint = np.zeros((frames, count, 3))
    rot_groups, pos_groups = channel_layout(skeleton)
    for axis, (joints, cols) in pos_groups.items():
        translations[:, joints, axis] = values[:, cols]
    step = max(1, _BLOCK // max(1, values.shape[1]))
    for axes, (joints, cols) in rot_groups.items():
        for t in range(0, frames, step):
            angles = values[t: t + step, cols]  # (block, n, k)
            rotations[t: t + step, joints] = quat.from_euler(angles, axes)
            hint[t: t + step, joints, : len(axes)] = angles
    return rotations, translations, hint


def amc_columns(dofs) -> dict:
    """AMC value layout: ``{joint: (first column, count)}`` for the joints with degrees of
    freedom, in joint order (the layout of `amc_motion`'s values)."""
    out, col = {}, 0
    for j, dof in enumerate(dofs):
        if dof:
            out[j] = (col, len(dof))
            col += len(dof)
    return out


def amc_motion(skeleton: Skeleton, dofs, axes: np.ndarray, values: np.ndarray, degrees: bool):
    """AMC values ``(T, W)`` (joints in order, each its dofs in its ``dof`` order) to local
    rotations ``C M C^-1`` (``C`` the joint's ASF axis, ``axes (J, 4)``; ``M`` the Euler angles
    applied in dof order, extrinsic) and translations (the root's are absolute)."""
    frames = values.shape[0]
    count = skeleton.joint_count
    rotations = np.zeros((frames, count, 4))
    rotations[..., 3] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (frames, count, 3)).copy()
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for j, (c0, n) in amc_columns(dofs).items():
        dof = dofs[j]
        order = "".join(d[1] for d in dof if d in ROT_DOFS)
        if order:
            cols = [c0 + k for k, d in enumerate(dof) if d in ROT_DOFS]
            groups.setdefault(order, []).append((j, cols))
        for k, d in enumerate(dof):
            if d in POS_DOFS:  # root only (bones with translation dofs are rejected by read_asf)
                # AMC root translations are absolute (the ASF position is the rest pose only)
                translations[:, j, "xyz".index(d[1])] = values[:, c0 + k]
    step = max(1, _BLOCK // max(1, values.shape[1]))
    for order, members in groups.items():
        joints = [m[0] for m in members]
        cols = np.array([m[1] for m in members])
        c = axes[joints]
        cc = quat.conj(c)
        for t in range(0, frames, step):
            m = quat.from_euler(values[t: t + step, cols], order, degrees=degrees)  # (block, n, 4), extrinsic
            rotations[t: t + step, joints] = quat.mul(quat.mul(c, m), cc)
    return rotations, translations
