"""Quantization of a clip's tracks onto integer lattices, closed loop down the hierarchy.

Rotations. Each coded joint j has a step ``s_j`` in modified Rodrigues parameters (MRP,
``mrp(q) = xyz / (1 + w)``, about a quarter of the angle in radians for small rotations). Going
down the hierarchy one depth level at a time, the joint's target is the local rotation that
lands on the original world rotation given the parent's *decoded* world rotation,
``Q*_j = Ŵ_p⁻¹ · W_j``: the parent's error is corrected by the child instead of piling up down
the chain. Per chunk c (a frame range that decodes on its own) the first frame's target is
quantized as ``a = round(mrp(Q*(t0)) / s)`` (the chunk's reference ``R = mrp⁻¹(a s)``), and every
frame of the chunk relative to it, ``n(t) = round(mrp(R⁻¹ · Q*(t)) / s)``. The decoder rebuilds
``Q̂(t) = mrp⁻¹(a s) · mrp⁻¹(n(t) s)`` from the joint's own integers, no hierarchy needed, and
``mrp⁻¹`` is rational: no trigonometry in decoding.

Translations (joints whose translation changes) are quantized the same way, closed loop too:
the target is the local translation that puts the joint at its original world position given
the parent's decoded transform, ``T*_j = Ŵ_p⁻¹ (P_j - P̂_p)``, and ``n = round(T* / s)``.

MRP of sign-continuous quaternions cover every rotation short of a full turn from the chunk's
reference, as the rotation vector would, at the cost of a division instead of ``atan2``/``sin``;
a joint that turns further within a chunk is coded as the shorter of ``q, -q`` (`_chunk_signs`).
"""

from __future__ import annotations

import numpy as np

from . import quat

__all__ = ["Quantized", "quantize", "splice", "dequantize", "chunk_of_frames"]


class Quantized:
    """Integer lattices of one clip (see the module docstring).

    Attributes (time-major views, made on first use from the joint-major arrays `quantize`
    builds, so the encoder's many trial passes never pay for the transposes):
        rot_joints: ``(R,)`` joints with coded rotations; rot_steps ``(R,)`` in MRP units.
        rot_ref: ``(C, R, 3)`` chunk reference integers; rot_ints ``(T, R, 3)``.
        tr_joints: ``(P,)`` joints with coded translations; tr_steps ``(P,)`` in clip units.
        tr_ints: ``(T, P, 3)``.
        decoded_rotations, decoded_translations: ``(T, J, 4)``, ``(T, J, 3)``, what a decoder
            rebuilds from the integers (tracks not coded hold their first frame's value).
        world_rotations, world_positions: forward kinematics of the decoded motion; ``jm_*``
            are the same joint-major ``(J, T, ...)``.
    """

    _TIME_MAJOR = ("rot_ref", "rot_ints", "tr_ints", "decoded_rotations", "decoded_translations",
                   "world_rotations", "world_positions")

    def __init__(self, rot_joints, rot_steps, tr_joints, tr_steps, rot_bases=None, **joint_major):
        self.rot_joints, self.rot_steps = rot_joints, rot_steps
        self.rot_bases = _identity_bases(rot_joints.size) if rot_bases is None else rot_bases
        self.tr_joints, self.tr_steps = tr_joints, tr_steps
        for k, v in joint_major.items():
            setattr(self, "jm_" + k, v)

    def __getattr__(self, name):
        if name in Quantized._TIME_MAJOR:
            value = np.ascontiguousarray(np.swapaxes(getattr(self, "jm_" + name), 0, 1))
            setattr(self, name, value)
            return value
        raise AttributeError(name)


def splice(base: Quantized, part: Quantized, frames: np.ndarray, chunks: np.ndarray) -> Quantized:
    """``base``, changed in place: its ``frames`` and the references of its ``chunks`` replaced
    by ``part``'s (a `quantize` of just those frames with the same steps, each chunk's first
    frame the first of its frames there, so that references and signs come out as the whole
    clip's would)."""
    for name in Quantized._TIME_MAJOR:
        getattr(base, "jm_" + name)[:, chunks if name == "rot_ref" else frames] = getattr(part, "jm_" + name)
        base.__dict__.pop(name, None)  # a time-major view made earlier is stale now
    return base


