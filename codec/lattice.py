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

__all__ = ["Quantized", "quantize", "splice", "dequantize", "chunk_of_frames", "bases_for"]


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


def bases_for(mrp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chart bases for joints' MRP vectors ``(n, T, 3)``: ``(found (n,), bases (n, 3, 3))``, a
    joint's principal axes where its motion is about one axis (the second principal variance
    under 1 % of the first), as right-handed columns.

    A one-axis joint (a knee, an elbow, ASF bones with one dof) then has one busy lattice
    column instead of two or three correlated ones.
    """
    centred = mrp - mrp.mean(axis=1, keepdims=True)
    values, vectors = np.linalg.eigh(np.matmul(np.swapaxes(centred, 1, 2), centred))
    values, vectors = values[:, ::-1], vectors[:, :, ::-1].copy()
    found = (values[:, 0] > 0) & (values[:, 1] <= 0.01 * values[:, 0])
    vectors[np.linalg.det(vectors) < 0, :, 2] *= -1.0
    return found, vectors


def _to_chart(p: np.ndarray, Bt: np.ndarray, has: np.ndarray) -> np.ndarray:
    """Chart coordinates ``c = B^T p`` of component-major vectors ``(n, 3, T)``, for the joints
    ``has`` that have a basis (the others are the identity: left as they are)."""
    if not has.any():
        return p
    out = p.copy()
    out[has] = np.matmul(Bt[has], p[has])
    return out


def _from_chart(c: np.ndarray, B: np.ndarray, has: np.ndarray) -> np.ndarray:
    """``p = B c``, the inverse of `_to_chart`."""
    if not has.any():
        return c
    out = c.copy()
    out[has] = np.matmul(B[has], c[has])
    return out


# Quaternion arithmetic on component-major arrays ``(n, 4, T)``: each component is a contiguous
# row, where `quat` works on ``(..., 4)``. For the few frames a repair re-quantizes, numpy's cost
# per call is what counts, and a strided component costs several times a contiguous one.
def _mul(a, b):
    """Hamilton product ``a * b`` of ``(n, 4, T)`` arrays (`quat.mul`'s formulas, in its order)."""
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    o = out[:, 0]
    np.multiply(aw, bx, out=o); o += ax * bw; o += ay * bz; o -= az * by
    o = out[:, 1]
    np.multiply(aw, by, out=o); o -= ax * bz; o += ay * bw; o += az * bx
    o = out[:, 2]
    np.multiply(aw, bz, out=o); o += ax * by; o -= ay * bx; o += az * bw
    o = out[:, 3]
    np.multiply(aw, bw, out=o); o -= ax * bx; o -= ay * by; o -= az * bz
    return out


def _mul_conj(a, b):
    """``conj(a) * b`` of ``(n, 4, T)`` arrays."""
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    o = out[:, 0]
    np.multiply(aw, bx, out=o); o -= ax * bw; o -= ay * bz; o += az * by
    o = out[:, 1]
    np.multiply(aw, by, out=o); o += ax * bz; o -= ay * bw; o -= az * bx
    o = out[:, 2]
    np.multiply(aw, bz, out=o); o -= ax * by; o += ay * bx; o -= az * bw
    o = out[:, 3]
    np.multiply(aw, bw, out=o); o += ax * bx; o += ay * by; o += az * bz
    return out


def _rotate(q, v, inverse: bool = False):
    """Vectors ``v (n, 3, T)`` rotated by ``q (n, 4, T)`` (by its inverse with ``inverse``),
    `quat.rotate`'s formulas."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    if inverse:
        x, y, z = -x, -y, -z
    vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q[:, :3].shape, v.shape))
    out[:, 0] = vx + w * tx + (y * tz - z * ty)
    out[:, 1] = vy + w * ty + (z * tx - x * tz)
    out[:, 2] = vz + w * tz + (x * ty - y * tx)
    return out


def _to_mrp(q):
    return q[:, :3] / (1.0 + q[:, 3:4])


def _from_mrp(p):
    sq = p[:, 0] * p[:, 0]
    sq += p[:, 1] * p[:, 1]
    sq += p[:, 2] * p[:, 2]
    inv = 1.0 / (1.0 + sq)
    out = np.empty((p.shape[0], 4) + p.shape[2:])
    np.multiply(p, (2.0 * inv)[:, None], out=out[:, :3])
    np.multiply(1.0 - sq, inv, out=out[:, 3])
    return out


def _continuous(q):
    """Signs of ``(n, 4, T)`` flipped along T so that consecutive quaternions have a
    non-negative dot (`quat.continuous`)."""
    if q.shape[2] < 2:
        return q
    a, b = q[:, :, 1:], q[:, :, :-1]
    dots = a[:, 0] * b[:, 0]
    dots += a[:, 1] * b[:, 1]
    dots += a[:, 2] * b[:, 2]
    dots += a[:, 3] * b[:, 3]
    neg = dots < 0.0
    if not neg.any():
        return q
    sign = np.ones(q.shape[::2])
    sign[:, 1:][np.cumsum(neg, axis=1) % 2 == 1] = -1.0
    return q * sign[:, None]


def chunk_of_frames(starts: np.ndarray, frames: int) -> np.ndarray:
    """Chunk index of every frame, ``(T,)``, for chunks starting at ``starts`` (first is 0)."""
    idx = np.zeros(frames, dtype=np.int64)
    idx[starts[1:]] = 1
    return np.cumsum(idx)


def _chunk_signs(rel: np.ndarray, chunk: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Signs for the rotations relative to their chunk's reference, ``(n, 4, T)`` continuous in
    time: whole chunks flipped so that w >= 0 at their first frame, so the MRP follow the motion
    smoothly. Where a joint turns more than 270 degrees from its reference within a chunk (a
    spin; the MRP of a full turn is infinite) that joint's chunk takes the shorter of q, -q on
    every frame instead (|mrp| <= 1: integers within 1 / step); its integers then jump where it
    crosses 180 degrees, and the decoder restores the sign continuity (`dequantize_joint_major`)."""
    w0 = rel[:, 3]  # (n, T)
    flip = np.where(w0[:, starts] < 0, -1.0, 1.0)[:, chunk]
    spin = (np.minimum.reduceat(w0 * flip, starts, axis=1) < _SPIN_W)
    if spin.any():
        flip = np.where(spin[:, chunk], np.where(w0 < 0, -1.0, 1.0), flip)
    return rel * flip[:, None]


_SPIN_W = float(np.cos(np.radians(135.0)))  # w of a 270-degree turn


def quantize(skeleton, world_rot, world_pos, rotations, translations, rot_joints, rot_steps,
             tr_joints, tr_steps, chunk_starts, rot_bases=None, force=None) -> Quantized:
    """Quantize closed loop (module docstring). ``world_rot/world_pos`` are the original's FK;
    ``rotations/translations`` its local tracks (tracks not coded keep their first frame).
    ``force = (frames (k,), rotation columns (k,), integers (k, 3))`` sets those rotation
    integers instead of rounding them; everything below them follows closed loop.

    Works on joint-major, component-major copies ``(J, 4, T)``: gathering a level's parents then
    moves contiguous blocks, and every component is a contiguous row.
    """
    frames, count = rotations.shape[:2]
    chunk = chunk_of_frames(chunk_starts, frames)
    rot_pos = np.full(count, -1)
    rot_pos[rot_joints] = np.arange(rot_joints.size)
    tr_pos = np.full(count, -1)
    tr_pos[tr_joints] = np.arange(tr_joints.size)
    W = np.ascontiguousarray(np.transpose(world_rot, (1, 2, 0)))
    Pw = np.ascontiguousarray(np.transpose(world_pos, (1, 2, 0)))
    # tracks that are not coded decode to their first frame's value on every frame
    dec_rot = np.repeat(np.asarray(rotations[0], dtype=np.float64)[:, :, None], frames, axis=2)
    dec_tr = np.repeat(np.asarray(translations[0], dtype=np.float64)[:, :, None], frames, axis=2)
    wr = np.empty_like(dec_rot)
    wp = np.empty_like(dec_tr)
    rot_ref = np.zeros((rot_joints.size, chunk_starts.size, 3), dtype=np.int64)
    rot_ints = np.zeros((rot_joints.size, frames, 3), dtype=np.int64)
    tr_ints = np.zeros((tr_joints.size, frames, 3), dtype=np.int64)
    parents = skeleton.parents
    bases = _identity_bases(rot_joints.size) if rot_bases is None else rot_bases
    has_basis = ~np.all(bases == np.eye(3), axis=(1, 2))
    bases_t = np.ascontiguousarray(np.swapaxes(bases, 1, 2))
    for level in skeleton.levels:
        par = parents[level]
        root = par[0] < 0
        coded = level[rot_pos[level] >= 0]
        if coded.size:
            cols = rot_pos[coded]
            target = W[coded] if root else _mul_conj(wr[parents[coded]], W[coded])
            target = _continuous(target)
            steps = rot_steps[cols][:, None, None]
            B, Bt, has = bases[cols], bases_t[cols], has_basis[cols]  # chart coordinates c = B^T p, p = B c
            first = target[:, :, chunk_starts]
            first = np.where(first[:, 3:] < 0, -first, first)  # the shorter of q, -q: |mrp| <= 1
            a = np.round(_to_chart(_to_mrp(first), Bt, has) / steps)  # (n, 3, C)
            ref = _from_mrp(_from_chart(a * steps, B, has))[:, :, chunk]  # (n, 4, T)
            rel = _chunk_signs(_mul_conj(ref, target), chunk, chunk_starts)
            n = np.round(_to_chart(_to_mrp(rel), Bt, has) / steps)  # (n, 3, T)
            if force is not None:
                here = np.isin(force[1], cols)
                if here.any():
                    n[np.searchsorted(cols, force[1][here]), :, force[0][here]] = force[2][here]  # cols increase
            rot_ref[cols] = np.swapaxes(a, 1, 2)
            rot_ints[cols] = np.swapaxes(n, 1, 2)
            dec_rot[coded] = _mul(ref, _from_mrp(_from_chart(n * steps, B, has)))
        # world rotations of the whole level, from decoded local ones
        wr[level] = dec_rot[level] if root else _mul(wr[par], dec_rot[level])
        tcoded = level[tr_pos[level] >= 0]
        if tcoded.size:
            cols = tr_pos[tcoded]
            if root:
                target = Pw[tcoded]
            else:
                tp = parents[tcoded]
                target = _rotate(wr[tp], Pw[tcoded] - wp[tp], inverse=True)
            tsteps = tr_steps[cols][:, None, None]
            n = np.round(target / tsteps)
            tr_ints[cols] = np.swapaxes(n, 1, 2)
            dec_tr[tcoded] = n * tsteps
        wp[level] = dec_tr[level] if root else wp[par] + _rotate(wr[par], dec_tr[level])
    time_major = lambda x: np.ascontiguousarray(np.swapaxes(x, 1, 2))  # noqa: E731  (J, T, 4)
    return Quantized(rot_joints, rot_steps, tr_joints, tr_steps, bases, rot_ref=rot_ref, rot_ints=rot_ints, tr_ints=tr_ints,
                     decoded_rotations=time_major(dec_rot), decoded_translations=time_major(dec_tr),
                     world_rotations=time_major(wr), world_positions=time_major(wp))


def dequantize_joint_major(rot_steps, ref_ints, n, rot_bases=None, continuous: bool = True, scale=None) -> np.ndarray:
    """One chunk's decoded rotations, component-major: ``(R, 4, L)`` from integers ``n (R, 3, L)``
    and the chunk's references ``(R, 3)``; `dequantize`'s formulas to a few ulps (SPEC.md 6.4),
    with signs made continuous along the chunk (``continuous=False``: as E(n) gives them, for a
    few frames that are not consecutive). ``scale``: `chart_scales` of the steps and bases,
    when the caller keeps it (the same for every chunk of a clip).

    The decoder's hot path, so the frame-independent part is folded into one 4 x 4 matrix per
    joint: with ``p = B (n s)``, ``|p| = s |n|`` (B is a rotation) and
    ``ρ ⊗ E(n) = L(ρ) diag(2 s B, 1) (n, 1 - s²|n|²) / (1 + s²|n|²)``, which leaves a few
    elementwise passes over contiguous rows and one batched matmul.
    """
    s = np.asarray(rot_steps, dtype=np.float64)
    if scale is None:
        scale = chart_scales(s, rot_bases)
    pr = ref_ints * s[:, None]  # (R, 3)
    if rot_bases is not None:
        pr = np.einsum("rij,rj->ri", rot_bases, pr)
    m = quat.left_matrix(quat.from_mrp(pr)) @ scale  # (R, 4, 4)
    nf = np.asarray(n, dtype=np.float64)
    sq = np.einsum("rkl,rkl->rl", nf, nf) if nf.shape[2] < 8 else nf[:, 0] * nf[:, 0] + nf[:, 1] * nf[:, 1] + nf[:, 2] * nf[:, 2]
    sq *= (s * s)[:, None]
    inv = 1.0 / (1.0 + sq)
    q = np.empty((s.size, 4, n.shape[2]))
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


def chart_scales(rot_steps, rot_bases=None) -> np.ndarray:
    """``diag(2 s B, 1)`` of every coded joint, ``(R, 4, 4)`` (see `dequantize_joint_major`)."""
    s = np.asarray(rot_steps, dtype=np.float64)
    scale = np.zeros((s.size, 4, 4))
    if rot_bases is None:
        scale[:, [0, 1, 2], [0, 1, 2]] = 2.0 * s[:, None]
    else:
        scale[:, :3, :3] = rot_bases * (2.0 * s)[:, None, None]
    scale[:, 3, 3] = 1.0
    return scale


_CAP = float(np.tan(np.pi / 8) ** 2)
_NONE = np.zeros(0, dtype=np.int64)


def dequantize(rot_steps, rot_ref, rot_ints, tr_steps, tr_ints, chunk_starts, rot_bases=None, chunk=None):
    """Decoded local rotations ``(T, R, 4)`` and translations ``(T, P, 3)`` of the coded tracks
    (``chunk``: each frame's chunk index, in place of ``chunk_starts``, for frames not in a row)."""
    frames = rot_ints.shape[0]
    chunk = chunk_of_frames(chunk_starts, frames) if chunk is None else chunk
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
