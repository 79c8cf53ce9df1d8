"""Quantization of a clip's tracks onto integer lattices, closed loop down the hierarchy.

Rotations. Each coded joint j has a step ``s_j`` (radians). Going down the hierarchy one depth
level at a time, the joint's target is the local rotation that lands on the original world
rotation given the parent's *decoded* world rotation, ``Q*_j = Ŵ_p⁻¹ · W_j``: the parent's error
is corrected by the child instead of piling up down the chain. Per chunk c (a frame range that
decodes on its own) the first frame's target is quantized in the chart of the identity,
``a = round(log(Q*(t0)) / s)`` (the chunk's reference ``R = exp(a s)``), and every frame of the
chunk relative to it, ``n(t) = round(log(R⁻¹ · Q*(t)) / s)``. The decoder rebuilds
``Q̂(t) = exp(a s) · exp(n(t) s)`` from the joint's own integers, no hierarchy needed.

Translations (joints whose translation changes) are quantized the same way, closed loop too:
the target is the local translation that puts the joint at its original world position given
the parent's decoded transform, ``T*_j = Ŵ_p⁻¹ (P_j - P̂_p)``, and ``n = round(T* / s)``.

Here ``log`` is the rotation vector with angle ``2 atan2(|u|, w)`` of sign-continuous
quaternions (so up to 2π inside a chunk), and ``exp`` its inverse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat

__all__ = ["Quantized", "quantize", "dequantize", "chunk_of_frames", "log_continuous"]


@dataclass
class Quantized:
    """Integer lattices of one clip (see the module docstring).

    Attributes:
        rot_joints: ``(R,)`` joints with coded rotations; rot_steps ``(R,)`` radians.
        rot_ref: ``(C, R, 3)`` chunk reference integers; rot_ints ``(T, R, 3)``.
        tr_joints: ``(P,)`` joints with coded translations; tr_steps ``(P,)`` in clip units.
        tr_ints: ``(T, P, 3)``.
        decoded_rotations, decoded_translations: ``(T, J, 4)``, ``(T, J, 3)``, what a decoder
            rebuilds from the integers (constant tracks filled in).
    """

    rot_joints: np.ndarray
    rot_steps: np.ndarray
    rot_ref: np.ndarray
    rot_ints: np.ndarray
    tr_joints: np.ndarray
    tr_steps: np.ndarray
    tr_ints: np.ndarray
    decoded_rotations: np.ndarray
    decoded_translations: np.ndarray


def chunk_of_frames(starts: np.ndarray, frames: int) -> np.ndarray:
    """Chunk index of every frame, ``(T,)``, for chunks starting at ``starts`` (first is 0)."""
    idx = np.zeros(frames, dtype=np.int64)
    idx[starts[1:]] = 1
    return np.cumsum(idx)


def log_continuous(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of quaternions without taking the shorter of q and -q (angle in [0, 2π])."""
    u = q[..., :3]
    s = np.sqrt(np.einsum("...k,...k->...", u, u))
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(np.abs(q[..., 3]) > 0, q[..., 3], 1.0), angle / np.where(small, 1.0, s))
    return u * scale[..., None]


def _sign_continuous_chunks(q: np.ndarray, chunk: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Signs continuous in time inside each chunk, with w >= 0 at every chunk's first frame."""
    q = quat.continuous(q, axis=0)
    first_w = q[starts][..., 3]  # (C, n)
    flip = np.where(first_w < 0, -1.0, 1.0)[chunk]  # (T, n)
    return q * flip[..., None]


def quantize(skeleton, world_rot, world_pos, rotations, translations, rot_joints, rot_steps,
             tr_joints, tr_steps, chunk_starts) -> Quantized:
    """Quantize closed loop (module docstring). ``world_rot/world_pos`` are the original's FK;
    ``rotations/translations`` its local tracks (constant tracks are copied from them)."""
    frames, count = rotations.shape[:2]
    chunk = chunk_of_frames(chunk_starts, frames)
    rot_pos = np.full(count, -1)
    rot_pos[rot_joints] = np.arange(rot_joints.size)
    tr_pos = np.full(count, -1)
    tr_pos[tr_joints] = np.arange(tr_joints.size)
    dec_rot = np.array(rotations, dtype=np.float64, copy=True)
    dec_tr = np.array(translations, dtype=np.float64, copy=True)
    wr = np.empty_like(dec_rot)
    wp = np.empty_like(dec_tr)
    rot_ref = np.zeros((chunk_starts.size, rot_joints.size, 3), dtype=np.int64)
    rot_ints = np.zeros((frames, rot_joints.size, 3), dtype=np.int64)
    tr_ints = np.zeros((frames, tr_joints.size, 3), dtype=np.int64)
    parents = skeleton.parents
    for level in skeleton.levels:
        par = parents[level]
        root = par[0] < 0
        coded = level[rot_pos[level] >= 0]
        if coded.size:
            cols = rot_pos[coded]
            if root:
                target = world_rot[:, coded]
            else:
                target = quat.mul(quat.conj(wr[:, parents[coded]]), world_rot[:, coded])
            target = quat.continuous(target, axis=0)
            steps = rot_steps[cols]
            a = np.round(quat.log(target[chunk_starts]) / steps[:, None])  # (C, n, 3)
            ref = quat.exp(a * steps[:, None])
            rel = _sign_continuous_chunks(quat.mul(quat.conj(ref[chunk]), target), chunk, chunk_starts)
            n = np.round(log_continuous(rel) / steps[:, None])
            rot_ref[:, cols] = a
            rot_ints[:, cols] = n
            dec_rot[:, coded] = quat.mul(ref[chunk], quat.exp(n * steps[:, None]))
        # world rotations of the whole level, from decoded local ones
        if root:
            wr[:, level] = dec_rot[:, level]
        else:
            wr[:, level] = quat.mul(wr[:, par], dec_rot[:, level])
        tcoded = level[tr_pos[level] >= 0]
        if tcoded.size:
            cols = tr_pos[tcoded]
            if root:
                target = world_pos[:, tcoded]
            else:
                tp = parents[tcoded]
                target = quat.rotate(quat.conj(wr[:, tp]), world_pos[:, tcoded] - wp[:, tp])
            n = np.round(target / tr_steps[cols][:, None])
            tr_ints[:, cols] = n
            dec_tr[:, tcoded] = n * tr_steps[cols][:, None]
        if root:
            wp[:, level] = dec_tr[:, level]
        else:
            wp[:, level] = wp[:, par] + quat.rotate(wr[:, par], dec_tr[:, level])
    return Quantized(rot_joints, rot_steps, rot_ref, rot_ints, tr_joints, tr_steps, tr_ints, dec_rot, dec_tr)


def dequantize(rot_steps, rot_ref, rot_ints, tr_steps, tr_ints, chunk_starts):
    """Decoded local rotations ``(T, R, 4)`` and translations ``(T, P, 3)`` of the coded tracks."""
    frames = rot_ints.shape[0]
    chunk = chunk_of_frames(chunk_starts, frames)
    ref = quat.exp(rot_ref * rot_steps[:, None])
    rot = quat.mul(ref[chunk], quat.exp(rot_ints * rot_steps[:, None]))
    tr = tr_ints * tr_steps[:, None]
    return rot, tr