def _identity_bases(n: int) -> np.ndarray:
    return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()


def basis_for(mrp: np.ndarray) -> np.ndarray | None:
    """A chart basis for one joint's MRP vectors ``(T, 3)``: the principal axes when the motion
    is about one axis (the second principal variance under 1 % of the first), else None.

    A one-axis joint (a knee, an elbow, ASF bones with one dof) then has one busy lattice
    column instead of two or three correlated ones.
    """
    centred = mrp - mrp.mean(axis=0)
    values, vectors = np.linalg.eigh(centred.T @ centred)
    values, vectors = values[::-1], vectors[:, ::-1]
    if values[0] <= 0 or values[1] > 0.01 * values[0]:
        return None
    if np.linalg.det(vectors) < 0:
        vectors[:, 2] *= -1.0
    return vectors


def _chart(B: np.ndarray):
    """Maps to and from chart coordinates for joint-major ``(n, T, 3)`` vectors and bases
    ``(n, 3, 3)``; the identity costs nothing (most joints have no basis)."""
    if np.array_equal(B, np.broadcast_to(np.eye(3), B.shape)):
        same = lambda v: v  # noqa: E731
        return same, same
    Bt = np.ascontiguousarray(np.swapaxes(B, 1, 2))
    return (lambda p: np.matmul(p, B)), (lambda c: np.matmul(c, Bt))


def chunk_of_frames(starts: np.ndarray, frames: int) -> np.ndarray:
    """Chunk index of every frame, ``(T,)``, for chunks starting at ``starts`` (first is 0)."""
    idx = np.zeros(frames, dtype=np.int64)
    idx[starts[1:]] = 1
    return np.cumsum(idx)


