"""Engine keyframes as bytes, and the keys a client holds.

A **key record** (SPEC.md section 10.2) adds keys to one channel of one joint: the frames they
sit on and their values, exactly the float32 (or glTF normalized int16) values an engine
interpolates. A stream (docs/protocol.md) and a tiered clip of a file carry the same records.

A `KeySet` is what a client holds: per joint and channel the keys received so far. Records merge
into it (a key on a frame already keyed replaces that key), and its poses are glTF LINEAR
interpolation of the keys computed exactly as three.js computes it (`engine.evaluate_tracks`):
the arithmetic the error bound was checked with. A `KeyHeader` is what the keys hang on: the
skeleton, each channel's value where it has no key, the frame rate.

Units: metres (glTF's), seconds; key ``k`` of a record sits at frame ``frames[k]``, time
``float32(frames[k] / fps)``. numpy only; no I/O.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from .engine import LINEAR, EngineKeys, Track, slerp_flat
from .errors import FormatError
from .layout import planes, read_planes

__all__ = ["ROTATION", "TRANSLATION", "FLOAT32", "NORMALIZED_INT16", "CHANNEL_NAMES", "KeyHeader", "KeyRecord",
           "KeySet", "pack_records", "unpack_records", "linear_poses", "MAX_JOINTS", "MAX_FRAME"]

# stored identifiers (SPEC 10.2): never renumbered
ROTATION, TRANSLATION = 0, 1  # a record's channel
FLOAT32, NORMALIZED_INT16 = 0, 1  # a record's value encoding
CHANNEL_NAMES = ("rotation", "translation")
WIDTH = (4, 3)  # components per value of each channel: x, y, z, w and x, y, z
MAX_JOINTS = 65535  # a joint index is a u16
MAX_FRAME = 2**32 - 2  # frames are u32; 2**32 - 1 is reserved
SHORT_SCALE = 1.0 / 32767.0

_RECORD = struct.Struct("<HBBBII")  # joint, channel, encoding, predictor, key count, first frame


def _float_rows(value, width: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"{what} must be a list of {width}-number lists") from None
    if a.size == 0:
        a = a.reshape(0, width)
    if a.ndim != 2 or a.shape[1] != width or not np.isfinite(a).all():
        raise FormatError(f"{what} must be a list of {width}-number lists of finite numbers, got shape {a.shape}")
    return a


def _int_list(value, what: str) -> np.ndarray:
    if not isinstance(value, list) or not all(type(v) is int for v in value):
        raise FormatError(f"{what} must be a list of integers")
    return np.asarray(value, dtype=np.int64).reshape(-1)


@dataclass(frozen=True)
class KeyHeader:
    """What keys hang on.

    Attributes:
        names: ``(J,)`` joint names; parents: ``(J,)`` parent index, -1 for a root, each smaller
            than its child's index.
        rest_rotations: ``(J, 4)`` unit quaternions (x, y, z, w), float64: a joint's rotation while
            its rotation channel has no key; rest_translations ``(J, 3)`` metres, likewise.
        end_site_parents ``(E,)``, end_site_offsets ``(E, 3)`` metres: end sites (checked like joints).
        fps: frames per second (float64, exact); frame k is at ``k / fps`` seconds.
        shell_mm: the shell distance of the error metric (informative for a client).
        frame_count: frames of the clip, or None for a live source (not known yet).
    """

    names: tuple
    parents: np.ndarray
    rest_rotations: np.ndarray
    rest_translations: np.ndarray
    end_site_parents: np.ndarray
    end_site_offsets: np.ndarray
    fps: float
    shell_mm: float
    frame_count: int | None = None

    @property
    def joint_count(self) -> int:
        return len(self.names)

    @classmethod
    def from_keys(cls, keys: EngineKeys, frame_count: int | None = -1) -> "KeyHeader":
        """The header of `engine.engine_keys` output (``frame_count`` -1: the keys' own)."""
        return cls(tuple(keys.names), keys.parents.copy(), keys.rest_rotations.copy(), keys.rest_translations.copy(),
                   keys.end_site_parents.copy(), keys.end_site_offsets.copy(), float(keys.fps), float(keys.shell_mm),
                   keys.frame_count if frame_count == -1 else frame_count)

    def to_json(self) -> dict:
        """JSON-ready fields (float64 values round-trip exactly through JSON)."""
        return {"names": list(self.names), "parents": self.parents.tolist(),
                "rest_rotations": self.rest_rotations.tolist(), "rest_translations": self.rest_translations.tolist(),
                "end_site_parents": self.end_site_parents.tolist(), "end_site_offsets": self.end_site_offsets.tolist(),
                "fps": float(self.fps), "shell_mm": float(self.shell_mm), "frame_count": self.frame_count}

    @classmethod
    def from_json(cls, d, what: str = "header") -> "KeyHeader":
        """Checked: FormatError naming ``what`` and the field for anything out of range."""
        if not isinstance(d, dict):
            raise FormatError(f"{what}: expected an object")
        missing = [k for k in ("names", "parents", "rest_rotations", "rest_translations", "end_site_parents",
                               "end_site_offsets", "fps") if k not in d]
        if missing:
            raise FormatError(f"{what}: missing {', '.join(missing)}")
        names = d["names"]
        if not (isinstance(names, list) and names and all(isinstance(n, str) and n for n in names)
                and len(set(names)) == len(names) and len(names) <= MAX_JOINTS):
            raise FormatError(f"{what}: names must be 1 to {MAX_JOINTS} unique non-empty strings")
        J = len(names)
        parents = _int_list(d["parents"], f"{what}: parents")
        if parents.size != J or (parents >= np.arange(J)).any() or (parents < -1).any():
            raise FormatError(f"{what}: parents must give each of the {J} joints -1 or an earlier joint")
        rot = _float_rows(d["rest_rotations"], 4, f"{what}: rest_rotations")
        tr = _float_rows(d["rest_translations"], 3, f"{what}: rest_translations")
        if rot.shape[0] != J or tr.shape[0] != J:
            raise FormatError(f"{what}: rest_rotations and rest_translations need one row per joint ({J})")
        if (np.abs(np.linalg.norm(rot, axis=1) - 1.0) > 1e-3).any():
            raise FormatError(f"{what}: rest_rotations must be unit quaternions")
        es_parents = _int_list(d["end_site_parents"], f"{what}: end_site_parents")
        es_offsets = _float_rows(d["end_site_offsets"], 3, f"{what}: end_site_offsets")
        if es_offsets.shape[0] != es_parents.size or ((es_parents < 0) | (es_parents >= J)).any():
            raise FormatError(f"{what}: end_site_parents must name joints, one per end_site_offsets row")
        fps, shell = d["fps"], d.get("shell_mm", 30.0)
        for key, v in (("fps", fps), ("shell_mm", shell)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise FormatError(f"{what}: {key} must be a positive number, got {v!r}")
        frames = d.get("frame_count")
        if frames is not None and (type(frames) is not int or not 1 <= frames <= MAX_FRAME + 1):
            raise FormatError(f"{what}: frame_count must be null or an integer from 1 to {MAX_FRAME + 1}")
        return cls(tuple(names), parents, rot, tr, es_parents, es_offsets, float(fps), float(shell), frames)


@dataclass(frozen=True)
class KeyRecord:
    """Keys for one channel of one joint (SPEC 10.2).

    Attributes:
        joint: joint index; channel: `ROTATION` or `TRANSLATION`.
        encoding: `FLOAT32` or `NORMALIZED_INT16` (rotations only: value = float32(c / 32767)).
        frames: ``(K,)`` int64 frame numbers, strictly increasing.
        stored: ``(K, C)`` the stored values: float32, or int16 for normalized shorts.
    """

    joint: int
    channel: int
    encoding: int
    frames: np.ndarray
    stored: np.ndarray

    @property
    def values(self) -> np.ndarray:
        """``(K, C)`` float32: what an engine interpolates."""
        if self.encoding == NORMALIZED_INT16:
            return (self.stored.astype(np.float64) * SHORT_SCALE).astype(np.float32)
        return self.stored.astype(np.float32, copy=False)

    @property
    def key_count(self) -> int:
        return int(self.frames.size)


def _sequential(s: np.ndarray) -> np.ndarray:
    """Predictor 0 of SPEC 10.2: ``2 s[i-1] - s[i-2]`` (``s[0]`` for i = 1, 0 for i = 0)."""
    pred = np.zeros_like(s)
    if s.shape[0] > 1:
        pred[1] = s[0]
    if s.shape[0] > 2:
        pred[2:] = 2 * s[1:-1] - s[:-2]
    return pred


def _wrap(v: np.ndarray, bits: int) -> np.ndarray:
    """``v`` as signed ``bits``-bit integers (two's complement wrap-around)."""
    half = np.int64(1) << np.int64(bits - 1)
    return ((v + half) & ((half << np.int64(1)) - 1)) - half


def _integers(values: np.ndarray, encoding: int) -> np.ndarray:
    """SPEC 10.2's reference integers of float32 values in an encoding: the int32 bit pattern, or
    ``floor(v * 32767 + 0.5)`` within +-32767 (a normalized short's own integer)."""
    v = np.ascontiguousarray(values, dtype="<f4")
    if encoding == FLOAT32:
        return v.view("<i4").astype(np.int64)
    return np.clip(np.floor(v.astype(np.float64) * 32767.0 + 0.5), -32767, 32767).astype(np.int64)


PREDICT_GAP = 1 << 21  # predictor 1 interpolates only between held keys closer than this


def _from_held(frames: np.ndarray, held, encoding: int) -> np.ndarray:
    """Predictor 1 of SPEC 10.2: each key's value from the channel's keys held before the block,
    in the record's integers: the held key on its frame, else the integer linear interpolation of
    the held keys on either side (floor division), else the nearest held key."""
    hf, hv = held
    r = _integers(hv, encoding)
    n = hf.size
    pos = np.searchsorted(hf, frames)  # the first held key at or after each frame
    b = np.minimum(pos, n - 1)
    a = np.maximum(pos - 1, 0)
    pred = r[np.where(pos == n, n - 1, b)].copy()  # after the last: the last; before the first: the first
    at = (pos < n) & (hf[b] == frames)
    inside = ~at & (pos > 0) & (pos < n)
    pred[inside] = r[a[inside]]
    i = np.nonzero(inside & (hf[b] - hf[a] < PREDICT_GAP))[0]
    if i.size:
        w = (frames[i] - hf[a[i]])[:, None]
        pred[i] = r[a[i]] + np.floor_divide((r[b[i]] - r[a[i]]) * w, (hf[b[i]] - hf[a[i]])[:, None])
    return pred


def _continued(s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Predictor 2 of SPEC 10.2: predictor 0 continued from the held keys ``h`` (the channel's
    last two before the record's first frame, or the one twice): ``2 s[i-1] - s[i-2]`` with
    ``s[-1] = h[-1]``, ``s[-2] = h[-2]``."""
    x = np.concatenate([h, s])
    return 2 * x[1:-1] - x[:-2]


def _last_two(frames: np.ndarray, held, encoding: int) -> np.ndarray | None:
    """The integers of the last two held keys before ``frames[0]`` (the one twice), or None."""
    hf, hv = held
    n = int(np.searchsorted(hf, frames[0]))
    if n == 0:
        return None
    r = _integers(hv[max(0, n - 2) : n], encoding)
    return r if n >= 2 else np.concatenate([r, r])


def _held_channel(held, joint: int, channel: int):
    if held is None:
        return None
    got = held.channel(joint, channel)
    return None if got is None or got[0].size == 0 else got


def pack_records(records, held: "KeySet | None" = None) -> bytes:
    """A keys block: ``u32`` record count, then each record (SPEC 10.2). ``held``: the keys the
    reader holds before this block (the tiers before, or the stream so far); a record whose
    channel has keys there is predicted from them when that is smaller (predictor 1)."""
    out = [struct.pack("<I", len(records))]
    for r in records:
        frames = np.asarray(r.frames, dtype=np.int64)
        bits = 16 if r.encoding == NORMALIZED_INT16 else 32
        s = r.stored.astype(np.int64) if r.encoding == NORMALIZED_INT16 else _integers(r.stored, FLOAT32)
        best, predictor = _wrap(s - _sequential(s), bits), 0
        h = _held_channel(held, r.joint, r.channel)
        if h is not None:
            d = _wrap(s - _from_held(frames, h, r.encoding), bits)
            if _cost(d) < _cost(best):
                best, predictor = d, 1
            two = _last_two(frames, h, r.encoding)
            if two is not None:
                d = _wrap(s - _continued(s, two), bits)
                if _cost(d) < _cost(best):
                    best, predictor = d, 2
        out.append(_RECORD.pack(r.joint, r.channel, r.encoding, predictor, frames.size, int(frames[0])))
        out.append(planes(np.diff(frames).reshape(-1, 1)))
        out.append(planes(best))
    return b"".join(out)


def _cost(d: np.ndarray) -> float:
    """About the bits residuals take once compressed."""
    return float(np.log2(np.abs(d).astype(np.float64) + 1.0).sum())


def unpack_records(data, joint_count: int, frame_count: int | None = None, what: str = "keys",
                   held: "KeySet | None" = None) -> list[KeyRecord]:
    """The records of a keys block, every field checked (FormatError naming ``what``): joints
    below ``joint_count``, frames increasing and below ``frame_count`` (when known), values
    finite, rotations of unit length within 1e-3, no bytes left over. ``held``: the keys held
    before the block (predictor 1 needs them)."""
    buf = memoryview(bytes(data))
    if len(buf) < 4:
        raise FormatError(f"{what}: shorter than its record count")
    (count,) = struct.unpack_from("<I", buf, 0)
    pos, out = 4, []
    limit = MAX_FRAME if frame_count is None else frame_count - 1
    for n in range(count):
        where = f"{what}, record {n}"
        if pos + _RECORD.size > len(buf):
            raise FormatError(f"{where}: the block ends inside the record")
        joint, channel, encoding, predictor, K, first = _RECORD.unpack_from(buf, pos)
        pos += _RECORD.size
        if joint >= joint_count:
            raise FormatError(f"{where}: joint {joint} does not exist (the skeleton has {joint_count})")
        if channel not in (ROTATION, TRANSLATION) or encoding not in (FLOAT32, NORMALIZED_INT16) \
                or (encoding == NORMALIZED_INT16 and channel != ROTATION) or predictor not in (0, 1, 2):
            raise FormatError(f"{where}: unknown channel {channel}, encoding {encoding} or predictor {predictor}")
        if K < 1 or K > len(buf):  # every key takes at least a byte: a larger K is a lie
            raise FormatError(f"{where}: key count {K} out of range")
        C = WIDTH[channel]
        try:
            gaps, pos = read_planes(buf, pos, K - 1, 1)
            d, pos = read_planes(buf, pos, K, C)
        except FormatError as e:
            raise FormatError(f"{where}: malformed planes ({e})") from None
        gaps = gaps[:, 0].astype(np.int64)
        if (gaps < 1).any():
            raise FormatError(f"{where}: key frames are not increasing")
        frames = np.empty(K, dtype=np.int64)
        frames[0] = first
        np.cumsum(gaps, out=frames[1:])
        frames[1:] += first
        if frames[-1] > limit:
            raise FormatError(f"{where}: frame {int(frames[-1])} is past the last frame ({limit})")
        bits = 16 if encoding == NORMALIZED_INT16 else 32
        d = d.astype(np.int64)
        if (d < -(1 << (bits - 1))).any() or (d >= 1 << (bits - 1)).any():
            raise FormatError(f"{where}: a value residual does not fit in {bits} bits")
        h = _held_channel(held, joint, channel) if predictor else None
        two = _last_two(frames, h, encoding) if predictor == 2 and h is not None else None
        if (predictor == 1 and h is None) or (predictor == 2 and two is None):
            raise FormatError(f"{where}: predictor {predictor} on {CHANNEL_NAMES[channel]} of joint {joint}, "
                              f"which holds no keys {'before its first frame' if predictor == 2 else 'yet'}")
        if predictor == 1:
            s = _wrap(_from_held(frames, h, encoding) + d, bits)
        else:  # s_i = 2 s_{i-1} - s_{i-2} + d_i, mod 2**bits: two running sums
            e = d.copy()
            if predictor == 2:
                e[0] = d[0] + two[1] - two[0]  # first differences continue from the held keys
                e = _wrap(np.cumsum(e, axis=0), bits)
                s = _wrap(two[1] + np.cumsum(e, axis=0), bits)
            else:
                if K > 1:
                    e[1:] = _wrap(np.cumsum(d[1:], axis=0), bits)
                s = _wrap(np.cumsum(e, axis=0), bits)
        if encoding == NORMALIZED_INT16:
            stored = s.astype(np.int16)
            if (stored == -32768).any():
                raise FormatError(f"{where}: -32768 is not a normalized short")
        else:
            stored = s.astype("<i4").view("<f4")
            if not np.isfinite(stored).all():
                raise FormatError(f"{where}: a value is NaN or infinite")
        rec = KeyRecord(int(joint), int(channel), int(encoding), frames, stored)
        if channel == ROTATION and (np.abs(np.linalg.norm(rec.values.astype(np.float64), axis=1) - 1.0) > 1e-3).any():
            raise FormatError(f"{where}: a rotation is not a unit quaternion")
        out.append(rec)
    if pos != len(buf):
        raise FormatError(f"{what}: {len(buf) - pos} bytes past its last record")
    return out


def linear_poses(header: KeyHeader, channels: dict, times) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations ``(M, J, 4)`` and translations ``(M, J, 3)`` at ``times (M,)`` seconds of
    the keys ``channels`` (``{(joint, channel): (frames, float32 values)}``), computed as three.js
    computes glTF LINEAR tracks (the same arithmetic as `engine.evaluate_tracks`, all channels
    at once): key times ``float32(frame / fps)``, the interval ``times[i] <= t < times[i + 1]``,
    before the first key its value, after the last its value, slerpFlat or
    ``v0 * (1 - a) + v1 * a`` with ``a = (t - t0) / (t1 - t0)``; rest values elsewhere."""
    ts = np.atleast_1d(np.asarray(times, dtype=np.float64))
    J, M = header.joint_count, ts.size
    rot = np.broadcast_to(header.rest_rotations, (M, J, 4)).copy()
    tr = np.broadcast_to(header.rest_translations, (M, J, 3)).copy()
    for ch, out in ((ROTATION, rot), (TRANSLATION, tr)):
        items = [(j, f, v) for (j, c), (f, v) in channels.items() if c == ch and f.size]
        if not items:
            continue
        joints = np.array([j for j, _, _ in items])
        sizes = np.array([f.size for _, f, _ in items])
        base = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        kt = np.concatenate([(f / header.fps).astype(np.float32) for _, f, _ in items]).astype(np.float64)
        kv = np.concatenate([v for _, _, v in items]).astype(np.float64)
        i1 = np.stack([np.searchsorted(kt[b : b + k], ts, side="right") for b, k in zip(base, sizes)], axis=1)  # (M, N)
        copy = (i1 == 0) | (i1 >= sizes)
        s = np.clip(i1 - 1, 0, sizes - 1)
        e = np.where(copy, s, np.minimum(i1, sizes - 1))
        s, e = s + base, e + base
        t0, t1 = kt[s], kt[e]
        t = np.broadcast_to(ts[:, None], s.shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            alpha = np.where(copy, 0.0, (t - t0) / np.where(copy, 1.0, t1 - t0))
        v0, v1 = kv[s], kv[e]
        if ch == ROTATION:
            val = slerp_flat(v0, v1, alpha, np.float64)
        else:
            w = alpha[..., None]
            val = v0 * (1.0 - w) + v1 * w
        out[:, joints] = np.where(copy[..., None], v0, val)
    return rot, tr


class _Track:
    """One channel's keys: frames, float32 values and each key's encoding, in growable arrays
    (a live stream appends a few keys at a time)."""

    def __init__(self, C: int):
        self.n = 0
        self.frames = np.zeros(16, dtype=np.int64)
        self.values = np.zeros((16, C), dtype=np.float32)
        self.encodings = np.zeros(16, dtype=np.int8)

    def view(self):
        return self.frames[: self.n], self.values[: self.n], self.encodings[: self.n]

    def merge(self, frames, values, encoding) -> None:
        k = frames.size
        if self.n == 0 or frames[0] > self.frames[self.n - 1]:  # appended after the last key
            if self.n + k > self.frames.size:
                size = max(2 * self.frames.size, self.n + k)
                for name in ("frames", "values", "encodings"):
                    old = getattr(self, name)
                    new = np.zeros((size,) + old.shape[1:], dtype=old.dtype)
                    new[: self.n] = old[: self.n]
                    setattr(self, name, new)
            self.frames[self.n : self.n + k] = frames
            self.values[self.n : self.n + k] = values
            self.encodings[self.n : self.n + k] = encoding
            self.n += k
            return
        f, v, e = self.view()
        keep = ~np.isin(f, frames)  # a new key on a keyed frame replaces it
        f = np.concatenate([f[keep], frames])
        order = np.argsort(f, kind="stable")
        v = np.concatenate([v[keep], values])[order]
        e = np.concatenate([e[keep], np.full(k, encoding, dtype=np.int8)])[order]
        self.n = 0
        self.frames = np.zeros(0, dtype=np.int64)
        self.merge(f[order], v, e)


class KeySet:
    """The keys a client holds for one clip, and its poses.

    ``apply(records)`` merges records in; ``pose(t)`` is the pose at ``t`` seconds (any time:
    before the first key a channel holds its first key's value, after its last its last one, as
    glTF says); ``poses(times)`` many at once. A channel without keys takes the header's rest
    value."""

    def __init__(self, header: KeyHeader):
        self.header = header
        self._tracks: dict[tuple[int, int], _Track] = {}

    def apply(self, records) -> None:
        for r in records:
            key = (r.joint, r.channel)
            if key not in self._tracks:
                self._tracks[key] = _Track(WIDTH[r.channel])
            self._tracks[key].merge(np.asarray(r.frames, dtype=np.int64), r.values, r.encoding)

    @property
    def key_count(self) -> int:
        return sum(t.n for t in self._tracks.values())

    def copy(self) -> "KeySet":
        out = KeySet(self.header)
        for key, (f, v, e) in self.channels().items():
            t = _Track(v.shape[1])
            t.merge(f.copy(), v.copy(), e.copy())
            out._tracks[key] = t
        return out

    def channel(self, joint: int, channel: int):
        """``(frames (K,), values (K, C) float32)`` of one channel (views), or None."""
        t = self._tracks.get((joint, channel))
        return None if t is None else t.view()[:2]

    def channels(self) -> dict:
        """``{(joint, channel): (frames (K,), values (K, C) float32, encodings (K,))}`` (views)."""
        return {k: t.view() for k, t in sorted(self._tracks.items())}

    def last_frame(self) -> int:
        """The last keyed frame of any channel (-1 with no keys)."""
        return max((int(t.frames[t.n - 1]) for t in self._tracks.values() if t.n), default=-1)

    def tracks(self) -> tuple:
        """The keys as `engine.Track` objects (LINEAR; shorts where every key is one)."""
        fps = self.header.fps
        out = []
        for (j, ch), (f, v, e) in self.channels().items():
            shorts = None
            if ch == ROTATION and (e == NORMALIZED_INT16).all():
                shorts = np.rint(v.astype(np.float64) / SHORT_SCALE).astype(np.int16)
            out.append(Track(j, CHANNEL_NAMES[ch], LINEAR, (f / fps).astype(np.float32), v.copy(), shorts=shorts))
        return tuple(out)

    def engine_keys(self, frame_count: int | None = None, max_error_mm: float = math.nan, reached_mm: float = math.nan,
                    worst_point: str = "", worst_frame: int = -1) -> EngineKeys:
        """The keys as `engine.EngineKeys` (for `engine.evaluate_tracks`, `formats.gltf.write_gltf`)."""
        h = self.header
        T = frame_count or h.frame_count or self.last_frame() + 1
        return EngineKeys(tuple(h.names), h.parents, h.rest_rotations, h.rest_translations, h.end_site_parents,
                          h.end_site_offsets, self.tracks(), LINEAR, h.fps, int(max(T, 1)), max_error_mm, h.shell_mm,
                          reached_mm, math.nan, worst_point, worst_frame)

    def poses(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations ``(N, J, 4)`` and translations ``(N, J, 3)`` (metres) at ``times``
        seconds ``(N,)``, computed as three.js computes them (`linear_poses`)."""
        return linear_poses(self.header, {k: v[:2] for k, v in self.channels().items()}, times)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` at ``t`` seconds."""
        rot, tr = self.poses([t])
        return rot[0], tr[0]
