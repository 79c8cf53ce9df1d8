"""Engine keyframes: per joint and channel, the keys a game engine interpolates, chosen so that the
motion the engine computes is within a bound at every source frame.

An engine (three.js, Unity, Godot, ...) reads glTF's keyframe model: per channel a list of key
times and values, interpolated LINEAR (slerp for rotations, lerp for translations) or CUBICSPLINE
(the glTF spec's Hermite spline, tangents per second scaled by the key interval, rotations
normalized after). `engine_keys` picks, for every joint's rotation and translation separately,
the fewest keys it can (a still channel gets none: the node keeps its value), and the values and
tangents, so that the motion evaluated exactly as the engine evaluates it is within
``max_error_mm`` on ACL's shell metric (virtual vertices ``shell_mm`` along each joint's axes,
object space) and on the world position of every joint and end site, at every source frame time.

How: each joint gets a share of the bound by its lever (the longest chain below it, as the lossy
codec budgets it), each channel is keyed by splitting its worst segment until its own error is
within its share, then the whole skeleton is evaluated the way the engine does it and keys are
added where a frame breaks the bound. That check is exact to three.js's arithmetic (float32 key
times and values, float64 interpolation and transforms: `QuaternionLinearInterpolant`'s slerpFlat,
GLTFLoader's cubic interpolants, `Matrix4.compose`), and is run again with every operation in
float32, as engines that compute in float32 do; keys must pass both.

Lengths in the result are metres (glTF's unit), times seconds, rotations unit quaternions
``(x, y, z, w)``. numpy only; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import meshopt_filters, quat
from .errors import InvalidParameterError
from .kinematics import forward_kinematics
from .metrics import ACL_SHELL_MM, matrix_columns

__all__ = ["Track", "EngineKeys", "engine_keys", "raw_keys", "evaluate_tracks", "engine_error", "INTERPOLATIONS",
           "LINEAR", "CUBICSPLINE", "SHORT_SCALE", "slerp_flat", "ErrorReference"]

LINEAR = "LINEAR"
CUBICSPLINE = "CUBICSPLINE"
INTERPOLATIONS = (LINEAR, CUBICSPLINE)

# glTF's normalized signed short: value = max(c / 32767, -1); three.js multiplies by 1 / 32767
SHORT_SCALE = 1.0 / 32767.0
_SHARE = 2.0  # each joint's share of the bound before the whole-skeleton check adds keys
_SHORT_SHARE = 0.75  # normalized shorts where their rounding moves no point by more than this of the bound
_NEGLIGIBLE = 1e-3  # of a channel's tolerance: an error this small cannot be what breaks the bound
_MAX_SPLITS = 64
# meshopt key times: a grid of at least this many steps per frame (2^s per second), so that a key
# sits at most 1/(2 * steps) of a frame off its frame and a key interval takes a byte or so to
# delta-code; the finest grid where the bound cannot be held on it
_TIME_STEPS = 16
_SHARP = 0.5  # of the bound: how far a key off its frame may move a point before it sits on it
_MAX_REPAIRS = 200


@dataclass(frozen=True)
class Track:
    """One animated channel of one joint, as an engine reads it.

    Attributes:
        joint: index of the joint (the skeleton's order).
        path: ``"rotation"`` (values ``(K, 4)`` unit quaternions x, y, z, w) or ``"translation"``
            (values ``(K, 3)`` metres, in the parent's frame).
        interpolation: ``"LINEAR"`` or ``"CUBICSPLINE"``.
        times: ``(K,)`` float32 key times in seconds, strictly increasing (source frame ``k`` is at
            ``k / fps``).
        values: ``(K, C)`` float32, the values the engine reads (dequantized when ``shorts``).
        in_tangents, out_tangents: ``(K, C)`` float32, CUBICSPLINE only (None for LINEAR): the
            derivative per second arriving at and leaving each key; the engine multiplies them by
            the key interval. The first in-tangent and the last out-tangent are unused (zero).
        shorts: ``(K, C)`` or, for CUBICSPLINE, ``(K, 3, C)`` (in-tangent, value, out-tangent)
            int16 when the channel stores as glTF normalized signed shorts (rotations only),
            else None. ``values`` are then ``float32(shorts * (1 / 32767))``.
        filter: for keys made for EXT_meshopt_compression (``engine_keys(..., meshopt=True)``),
            the meshopt filter the outputs are stored through: ``"QUATERNION"`` (``encoded``
            ``(K, 4)`` int16, decoded to normalized shorts), ``"EXPONENTIAL"`` (``encoded``
            ``(K, C)`` or, for CUBICSPLINE, ``(K, 3, C)`` uint32 mantissa and exponent, decoded
            to float32), or None (float32 or shorts as above). ``values`` (and the tangents) are
            what the filter's decoding gives, exactly (`codec.meshopt_filters`).
        encoded: the filter's input rows, as the file stores them before meshopt's attribute codec.
        times_encoded: ``(K,)`` uint32, the exponential filter's input for ``times`` (meshopt
            keys: times are then multiples of a power of two, exact in float32), or None.
    """

    joint: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray
    in_tangents: np.ndarray | None = None
    out_tangents: np.ndarray | None = None
    shorts: np.ndarray | None = None
    filter: str | None = None
    encoded: np.ndarray | None = None
    times_encoded: np.ndarray | None = None

    @property
    def key_count(self) -> int:
        return int(self.times.size)

    @property
    def nbytes(self) -> int:
        """Stored bytes of the channel's outputs (times not included), before any compression."""
        if self.encoded is not None:
            return int(self.encoded.nbytes)
        per = 2 if self.shorts is not None else 4
        return self.values.size * per * (3 if self.interpolation == CUBICSPLINE else 1)


@dataclass(frozen=True)
class EngineKeys:
    """The keyframes of one clip for an engine, and what they were checked to reach.

    Attributes:
        names: joint names ``(J,)``; parents: ``(J,)`` parent index, -1 for a root.
        rest_rotations: ``(J, 4)`` float64 unit quaternions, each joint's rotation where it has no
            rotation track (its node's value); rest_translations ``(J, 3)`` float64 metres, likewise.
        end_site_parents ``(E,)``, end_site_offsets ``(E, 3)`` metres: end-site points hanging from
            joints (checked like joints).
        tracks: the animated channels, at most one rotation and one translation per joint.
        interpolation: the interpolation of every track.
        fps: frames per second of the source; frame k is at ``k / fps`` seconds.
        frame_count: source frames, all of them checked.
        max_error_mm: the bound asked for; shell_mm: the virtual-vertex distance.
        reached_mm: the worst error the engine's motion has (three.js arithmetic), over every
            joint (shell and position) and end site (position) and frame;
            reached_float32_mm: the same with every operation in float32.
        worst_point, worst_frame: where ``reached_mm`` is (a joint name, or ``name/end``).
    """

    names: tuple
    parents: np.ndarray
    rest_rotations: np.ndarray
    rest_translations: np.ndarray
    end_site_parents: np.ndarray
    end_site_offsets: np.ndarray
    tracks: tuple
    interpolation: str
    fps: float
    frame_count: int
    max_error_mm: float
    shell_mm: float
    reached_mm: float
    reached_float32_mm: float
    worst_point: str
    worst_frame: int

    @property
    def key_count(self) -> int:
        return sum(t.key_count for t in self.tracks)

    @property
    def duration(self) -> float:
        return (self.frame_count - 1) / self.fps

    def frame_times(self) -> np.ndarray:
        """``(T,)`` float64 seconds: the source frame times where the bound is checked."""
        return np.arange(self.frame_count) / self.fps

    def animation_bytes(self) -> int:
        """Bytes of key times (4 each, one list per distinct key set) and outputs, uncompressed."""
        sets = {t.times.tobytes() for t in self.tracks}
        return sum(len(s) for s in sets) + sum(t.nbytes for t in self.tracks)


# -- the engine's arithmetic ---------------------------------------------------------------------

def _f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def _shortest32(x: np.ndarray) -> np.ndarray:
    """Each value as the float64 reading of its float32's shortest decimal (``repr``)."""
    return np.array([float(str(np.float32(v))) for v in np.ravel(x)], dtype=np.float64).reshape(np.shape(x))


def short_quantize(v: np.ndarray) -> np.ndarray:
    """Normalized signed shorts of values in [-1, 1] (never -32768, which reads as -1.00003)."""
    return np.clip(np.rint(v / SHORT_SCALE), -32767, 32767).astype(np.int16)


def short_values(c: np.ndarray) -> np.ndarray:
    """What three.js reads from normalized shorts: ``float32(c * (1 / 32767))``, as float64."""
    return _f32(c.astype(np.float64) * SHORT_SCALE)


def unit_shorts(q: np.ndarray) -> np.ndarray:
    """Normalized shorts of unit quaternions ``(..., 4)`` whose dequantized length is nearest 1:
    of the roundings up and down of every component, the one with the smallest length error
    among the four nearest; the Khronos validator requires unit rotations."""
    scaled = q / SHORT_SCALE
    lo = np.floor(scaled)
    best = np.clip(np.rint(scaled), -32767, 32767)
    best_err = np.abs(np.einsum("...k,...k->...", best * SHORT_SCALE, best * SHORT_SCALE) - 1.0)
    for mask in range(16):
        bits = np.array([(mask >> k) & 1 for k in range(4)], dtype=np.float64)
        cand = np.clip(lo + bits, -32767, 32767)
        near = np.abs(cand - scaled).max(axis=-1) < 1.0
        err = np.abs(np.einsum("...k,...k->...", cand * SHORT_SCALE, cand * SHORT_SCALE) - 1.0)
        better = near & (err < best_err - 1e-15)
        best = np.where(better[..., None], cand, best)
        best_err = np.where(better, err, best_err)
    return best.astype(np.int16)


def _slerp_flat(q0, q1, t, dt):
    """three.js `Quaternion.slerpFlat` on ``(..., 4)`` arrays, in dtype ``dt``."""
    x0, y0, z0, w0 = np.moveaxis(q0, -1, 0).copy()  # contiguous components
    x1, y1, z1, w1 = np.moveaxis(q1, -1, 0).copy()
    same = (x0 == x1) & (y0 == y1) & (z0 == z1) & (w0 == w1)
    dot = x0 * x1 + y0 * y1 + z0 * z1 + w0 * w1
    neg = dot < 0
    for c in (x1, y1, z1, w1, dot):
        np.negative(c, out=c, where=neg)
    s = dt(1) - t
    t = np.array(t, dtype=dt, copy=True)
    slerp = dot < dt(0.9995)
    i = np.nonzero(slerp)
    if i[0].size:
        theta = np.arccos(dot[i])
        sin = np.sin(theta)
        s[i] = np.sin(s[i] * theta) / sin
        t[i] = np.sin(t[i] * theta) / sin
    x, y, z, w = x0 * s + x1 * t, y0 * s + y1 * t, z0 * s + z1 * t, w0 * s + w1 * t
    lerp = ~slerp & ~same
    if lerp.any():
        f = dt(1) / np.sqrt(x * x + y * y + z * z + w * w)
        for c in (x, y, z, w):
            np.multiply(c, f, out=c, where=lerp)
    out = np.stack([x, y, z, w], axis=-1)
    return np.where(same[..., None], q0, out)


slerp_flat = _slerp_flat  # public: keystream's poses (the same arithmetic as the tracks checked here)


def _hermite(p0, c0, p1, c1, p, dt):
    """GLTFCubicSplineInterpolant: ``c0 = outTangent_k * td``, ``c1 = inTangent_k+1 * td``."""
    pp = p * p
    ppp = pp * p
    s2 = dt(-2) * ppp + dt(3) * pp
    s3 = ppp - pp
    s0 = dt(1) - s2
    s1 = s3 - pp + p
    return s0[..., None] * p0 + s1[..., None] * c0 + s2[..., None] * p1 + s3[..., None] * c1


def _normalize_quat(q, dt):
    """three.js `Quaternion.normalize` (the cubic quaternion interpolant's last step)."""
    x, y, z, w = (q[..., k] for k in range(4))
    length = np.sqrt(x * x + y * y + z * z + w * w)
    inv = np.where(length == 0, dt(0), dt(1) / np.where(length == 0, dt(1), length))
    out = q * inv[..., None]
    out[length == 0] = np.array([0, 0, 0, 1], dtype=dt)
    return out


def _intervals(keys: np.ndarray, key_times: np.ndarray, sample_times: np.ndarray):
    """three.js's interval search, for keys on source frames: per sample t and joint, the key
    starting its interval (-1 before the first) and the one ending it (T after the last).
    ``keys (T, J)`` marks key frames, ``key_times (T,)`` the float32 time of a key on each frame."""
    T = keys.shape[0]
    idx = np.arange(T)[:, None]
    last = np.maximum.accumulate(np.where(keys, idx, -1), axis=0)  # last key <= t
    nxt = np.minimum.accumulate(np.where(keys, idx, T)[::-1], axis=0)[::-1]  # next key >= t
    last_before = np.vstack([np.full((1, keys.shape[1]), -1), last[:-1]])
    next_after = np.vstack([nxt[1:], np.full((1, keys.shape[1]), T)])
    own = (key_times <= sample_times)[:, None] & keys  # the key on frame t starts t's interval
    start = np.where(own, idx, last_before)
    end = np.where(own, next_after, nxt)
    return start, end


def _evaluate(path, interpolation, keys, S, IN, OUT, key_times, sample_times, dt):
    """The engine's local values ``(T, J, C)`` of every keyed joint (others: garbage) in dtype dt.

    ``S (T, J, C)`` are the stored values a key on each frame has, ``IN``/``OUT`` the stored
    tangents (per second) of keys on each frame, all float32-representable."""
    T, J, C = S.shape
    start, end = _intervals(keys, key_times, sample_times)
    first = np.argmax(keys, axis=0)  # per joint, its first key (before-start samples copy it)
    jj = np.broadcast_to(np.arange(J), (T, J))
    before = start < 0
    after = end >= T
    s = np.where(before, first[None, :], start)
    e = np.where(after | before, s, end)
    Sd = S.astype(dt)
    cubic = interpolation == CUBICSPLINE
    return _interpolate(path, interpolation, Sd[s, jj], Sd[e, jj],
                        OUT.astype(dt)[s, jj] if cubic else None, IN.astype(dt)[e, jj] if cubic else None,
                        key_times.astype(dt)[s], key_times.astype(dt)[e],
                        np.broadcast_to(sample_times.astype(dt)[:, None], (T, J)), before | after, dt)


def _interpolate(path, interpolation, v0, v1, out0, in1, t0, t1, t, copy, dt):
    """One interpolant step as three.js takes it, for arrays of intervals: values ``v0``/``v1``
    at the interval's keys (times ``t0``/``t1``), the out-tangent of the first and in-tangent of
    the second (CUBICSPLINE), at time ``t``; ``copy`` marks samples outside the keys (v0 as is)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        td = t1 - t0
        alpha = np.where(copy, dt(0), (t - t0) / np.where(copy, dt(1), td))
    if interpolation == LINEAR:
        if path == "rotation":
            out = _slerp_flat(v0, v1, alpha, dt)
        else:
            w1 = alpha[..., None]
            out = v0 * (dt(1) - w1) + v1 * w1
    else:
        out = _hermite(v0, out0 * td[..., None], v1, in1 * td[..., None], alpha, dt)
        if path == "rotation":
            out = _normalize_quat(out, dt)
    return np.where(copy[..., None], v0, out)


def _compose_world(parents, levels, rot, tr, dt):
    """World matrices ``(T, J, 3, 3)`` and positions ``(T, J, 3)`` as three.js's
    `Matrix4.compose` and `multiplyMatrices` make them (non-unit quaternions included).

    Computed on component-major, joint-major arrays ``(3, 3, J, T)`` (gathering parents along a
    leading axis moves contiguous rows); returned as views in the usual layout."""
    x, y, z, w = np.moveaxis(rot, (-1, 1), (0, 1)).copy()  # (J, T) each
    x2, y2, z2 = x + x, y + y, z + z
    xx, xy, xz = x * x2, x * y2, x * z2
    yy, yz, zz = y * y2, y * z2, z * z2
    wx, wy, wz = w * x2, w * y2, w * z2
    one = dt(1)
    m = np.empty((3, 3) + x.shape, dtype=dt)
    m[0, 0] = one - (yy + zz)
    m[1, 0] = xy + wz
    m[2, 0] = xz - wy
    m[0, 1] = xy - wz
    m[1, 1] = one - (xx + zz)
    m[2, 1] = yz + wx
    m[0, 2] = xz + wy
    m[1, 2] = yz - wx
    m[2, 2] = one - (xx + yy)
    t = np.moveaxis(tr, (-1, 1), (0, 1)).copy()  # (3, J, T)
    wm = np.empty_like(m)
    wp = np.empty_like(t)
    for level in levels:
        par = parents[level]
        if par[0] < 0:
            wm[:, :, level] = m[:, :, level]
            wp[:, level] = t[:, level]
            continue
        pm = wm[:, :, par]
        ml = m[:, :, level]
        tl = t[:, level]
        for r in range(3):
            for c in range(3):
                wm[r, c, level] = pm[r, 0] * ml[0, c] + pm[r, 1] * ml[1, c] + pm[r, 2] * ml[2, c]
            wp[r, level] = pm[r, 0] * tl[0] + pm[r, 1] * tl[1] + pm[r, 2] * tl[2] + wp[r, par]
    return np.moveaxis(wm, (0, 1, 2), (2, 3, 1)), np.moveaxis(wp, (0, 1), (2, 1))


def _matvec(a, v):
    out = np.empty(np.broadcast_shapes(a.shape[:-1], v.shape), dtype=a.dtype)
    for r in range(3):
        out[..., r] = a[..., r, 0] * v[..., 0] + a[..., r, 1] * v[..., 1] + a[..., r, 2] * v[..., 2]
    return out


# -- the problem, set up once ----------------------------------------------------------------------

class _Problem:
    """The clip in metres, its reference world motion, levers and tolerances."""

    def __init__(self, clip, max_error_mm: float, shell_mm: float, meshopt: bool = False,
                 time_exponent: int | None = None, sharp: bool = False):
        sk = clip.skeleton
        self.meshopt = meshopt
        self.clip = clip
        self.skeleton = sk
        self.T, self.J = clip.frame_count, sk.joint_count
        self.metres = clip.unit.metres
        self.max_error_mm, self.shell_mm = max_error_mm, shell_mm
        self.bound = max_error_mm / 1000.0  # metres
        self.shell = shell_mm / 1000.0
        self.fps = clip.fps
        self.rot = clip.rotations
        self.tr = clip.translations * self.metres
        self.es_parents = sk.end_site_parents
        self.es_offsets = sk.end_site_offsets * self.metres
        self.sample_times = np.arange(self.T) / self.fps
        self.levers = self._levers()
        self.key_times = _f32(self.sample_times)
        self.time_exponent = None
        if meshopt:
            # key times as multiples of 2^-s (the exponential filter stores them exactly, and they
            # delta-code far better than float32), s at most what 24-bit mantissas allow (None:
            # that finest grid, where the last frame's time rounds by at most what float32
            # rounds it by)
            last = self.sample_times[-1]
            finest = 24 if last <= 0 else min(24, int(np.floor(np.log2(((1 << 23) - 1) / last))))
            self.time_exponent = finest if time_exponent is None else min(int(time_exponent), finest)
            # per frame: the grid's, or (``sharp``) the finest where the source turns so sharply
            # that a key off its frame would be off by a share of the bound (each value carries
            # its own exponent; a few finer ones cost a few bytes)
            self.time_exponents = np.full(self.T, self.time_exponent, dtype=np.int64)
            if sharp and self.time_exponent < finest:
                self.time_exponents[self._sharp_frames(0.5 * self.fps / 2.0 ** self.time_exponent)] = finest
            scale = np.exp2(self.time_exponents.astype(np.float64))
            self.key_times = np.rint(self.sample_times * scale) / scale
        self.exact_times = bool(np.array_equal(self.key_times, _f32(self.sample_times)))
        # per frame, where its key sits: -1 after its sample time (the sample lies in the interval
        # before the key), +1 before it, 0 on it
        self.key_side = np.zeros(self.T, dtype=np.int64) if self.exact_times else \
            np.sign(self.sample_times - self.key_times).astype(np.int64)
        wr, wp = forward_kinematics(sk, self.rot, self.tr)
        self.ref_m = np.moveaxis(matrix_columns(wr), (0, 1), (-2, -1))  # (T, J, 3, 3)
        self.ref_p = wp
        self.ref_end = wp[:, self.es_parents] + np.einsum("tjab,jb->tja", self.ref_m[:, self.es_parents], self.es_offsets)
        # a vertex's joint: joints are themselves, end sites their parent
        self.vertex_joint = np.concatenate([np.arange(self.J), self.es_parents])
        self.vertex_names = list(sk.names) + [sk.names[p] + "/end" for p in self.es_parents]
        anc = np.zeros((self.J, self.J), dtype=bool)  # anc[v, a]: a is v or above it
        for v in range(self.J):
            a = v
            while a >= 0:
                anc[v, a] = True
                a = sk.parents[a]
        self.ancestors = anc

    def _sharp_frames(self, offset: float) -> np.ndarray:
        """Frames (and their neighbours) where a key ``offset`` frames off would move a point by
        more than a tenth of the bound: the change of a channel's step from the frame before to
        the frame after (times the lever for rotations), scaled by the offset."""
        sharp = np.zeros(self.T, dtype=bool)
        if self.T < 3:
            return sharp
        step = quat.mul(quat.conj(self.rot[:-1]), self.rot[1:])
        turn = quat.angle(quat.mul(quat.conj(step[:-1]), step[1:])) * self.levers  # (T-2, J)
        bend = np.linalg.norm(self.tr[2:] - 2.0 * self.tr[1:-1] + self.tr[:-2], axis=-1)
        at = np.nonzero(np.maximum(turn, bend).max(axis=1) * offset > _SHARP * self.bound)[0] + 1
        for d in (-1, 0, 1):
            sharp[at + d] = True
        return sharp

    def at_key_times(self, src: np.ndarray, path: str) -> np.ndarray:
        """What a key on each frame stores ``(T, J, C)``, when keys on a coarse time grid sit a
        little off their frames: the source extrapolated to the key's time along the interval
        its frame is sampled in (from the frame before when the key is late, from the frame
        after when it is early), so that a run of keys reproduces its frames to second order in
        the offset (a lerp towards the other side would leave the offset times the second
        difference)."""
        if self.exact_times or self.T < 2:
            return src
        u = (self.key_times - self.sample_times) * self.fps  # a small fraction of a frame
        k = np.arange(self.T)
        other = np.clip(np.where(u >= 0, k - 1, k + 1), 0, self.T - 1)
        w = -np.abs(u)[:, None, None]  # away from the other frame
        a, b = src, src[other]
        if path != "rotation":
            return a + (b - a) * w
        b = np.where((np.einsum("tjk,tjk->tj", a, b) < 0)[..., None], -b, b)
        return quat.mul(a, quat.exp(quat.log(quat.mul(quat.conj(a), b)) * w))

    def _levers(self) -> np.ndarray:
        """Per joint: the longest chain (bone lengths at their largest over the clip) from it to
        any joint or end site below, plus the shell; a rotation error e there moves no checked
        point by more than ``lever * e``."""
        sk = self.skeleton
        length = np.linalg.norm(self.tr, axis=-1).max(axis=0)
        reach = np.zeros(self.J)  # farthest chain below each joint
        es_len = np.linalg.norm(self.es_offsets, axis=-1)
        for e, p in enumerate(self.es_parents):
            reach[p] = max(reach[p], es_len[e])
        for j in range(self.J - 1, -1, -1):  # children come after parents
            p = sk.parents[j]
            if p >= 0:
                reach[p] = max(reach[p], reach[j] + length[j])
        return reach + self.shell


# -- how a channel is stored ---------------------------------------------------------------------

class _Levels:
    """The ways one channel kind can be stored, coarsest first. Level ``l`` of a joint gives the
    values the engine reads (float32-exact, held as float64) and the rows the file stores.

    Plain glTF: rotations as normalized shorts, then float32; translations float32. For
    EXT_meshopt_compression: LINEAR rotations through the quaternion filter at 4 to 16 bits, then
    as fixed-point numbers through the exponential filter (one exponent, 2^-15 to 2^-23);
    CUBICSPLINE rotations fixed-point only (their tangents share the accessor, which the
    quaternion filter cannot hold); translations fixed-point (one exponent per track, 4 m to
    1 nm); float32 last. Tangents are stored at the value's exponent plus ``tangent_shift``
    (they are per second; a frame's share of one is what moves the curve)."""

    def __init__(self, path: str, interpolation: str, meshopt: bool, fps: float):
        if path == "rotation":
            if not meshopt:
                kinds = [("short", 0)]
            elif interpolation == LINEAR:
                kinds = [("quat", b) for b in range(4, 17)] + [("exp", e) for e in range(-15, -24, -1)]
            else:
                kinds = [("exp", e) for e in range(-4, -24, -1)]
        else:
            kinds = [("exp", e) for e in range(2, -31, -1)] if meshopt else []
        self.kinds = kinds + [("float", 0)]
        self.top = len(self.kinds) - 1
        self.tangent_shift = int(np.floor(np.log2(fps))) + 1 if fps >= 1 else 0

    def filter(self, level: int) -> str | None:
        return {"quat": meshopt_filters.QUATERNION, "exp": meshopt_filters.EXPONENTIAL}.get(self.kinds[level][0])

    def store(self, src: np.ndarray, level: int):
        """``src (T, n, C)`` at ``level``: values ``(T, n, C)`` float64, the file's rows
        ``(T, n, ...)`` (None for float32) and ``(n,)`` whether each joint fits the level."""
        kind, param = self.kinds[level]
        n = src.shape[1]
        if kind == "float":
            return _f32(src), None, np.ones(n, dtype=bool)
        if kind == "short":
            c = unit_shorts(src)
            return short_values(c), c, np.ones(n, dtype=bool)
        flat = src.reshape(-1, src.shape[-1])
        if kind == "quat":
            # a joint fits where every frame has an encoding every decoder decodes alike
            enc, robust = meshopt_filters.quat_encode(flat, param)
            values = short_values(meshopt_filters.quat_decode(enc))
            return values.reshape(src.shape), enc.reshape(src.shape), robust.reshape(src.shape[:2]).all(axis=0)
        fits = meshopt_filters.exp_fits(src, param).all(axis=(0, 2))
        safe = np.where(fits[None, :, None], src, 0.0)
        enc = meshopt_filters.exp_encode(safe, param)
        return meshopt_filters.exp_decode(enc).astype(np.float64), enc, fits

    def tangent_exponent(self, level: int) -> int:
        return self.kinds[level][1] + self.tangent_shift

    def store_tangents(self, t: np.ndarray, level: int):
        """Tangents ``(T, n, C)`` (per second) as the joint's level stores them, and ``(n,)``
        whether they fit (shorts hold [-1, 1] only, fixed point 24 bits)."""
        kind, _ = self.kinds[level]
        if kind == "float":
            return _f32(t), np.ones(t.shape[1], dtype=bool)
        if kind == "short":
            return short_values(short_quantize(t)), np.abs(t).max(axis=(0, 2)) <= 1.0
        e = self.tangent_exponent(level)
        fits = meshopt_filters.exp_fits(t, e).all(axis=(0, 2))
        enc = meshopt_filters.exp_encode(np.where(fits[None, :, None], t, 0.0), e)
        return meshopt_filters.exp_decode(enc).astype(np.float64), fits

    def tangent_rows(self, t: np.ndarray, level: int) -> np.ndarray:
        """The file's rows of tangents ``(K, C)`` already stored at ``level`` (shorts or fixed point)."""
        if self.kinds[level][0] == "short":
            return short_quantize(t.astype(np.float64))
        return meshopt_filters.exp_encode(t.astype(np.float64), self.tangent_exponent(level))


# -- per-channel key selection -------------------------------------------------------------------

class _Channel:
    """Keys, stored values and tangents of one channel kind (rotation or translation) of every
    joint, as ``(T, J, ...)`` arrays: a key on frame t of joint j is ``keys[t, j]``; each joint's
    values are stored at one of ``levels`` (its ``level``)."""

    def __init__(self, problem: _Problem, path: str, interpolation: str, tol: np.ndarray, short_tol=None):
        """``tol (J,)``: each joint's own error allowed (radians or metres); ``short_tol (J,)``:
        each joint stores at the coarsest level whose rounding turns or moves it by at most this
        (None: float32 only)."""
        self.p = problem
        self.path = path
        self.interpolation = interpolation
        self.tol = tol
        src = problem.rot if path == "rotation" else problem.tr
        self.src = src
        self.at_keys = problem.at_key_times(src, path)  # what a key on each frame stores
        T, J, C = src.shape
        self.C = C
        # the node's value where a joint has no track: frame 0's, as float32's shortest decimal
        # (what the file's JSON says, read back as float64 as engines read JSON)
        self.rest = _shortest32(src[0])
        if path == "rotation":
            dev = quat.angle(quat.mul(quat.conj(src[:1]), src)).max(axis=0)
        else:
            dev = np.linalg.norm(src - src[:1], axis=-1).max(axis=0)
        self.on = dev > tol
        self.levels = _Levels(path, interpolation, problem.meshopt, problem.fps)
        self.level = np.full(J, self.levels.top)
        self.S = np.empty((T, J, C))
        self.rows: list = [None] * J
        self._choose_levels(short_tol)
        self.keys = np.zeros((T, J), dtype=bool)
        self.keys[0, self.on] = True
        self.keys[-1, self.on] = True
        self.IN = np.zeros((T, J, C))
        self.OUT = np.zeros((T, J, C))

    @property
    def shorts(self) -> np.ndarray:
        """``(J,)``: which joints store below float32 (shorts, or through a meshopt filter)."""
        return self.level < self.levels.top

    def _set(self, cols, level: int) -> np.ndarray:
        """Store joints ``cols`` at ``level`` where they fit; returns which did."""
        values, rows, fits = self.levels.store(self.at_keys[:, cols], level)
        for k, j in enumerate(cols):
            if fits[k]:
                self.level[j] = level
                self.S[:, j] = values[:, k]
                self.rows[j] = None if rows is None else rows[:, k]
        return fits

    def _errors_of(self, values, cols) -> np.ndarray:
        src = self.at_keys[:, cols]
        if self.path == "rotation":
            return _rotation_error(values, src).max(axis=0)
        return np.linalg.norm(values - src, axis=-1).max(axis=0)

    def _choose_levels(self, short_tol) -> None:
        """Per joint, the coarsest level whose rounding stays within ``short_tol`` (a search
        over levels: coarser levels round further)."""
        J = self.src.shape[1]
        self._set(np.arange(J), self.levels.top)
        if short_tol is None or self.levels.top == 0:
            return
        lo = np.zeros(J, dtype=np.int64)
        hi = np.full(J, self.levels.top)
        while (lo < hi).any():
            mid = (lo + hi) // 2
            for m in np.unique(mid[lo < hi]):
                cols = np.nonzero((mid == m) & (lo < hi))[0]
                values, _, fits = self.levels.store(self.at_keys[:, cols], int(m))
                ok = fits & (self._errors_of(values, cols) <= short_tol[cols])
                hi[cols[ok]] = m
                lo[cols[~ok]] = m + 1
        for m in np.unique(lo):
            if m < self.levels.top:
                self._set(np.nonzero(lo == m)[0], int(m))

    def refine(self, joints) -> np.ndarray:
        """Store these joints one level finer (the next level they fit); returns those that
        could be (not already float32)."""
        done = []
        for j in np.atleast_1d(joints):
            for level in range(int(self.level[j]) + 1, self.levels.top + 1):
                if self._set(np.array([j]), level)[0]:
                    done.append(j)
                    break
        return np.array(done, dtype=np.int64)

    def use_float32(self, joints) -> None:
        """Store these joints as float32 from now on."""
        self._set(np.atleast_1d(joints), self.levels.top)

    def fit_tangents(self, cols=None) -> None:
        """Per segment between keys, the out- and in-tangent that fit the source frames inside
        it best (least squares, a small pull towards the chord keeps short segments defined);
        stored float32 (or as shorts when they fit in [-1, 1] and the joint stores shorts).
        ``cols``: only these joints (default: every keyed one)."""
        if self.interpolation != CUBICSPLINE:
            return
        cols = np.nonzero(self.on)[0] if cols is None else cols
        p = self.p
        T, C = self.src.shape[0], self.C
        J = cols.size
        keys = self.keys[:, cols]
        S = self.S[:, cols]
        src = self.src[:, cols]
        idx = np.arange(T)[:, None]
        last = np.maximum.accumulate(np.where(keys, idx, -1), axis=0)
        nxt = np.minimum.accumulate(np.where(keys, idx, T)[::-1], axis=0)[::-1]
        inner = (~keys) & (last >= 0) & (nxt < T)
        t, j = np.nonzero(inner)
        a, b = last[t, j], nxt[t, j]
        u = (p.sample_times[t] - p.sample_times[a]) / (p.sample_times[b] - p.sample_times[a])
        uu, uuu = u * u, u * u * u
        s1 = uuu - 2 * uu + u
        s3 = uuu - uu
        s0 = 2 * uuu - 3 * uu + 1
        s2 = -2 * uuu + 3 * uu
        seg = j * T + a
        n = J * T
        lam = 1e-4
        A11 = np.bincount(seg, s1 * s1, n) + lam
        A12 = np.bincount(seg, s1 * s3, n)
        A22 = np.bincount(seg, s3 * s3, n) + lam
        det = A11 * A22 - A12 * A12
        # every segment: (start frame, end frame, joint)
        kj, ka = np.nonzero(keys.T)
        pair = kj[1:] == kj[:-1]
        sa, sb, sj = ka[:-1][pair], ka[1:][pair], kj[:-1][pair]
        sid = sj * T + sa
        td = p.key_times[sb] - p.key_times[sa]
        IN = np.zeros((T, J, C))
        OUT = np.zeros((T, J, C))
        for c in range(C):
            r = src[t, j, c] - s0 * S[a, j, c] - s2 * S[b, j, c]
            d = S[sb, sj, c] - S[sa, sj, c]
            b1 = np.bincount(seg, s1 * r, n)[sid] + lam * d
            b2 = np.bincount(seg, s3 * r, n)[sid] + lam * d
            OUT[sa, sj, c] = (A22[sid] * b1 - A12[sid] * b2) / det[sid] / td
            IN[sb, sj, c] = (A11[sid] * b2 - A12[sid] * b1) / det[sid] / td
        # stored at each joint's level; where they do not fit it (a short holds [-1, 1], fixed
        # point 24 bits), the joint's values and tangents go one level finer
        pending = np.arange(cols.size)
        while pending.size:
            failed = []
            for m in np.unique(self.level[cols[pending]]):
                k = pending[self.level[cols[pending]] == m]
                tin, ok_in = self.levels.store_tangents(IN[:, k], int(m))
                tout, ok_out = self.levels.store_tangents(OUT[:, k], int(m))
                ok = ok_in & ok_out
                IN[:, k[ok]] = tin[:, ok]
                OUT[:, k[ok]] = tout[:, ok]
                failed.append(k[~ok])
            pending = np.concatenate(failed)
            self.refine(cols[pending])  # float32 always fits
        self.IN[:, cols] = IN
        self.OUT[:, cols] = OUT

    def evaluate(self, dt=np.float64, cols=None) -> np.ndarray:
        """The engine's values ``(T, J, C)`` (or of joints ``cols`` only), in dtype dt."""
        p = self.p
        cubic = self.interpolation == CUBICSPLINE
        if cols is None:
            return _evaluate(self.path, self.interpolation, self.keys, self.S, self.IN, self.OUT,
                             p.key_times, p.sample_times, dt)
        return _evaluate(self.path, self.interpolation, self.keys[:, cols], self.S[:, cols],
                         self.IN[:, cols] if cubic else None, self.OUT[:, cols] if cubic else None,
                         p.key_times, p.sample_times, dt)

    def local_error(self, cols=None) -> np.ndarray:
        """``(T, J)``: angle (radians) or distance (metres) of the engine's value from the source."""
        e = self.evaluate(cols=cols)
        src = self.src if cols is None else self.src[:, cols]
        if self.path == "rotation":
            return _rotation_error(e, src)
        return np.linalg.norm(e - src, axis=-1)

    def all_errors(self, values=None) -> np.ndarray:
        """``(T, J)``: `local_error` of keyed joints (from their engine ``values`` when given), the
        distance from the node's value of the others."""
        err = np.empty(self.keys.shape)
        on = np.nonzero(self.on)[0]
        off = np.nonzero(~self.on)[0]
        if on.size:
            if values is None:
                err[:, on] = self.local_error(on)
            elif self.path == "rotation":
                err[:, on] = _rotation_error(values, self.src[:, on])
            else:
                err[:, on] = np.linalg.norm(values - self.src[:, on], axis=-1)
        if off.size:
            rest = np.broadcast_to(self.rest[off], self.src[:, off].shape)
            err[:, off] = _rotation_error(rest, self.src[:, off]) if self.path == "rotation" else \
                np.linalg.norm(rest - self.src[:, off], axis=-1)
        return err

    def add_keys(self, frames, joints) -> None:
        """Key these (frame, joint) pairs; a joint without a track gets one (first and last frame)."""
        new = np.unique(joints[~self.on[joints]])
        self.on[new] = True
        self.keys[0, new] = self.keys[-1, new] = True
        self.keys[frames, joints] = True

    def free_frames(self, t: np.ndarray, j: np.ndarray):
        """For bad samples (frame t, joint j): the frame whose key would split the interval that
        samples t, and whether there is one. An unkeyed frame is its own; a keyed frame whose
        key sits off its sample time (a coarse time grid) is sampled between its key and the
        neighbour's on the other side, which is the one to key if it is not yet."""
        keyed = self.keys[t, j]
        side = self.p.key_side[t]
        f = np.clip(np.where(keyed, t + side, t), 0, self.keys.shape[0] - 1)
        ok = ~keyed | ((side != 0) & ~self.keys[f, j])
        return f, ok

    def free_map(self):
        """`free_frames` for every (frame, joint): ``(T, J)`` whether a key can help there, and
        the frame to key."""
        T = self.keys.shape[0]
        idx = np.arange(T)
        nb = np.clip(idx + self.p.key_side, 0, T - 1)
        free = ~self.keys | ((self.p.key_side != 0)[:, None] & ~self.keys[nb])
        return free, np.where(self.keys, nb[:, None], idx[:, None])

    def split(self) -> None:
        """Add keys until every joint's own channel error is within its tolerance: each round
        keys the worst frame of every segment that breaks it, on the joints still breaking it;
        a joint off at a frame no key can help stores finer (or, at float32, is left to the
        whole-skeleton check)."""
        active = np.nonzero(self.on)[0]
        for _ in range(_MAX_SPLITS):
            if active.size == 0:
                return
            self.fit_tangents(active)
            err = self.local_error(active)
            bad = err > self.tol[active][None, :]
            still = bad.any(axis=0)
            active, bad, err = active[still], bad[:, still], err[:, still]
            if active.size == 0:
                return
            t, j = np.nonzero(bad)
            f, ok = self.free_frames(t, active[j])
            if ok.any():
                ff, jj, _ = _worst_per_segment(self.keys[:, active], f[ok], j[ok], err[t[ok], j[ok]])
                self.keys[ff, active[jj]] = True
            stuck = np.zeros(active.size, dtype=bool)
            stuck[j[~ok]] = True
            if stuck.any():  # the stored value itself is off: store it finer
                done = self.refine(active[stuck])
                active = active[~(stuck & ~np.isin(active, done))]
        raise AssertionError("key splitting did not converge")  # every frame a key always passes

    def tracks(self) -> list[Track]:
        out = []
        S = self.S
        p = self.p
        cubic = self.interpolation == CUBICSPLINE
        for j in np.nonzero(self.on)[0]:
            frames = np.nonzero(self.keys[:, j])[0]
            values = S[frames, j].astype(np.float32)
            tin = self.IN[frames, j].astype(np.float32) if cubic else None
            tout = self.OUT[frames, j].astype(np.float32) if cubic else None
            if cubic:
                tin[0] = 0.0
                tout[-1] = 0.0
            level = int(self.level[j])
            kind = self.levels.kinds[level][0]
            rows = None if self.rows[j] is None else self.rows[j][frames]
            if cubic and rows is not None:  # in-tangent, value, out-tangent per key
                rows = np.stack([self.levels.tangent_rows(tin, level), rows, self.levels.tangent_rows(tout, level)], axis=1)
            shorts = rows if kind == "short" else None
            encoded = rows if kind in ("quat", "exp") else None
            times = p.key_times[frames].astype(np.float32)
            times_encoded = None if p.time_exponent is None else \
                meshopt_filters.exp_encode(times.astype(np.float64), -p.time_exponents[frames])
            out.append(Track(int(j), self.path, self.interpolation, times, values, tin, tout, shorts,
                             self.levels.filter(level), encoded, times_encoded))
        return out


def _rotation_error(q, ref) -> np.ndarray:
    """Angle (radians) between possibly non-unit quaternions ``q`` and unit ``ref``."""
    n = np.linalg.norm(q, axis=-1)
    dot = np.abs(np.einsum("...k,...k->...", q, ref)) / np.maximum(n, 1e-300)
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


# -- the whole skeleton, as the engine computes it -------------------------------------------------

def _local_motion(problem, rot: _Channel, tr: _Channel, dt):
    """The engine's local rotations and translations ``(T, J, ...)`` in dtype dt, and the keyed
    joints' values alone (for their channel errors)."""
    out = []
    for ch in (rot, tr):
        full = np.broadcast_to(ch.rest.astype(dt), ch.src.shape).copy()
        on = np.nonzero(ch.on)[0]
        vals = ch.evaluate(dt, on) if on.size else None
        if on.size:
            full[:, on] = vals
        out.append((full, vals))
    return out


def _point_errors(problem: _Problem, rot, tr, dt) -> np.ndarray:
    """``(T, J + E)`` metres: per joint the larger of its shell and position error, per end site
    its position error, of the motion the engine computes in dtype dt."""
    p = problem
    sk = p.skeleton
    wm, wp = _compose_world(sk.parents, sk.levels, rot.astype(dt), tr.astype(dt), dt)
    par = p.es_parents
    end = _matvec(wm[:, par], p.es_offsets.astype(dt)[None]) + wp[:, par]
    return _world_errors(p, wm.astype(np.float64), wp.astype(np.float64), end.astype(np.float64))


def _world_errors(p: _Problem, wm, wp, end) -> np.ndarray:
    dp = wp - p.ref_p
    shell = np.sqrt(np.einsum("tjk,tjk->tj", dp, dp))
    for k in range(3):
        d = (wm[..., :, k] - p.ref_m[..., :, k]) * p.shell + dp
        shell = np.maximum(shell, np.sqrt(np.einsum("tjk,tjk->tj", d, d)))
    de = end - p.ref_end
    return np.concatenate([shell, np.sqrt(np.einsum("tjk,tjk->tj", de, de))], axis=1)


def _errors(problem, rot: _Channel, tr: _Channel, float32: bool = True):
    """Point errors (metres) of three.js's arithmetic and (unless not ``float32``; then None) of
    an all-float32 engine, and the engine's float64 values of the keyed joints."""
    (r, rv), (t, tv) = _local_motion(problem, rot, tr, np.float64)
    e64 = _point_errors(problem, r, t, np.float64)
    e32 = None
    if float32:
        (r, _), (t, _) = _local_motion(problem, rot, tr, np.float32)
        e32 = _point_errors(problem, r, t, np.float32)
    return e64, e32, (rv, tv)


def _worst_per_segment(keys, t, j, score):
    """Of candidate keys (frame t, joint j), the one with the largest score in each segment
    between a joint's existing keys (keying one frame changes its neighbours' errors too)."""
    if t.size == 0:
        return t, j, score
    T = keys.shape[0]
    last = np.maximum.accumulate(np.where(keys, np.arange(T)[:, None], -1), axis=0)
    seg = j * T + last[t, j]
    order = np.lexsort((-score, seg))
    first = np.ones(order.size, dtype=bool)
    first[1:] = seg[order][1:] != seg[order][:-1]
    pick = order[first]
    return t[pick], j[pick], score[pick]


def _repair(problem: _Problem, rot: _Channel, tr: _Channel):
    """Add keys where the whole skeleton breaks the bound: for every point over it, the channel
    above it (its joint's or an ancestor's) whose own error is the largest share of its
    tolerance gets a key on that frame. Returns the final errors."""
    p = problem
    limit = p.bound * (1.0 - 1e-9)
    for _ in range(_MAX_REPAIRS):
        # float64 (three.js) first; the float32 engine, a hair away, once float64 passes
        e64, _, values = _errors(p, rot, tr, float32=False)
        worst = e64
        if not (e64 > limit).any():
            e64, e32, values = _errors(p, rot, tr)
            worst = np.maximum(e64, e32)
        bad_t, bad_v = np.nonzero(worst > limit)
        if bad_t.size == 0:
            return e64, e32
        # a channel already keyed on the frame, or hardly off there (a still channel's node value
        # rounds to float32), cannot help
        (free_r, key_r), (free_t, key_t) = rot.free_map(), tr.free_map()
        ratio_r = np.where(free_r, rot.all_errors(values[0]) / rot.tol[None, :], -1.0)
        ratio_t = np.where(free_t, tr.all_errors(values[1]) / np.maximum(tr.tol[None, :], 1e-300), -1.0)
        ratio_r[ratio_r <= _NEGLIGIBLE] = -1.0
        ratio_t[ratio_t <= _NEGLIGIBLE] = -1.0
        anc = p.ancestors[p.vertex_joint[bad_v]]  # (M, J)
        cand_r = np.where(anc, ratio_r[bad_t], -1.0)
        cand_t = np.where(anc, ratio_t[bad_t], -1.0)
        jr, jt = cand_r.argmax(axis=1), cand_t.argmax(axis=1)
        br = cand_r[np.arange(bad_t.size), jr]
        bt = cand_t[np.arange(bad_t.size), jt]
        stuck = (br < 0) & (bt < 0)
        if stuck.all():
            # every channel above is keyed on those frames: the stored values themselves are off;
            # per point, the channel above it whose stored error is the largest share of its
            # tolerance (and that can store finer) goes one level finer
            full_r = rot.all_errors(values[0]) / rot.tol[None, :]
            full_t = tr.all_errors(values[1]) / np.maximum(tr.tol[None, :], 1e-300)
            cand_r = np.where(anc & rot.shorts[None, :] & rot.on[None, :] & (full_r[bad_t] > _NEGLIGIBLE), full_r[bad_t], -1.0)
            cand_t = np.where(anc & tr.shorts[None, :] & tr.on[None, :] & (full_t[bad_t] > _NEGLIGIBLE), full_t[bad_t], -1.0)
            jr, jt = cand_r.argmax(axis=1), cand_t.argmax(axis=1)
            br = cand_r[np.arange(bad_t.size), jr]
            bt = cand_t[np.arange(bad_t.size), jt]
            if ((br < 0) & (bt < 0)).all():
                raise InvalidParameterError(
                    f"a bound of {p.bound * 1000:g} mm is below what float32 keys can hold for this clip "
                    f"({worst.max() * 1000:.3g} mm with every frame a key at {p.vertex_names[bad_v[0]]}); use a larger bound")
            pick_r = (br >= bt) & (br >= 0)
            pick_t = ~pick_r & (bt >= 0)
            rot.refine(np.unique(jr[pick_r]))
            tr.refine(np.unique(jt[pick_t]))
            rot.fit_tangents()
            tr.fit_tangents()
            continue
        use_r = ~stuck & (br >= bt)
        use_t = ~stuck & ~use_r
        over = worst[bad_t, bad_v]
        for ch, use, j, at in ((rot, use_r, jr, key_r), (tr, use_t, jt, key_t)):
            t, jj, o = _worst_per_segment(ch.keys, at[bad_t[use], j[use]], j[use], over[use])
            ch.add_keys(t, jj)
        rot.fit_tangents()
        tr.fit_tangents()
    raise AssertionError("repair did not converge")


def engine_keys(clip, max_error_mm: float = 0.1, interpolation: str = LINEAR, shell_mm: float = ACL_SHELL_MM,
                share: float = _SHARE, short_share: float = _SHORT_SHARE, meshopt: bool = False,
                time_exponent: int | None = None) -> EngineKeys:
    """Keys for an engine that plays ``clip`` within ``max_error_mm`` (see the module docstring).

    Args:
        interpolation: ``"LINEAR"`` or ``"CUBICSPLINE"`` (every track).
        shell_mm: ACL's virtual-vertex distance (default 30 mm).
        share: each joint's own channels may be off by this times the bound (per unit of lever
            for rotations) before the whole-skeleton check, which then adds keys wherever the
            chain adds up to more than the bound (default 2; measured best of 0.35 to 8).
        short_share: each channel stores at the coarsest level (normalized shorts, or a meshopt
            filter's precision) whose rounding moves no point by more than this times the bound
            (default 0.75; measured best of 0.1 to 3); where the check then finds a key off,
            its channel stores finer.
        meshopt: keys for a file compressed with EXT_meshopt_compression: values through its
            quaternion and exponential filters at the precision each track needs, key times as
            fixed-point numbers (`Track.filter`, `Track.encoded`, `Track.times_encoded`); every
            value as the filter's decoding gives it.
        time_exponent: meshopt key times are multiples of ``2**-time_exponent`` seconds
            (default: a grid of at least 16 steps a frame where keys that little off their
            frames hold the bound, else that grid with keys on the frames where the source turns
            sharply, else the finest grid float32 times allow); a key off its frame stores the
            source extrapolated to its time.
    """
    interpolation = str(interpolation).upper()
    if interpolation not in INTERPOLATIONS:
        raise InvalidParameterError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")
    for what, v in (("max_error", max_error_mm), ("shell distance", shell_mm)):
        if not np.isfinite(v) or v <= 0:
            raise InvalidParameterError(f"{what} must be a positive number of millimetres, got {v!r}")
    if not (np.isfinite(share) and share > 0):
        raise InvalidParameterError(f"share must be a positive number, got {share!r}")
    if not meshopt or time_exponent is not None:
        return _engine_keys(clip, max_error_mm, interpolation, shell_mm, share, short_share, meshopt, time_exponent)
    # keys a little off their frames; where they cannot hold the bound, on the frames where the
    # source turns sharply; where even that cannot, on the finest grid
    coarse = int(np.ceil(np.log2(max(clip.fps, 1.0) * _TIME_STEPS)))
    for grid, sharp in ((coarse, False), (coarse, True)):
        try:
            return _engine_keys(clip, max_error_mm, interpolation, shell_mm, share, short_share, True, grid, sharp)
        except InvalidParameterError:
            pass
    return _engine_keys(clip, max_error_mm, interpolation, shell_mm, share, short_share, True, None)


def _engine_keys(clip, max_error_mm, interpolation, shell_mm, share, short_share, meshopt, time_exponent,
                 sharp=False):
    p = _Problem(clip, max_error_mm, shell_mm, meshopt=bool(meshopt), time_exponent=time_exponent, sharp=sharp)
    if p.T < 2:
        interpolation = LINEAR  # a cubic spline needs two keys
    tol_r = share * p.bound / p.levers
    tol_t = np.full(p.J, share * p.bound)
    rot = _Channel(p, "rotation", interpolation, tol_r, short_share * p.bound / p.levers)
    tr = _Channel(p, "translation", interpolation, tol_t, np.full(p.J, short_share * p.bound))
    if not rot.on.any() and not tr.on.any():
        # a still clip: one track keeps the animation's length (the root's rotation, two keys)
        rot.on[0] = True
        rot.keys[0, 0] = rot.keys[-1, 0] = True
    rot.split()
    tr.split()
    _repair(p, rot, tr)
    if _key_dense_tracks(p, rot, tr):  # the check again: errors need not add up monotonically
        rot.fit_tangents()
        tr.fit_tangents()
    e64, e32 = _repair(p, rot, tr)
    return _result(p, rot, tr, interpolation, e64, e32)


def _key_dense_tracks(p: _Problem, rot: _Channel, tr: _Channel) -> bool:
    """Key every frame of the tracks where that is smaller: their key times are then one list
    shared by all of them instead of a list each. Sizes are the bytes as stored: raw for plain
    files, meshopt's attribute codec for meshopt ones (`meshopt_filters.attribute_size`).
    Returns whether any track changed."""
    cubic = rot.interpolation == CUBICSPLINE
    if p.meshopt:
        times = meshopt_filters.exp_encode(p.key_times, -p.time_exponents)
        size = meshopt_filters.attribute_size
        shared = size(times)
    else:
        shared = 4 * p.T
    tracks = []  # (bytes saved by going dense, channel, joint)
    for ch in (rot, tr):
        for j in np.nonzero(ch.on)[0]:
            keys = ch.keys[:, j]
            k = int(keys.sum())
            if p.meshopt:
                rows = ch.rows[j] if ch.rows[j] is not None else ch.S[:, j].astype(np.float32)
                per_key = 3 if cubic else 1  # tangents: about as many bytes again each
                gain = per_key * (size(rows[keys]) - size(rows)) + size(times[keys])
            else:
                per = ch.C * (2 if ch.shorts[j] else 4) * (3 if cubic else 1)
                gain = 4 * k - per * (p.T - k)
            tracks.append((gain, ch, j))
    gain = [t for t in tracks if t[0] > 0]
    already = any(int(ch.keys[:, j].sum()) == p.T for _, ch, j in tracks)
    if not gain or (not already and sum(g for g, _, _ in gain) <= shared):
        return False
    for _, ch, j in gain:
        ch.keys[:, j] = True
    return True


def raw_keys(clip, shell_mm: float = ACL_SHELL_MM) -> EngineKeys:
    """Every source frame a LINEAR float32 key on every joint's rotation and on the translation of
    every joint with position channels: the plain per-frame export of the source, the baseline
    that `engine_keys` is measured against."""
    p = _Problem(clip, 1.0, shell_mm)
    rot = _Channel(p, "rotation", LINEAR, np.zeros(p.J))
    tr = _Channel(p, "translation", LINEAR, np.zeros(p.J))
    rot.on[:] = True
    tr.on[:] = clip.skeleton.has_position
    rot.keys[:] = rot.on[None, :]
    tr.keys[:] = tr.on[None, :]
    e64, e32, _ = _errors(p, rot, tr)
    return _result(p, rot, tr, LINEAR, e64, e32, bound=max(e64.max(), e32.max()) * 1000.0)


def _result(p: _Problem, rot: _Channel, tr: _Channel, interpolation: str, e64, e32, bound=None) -> EngineKeys:
    worst = int(np.argmax(e64))
    t, v = np.unravel_index(worst, e64.shape)
    sk = p.skeleton
    return EngineKeys(
        names=tuple(sk.names), parents=sk.parents.copy(), rest_rotations=rot.rest.copy(),
        rest_translations=tr.rest.copy(), end_site_parents=p.es_parents.copy(), end_site_offsets=p.es_offsets.copy(),
        tracks=tuple(sorted(rot.tracks() + tr.tracks(), key=lambda k: (k.joint, k.path != "rotation"))),
        interpolation=interpolation, fps=p.fps, frame_count=p.T, max_error_mm=float(p.max_error_mm if bound is None else bound),
        shell_mm=float(p.shell_mm), reached_mm=float(e64.max() * 1000), reached_float32_mm=float(e32.max() * 1000),
        worst_point=p.vertex_names[v], worst_frame=int(t),
    )


# -- for engine bridges and tests: evaluate keys as three.js does ----------------------------------

def evaluate_tracks(keys: EngineKeys, sample_times: np.ndarray | None = None, float32: bool = False):
    """Local rotations ``(T, J, 4)`` and translations ``(T, J, 3)`` (metres) the engine computes
    from ``keys`` at ``sample_times`` (default: every source frame), with three.js's arithmetic
    (``float32=True``: every operation in float32)."""
    dt = np.float32 if float32 else np.float64
    ts = keys.frame_times() if sample_times is None else np.asarray(sample_times, dtype=np.float64)
    J = len(keys.names)
    rot = np.broadcast_to(keys.rest_rotations.astype(dt), (ts.size, J, 4)).copy()
    tr = np.broadcast_to(keys.rest_translations.astype(dt), (ts.size, J, 3)).copy()
    for track in keys.tracks:
        times = track.times.astype(np.float64)
        i1 = np.searchsorted(times, ts, side="right")  # three.js: times[i1 - 1] <= t < times[i1]
        K = times.size
        copy = (i1 == 0) | (i1 >= K)
        s = np.clip(i1 - 1, 0, K - 1)
        e = np.where(copy, s, np.minimum(i1, K - 1))
        S = track.values.astype(dt)
        cubic = track.interpolation == CUBICSPLINE
        out = _interpolate(track.path, track.interpolation, S[s], S[e],
                           track.out_tangents.astype(dt)[s] if cubic else None,
                           track.in_tangents.astype(dt)[e] if cubic else None,
                           times.astype(dt)[s], times.astype(dt)[e], ts.astype(dt), copy, dt)
        (rot if track.path == "rotation" else tr)[:, track.joint] = out
    return rot, tr


class ErrorReference:
    """`engine_error` against one clip for many candidate motions: the clip's world motion is
    computed once (the online encoder checks each block several times)."""

    def __init__(self, clip, shell_mm: float = ACL_SHELL_MM):
        self._p = _Problem(clip, 1.0, shell_mm)

    def errors(self, rotations: np.ndarray, translations_m: np.ndarray) -> np.ndarray:
        """``(T, J + E)`` millimetres, as `engine_error`."""
        return _point_errors(self._p, rotations, translations_m, np.float64) * 1000.0


def engine_error(clip, rotations: np.ndarray, translations_m: np.ndarray, shell_mm: float = ACL_SHELL_MM,
                 world: tuple | None = None) -> np.ndarray:
    """``(T, J + E)`` millimetres: the error of local motion ``rotations (T, J, 4)`` (any length)
    and ``translations_m (T, J, 3)`` (metres) against ``clip``, as `engine_keys` checks it: per
    joint the larger of its shell and position error, per end site its position error.
    ``world``: instead, the engine's own world matrices ``(T, J, 3, 3)`` and positions
    ``(T, J + E, 3)`` in metres (as a browser measured them)."""
    p = _Problem(clip, 1.0, shell_mm)
    if world is None:
        return _point_errors(p, rotations, translations_m, np.float64) * 1000.0
    wm, wpos = world
    return _world_errors(p, wm, wpos[:, : p.J], wpos[:, p.J:]) * 1000.0