def _chunk_signs(rel: np.ndarray, chunk: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Signs for the rotations relative to their chunk's reference, ``(n, T, 4)`` continuous in
    time: whole chunks flipped so that w >= 0 at their first frame, so the MRP follow the motion
    smoothly. Where a joint turns more than 270 degrees from its reference within a chunk (a
    spin; the MRP of a full turn is infinite) that joint's chunk takes the shorter of q, -q on
    every frame instead (|mrp| <= 1: integers within 1 / step); its integers then jump where it
    crosses 180 degrees, and the decoder restores the sign continuity (`dequantize_joint_major`)."""
    flip = np.where(rel[:, starts, 3] < 0, -1.0, 1.0)[:, chunk]  # (n, T)
    w = rel[..., 3] * flip
    spin = (np.minimum.reduceat(w, starts, axis=1) < _SPIN_W)[:, chunk]  # (n, T)
    flip = np.where(spin, np.where(rel[..., 3] < 0, -1.0, 1.0), flip)
    return rel * flip[..., None]


_SPIN_W = float(np.cos(np.radians(135.0)))  # w of a 270-degree turn


def quantize(skeleton, world_rot, world_pos, rotations, translations, rot_joints, rot_steps,
             tr_joints, tr_steps, chunk_starts, rot_bases=None, force=None) -> Quantized:
    """Quantize closed loop (module docstring). ``world_rot/world_pos`` are the original's FK;
    ``rotations/translations`` its local tracks (tracks not coded keep their first frame).
    ``force = (frames (k,), rotation columns (k,), integers (k, 3))`` sets those rotation
    integers instead of rounding them; everything below them follows closed loop.

    Works on joint-major copies ``(J, T, ...)``: gathering a level's parents then moves
    contiguous blocks (as in `kinematics.forward_kinematics`).
    """
    frames, count = rotations.shape[:2]
    chunk = chunk_of_frames(chunk_starts, frames)
    rot_pos = np.full(count, -1)
    rot_pos[rot_joints] = np.arange(rot_joints.size)
    tr_pos = np.full(count, -1)
    tr_pos[tr_joints] = np.arange(tr_joints.size)
    W = np.ascontiguousarray(np.swapaxes(world_rot, 0, 1))
    Pw = np.ascontiguousarray(np.swapaxes(world_pos, 0, 1))
    # tracks that are not coded decode to their first frame's value on every frame
    dec_rot = np.repeat(np.asarray(rotations[0], dtype=np.float64)[:, None], frames, axis=1)
    dec_tr = np.repeat(np.asarray(translations[0], dtype=np.float64)[:, None], frames, axis=1)
    wr = np.empty_like(dec_rot)
    wp = np.empty_like(dec_tr)
    rot_ref = np.zeros((rot_joints.size, chunk_starts.size, 3), dtype=np.int64)
    rot_ints = np.zeros((rot_joints.size, frames, 3), dtype=np.int64)
    tr_ints = np.zeros((tr_joints.size, frames, 3), dtype=np.int64)
    parents = skeleton.parents
    bases = _identity_bases(rot_joints.size) if rot_bases is None else rot_bases
    for level in skeleton.levels:
        par = parents[level]
        root = par[0] < 0
        coded = level[rot_pos[level] >= 0]
        if coded.size:
            cols = rot_pos[coded]
            if root:
                target = W[coded]
            else:
                target = quat.mul(quat.conj(wr[parents[coded]]), W[coded])
            target = quat.continuous(target, axis=1)
            steps = rot_steps[cols][:, None, None]
            B = bases[cols]  # (n, 3, 3): chart coordinates c = B^T p, p = B c
            to_chart, from_chart = _chart(B)
            first = target[:, chunk_starts]
            first = np.where(first[..., 3:] < 0, -first, first)  # the shorter of q, -q: |mrp| <= 1
            a = np.round(to_chart(quat.to_mrp(first)) / steps)  # (n, C, 3)
            ref = quat.from_mrp(from_chart(a * steps))[:, chunk]  # (n, T, 4)
            rel = _chunk_signs(quat.mul(quat.conj(ref), target), chunk, chunk_starts)
            n = np.round(to_chart(quat.to_mrp(rel)) / steps)
            if force is not None:
                here = np.isin(force[1], cols)
                if here.any():
                    n[np.searchsorted(cols, force[1][here]), force[0][here]] = force[2][here]  # cols increase
            rot_ref[cols] = a
            rot_ints[cols] = n
            dec_rot[coded] = quat.mul(ref, quat.from_mrp(from_chart(n * steps)))
        # world rotations of the whole level, from decoded local ones
        if root:
            wr[level] = dec_rot[level]
        else:
            wr[level] = quat.mul(wr[par], dec_rot[level])
        tcoded = level[tr_pos[level] >= 0]
        if tcoded.size:
            cols = tr_pos[tcoded]
            if root:
                target = Pw[tcoded]
            else:
                tp = parents[tcoded]
                target = quat.rotate(quat.conj(wr[tp]), Pw[tcoded] - wp[tp])
            tsteps = tr_steps[cols][:, None, None]
            n = np.round(target / tsteps)
            tr_ints[cols] = n
            dec_tr[tcoded] = n * tsteps
        if root:
            wp[level] = dec_tr[level]
        else:
            wp[level] = wp[par] + quat.rotate(wr[par], dec_tr[level])
    return Quantized(rot_joints, rot_steps, tr_joints, tr_steps, bases, rot_ref=rot_ref, rot_ints=rot_ints, tr_ints=tr_ints,
                     decoded_rotations=dec_rot, decoded_translations=dec_tr, world_rotations=wr, world_positions=wp)


def dequantize_joint_major(rot_steps, ref_ints, n, rot_bases=None, continuous: bool = True) -> np.ndarray:
    """One chunk's decoded rotations, component-major: ``(R, 4, L)`` from integers ``n (R, 3, L)``
    and the chunk's references ``(R, 3)``; `dequantize`'s formulas to a few ulps (SPEC.md 6.4),
    with signs made continuous along the chunk (``continuous=False``: as E(n) gives them, for a
    few frames that are not consecutive).

    The decoder's hot path, so the frame-independent part is folded into one 4 x 4 matrix per
    joint: with ``p = B (n s)``, ``|p| = s |n|`` (B is a rotation) and
    ``ρ ⊗ E(n) = L(ρ) diag(2 s B, 1) (n, 1 - s²|n|²) / (1 + s²|n|²)``, which leaves a few
    elementwise passes over contiguous rows and one batched matmul.
    """
    s = np.asarray(rot_steps, dtype=np.float64)
    R = s.size
    pr = ref_ints * s[:, None]  # (R, 3)
    scale = np.zeros((R, 4, 4))
    if rot_bases is None:
        scale[:, [0, 1, 2], [0, 1, 2]] = 2.0 * s[:, None]
    else:
        pr = np.einsum("rij,rj->ri", rot_bases, pr)
        scale[:, :3, :3] = rot_bases * (2.0 * s)[:, None, None]
    scale[:, 3, 3] = 1.0
    m = quat.left_matrix(quat.from_mrp(pr)) @ scale  # (R, 4, 4)
    nf = np.asarray(n, dtype=np.float64)
    sq = nf[:, 0] * nf[:, 0]
    sq += nf[:, 1] * nf[:, 1]
    sq += nf[:, 2] * nf[:, 2]
    sq *= (s * s)[:, None]
    inv = 1.0 / (1.0 + sq)
    q = np.empty((R, 4, n.shape[2]))
    np.multiply(nf, inv[:, None], out=q[:, :3])
    np.subtract(1.0, sq, out=q[:, 3])
    q[:, 3] *= inv
    out = np.matmul(m, q)
    # E(n) has w >= 0, so where a joint crosses 180 degrees from its reference the decoded sign
    # flips. Two rotations within 90 degrees of the reference (w >= cos 45°, |p|² <= tan²22.5°)
    # cannot have a negative dot product: only joints that leave that cap are checked.
    far = np.nonzero(sq.max(axis=1) > _CAP)[0] if continuous and n.shape[2] > 1 else _NONE
    if far.size:
        e = out[far]
        dots = np.einsum("rkl,rkl->rl", e[:, :, 1:], e[:, :, :-1])
        flips = np.logical_xor.accumulate(dots < 0, axis=1)  # an odd number of sign changes so far
        if flips.any():
            sign = np.where(flips, -1.0, 1.0)
            out[far, :, 1:] *= sign[:, None, :]
    return out


_CAP = float(np.tan(np.pi / 8) ** 2)
_NONE = np.zeros(0, dtype=np.int64)


def dequantize(rot_steps, rot_ref, rot_ints, tr_steps, tr_ints, chunk_starts, rot_bases=None):
    """Decoded local rotations ``(T, R, 4)`` and translations ``(T, P, 3)`` of the coded tracks."""
    frames = rot_ints.shape[0]
    chunk = chunk_of_frames(chunk_starts, frames)
    p_ref = rot_ref * rot_steps[:, None]  # (C, R, 3)
    p = rot_ints * rot_steps[:, None]  # (T, R, 3)
    if rot_bases is not None:
        idx = np.nonzero(~np.all(rot_bases == np.eye(3), axis=(1, 2)))[0]  # joints with a basis
        if idx.size:
            B = rot_bases[idx]
            p_ref[:, idx] = np.einsum("rij,crj->cri", B, p_ref[:, idx])
            p[:, idx] = np.einsum("rij,trj->tri", B, p[:, idx])
    ref = quat.from_mrp(p_ref)
    rot = quat.mul(ref[chunk], quat.from_mrp(p))
    tr = tr_ints * tr_steps[:, None]
    return rot, tr
