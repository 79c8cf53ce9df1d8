"""Engine keys for frames as they are captured: an online keyframe encoder with a bounded delay.

Frames arrive one or a few at a time. The encoder works in blocks of ``lookahead`` frames: when
frame ``E + lookahead`` has arrived it chooses the keys of frames ``E + 1 .. E + lookahead`` and
emits them, so no frame waits for more than ``lookahead - 1`` later frames. Keys once emitted
never change: a client's pose at any time before the block's last frame is final; at that frame
a later key moves it only by float32 rounding (key times are float32, so the frame can fall a
hair past its key; three.js's slerpFlat normalizes at alpha 0). Every frame is within the bound (ACL's shell metric and the position of every joint and end site,
computed as three.js computes glTF LINEAR interpolation, checked on every frame of every block).

Per channel (a joint's rotation or translation) and block: a channel that stays within its
share of the bound of the value it holds keeps holding it (no key: glTF holds a channel's last
key); one that moves gets a key on the block's last frame, plus keys where its own LINEAR error
is largest until it is within its share (and, if it was holding, a key with the held value on
the block's first frame, so that the frames already sent keep their pose). Then the whole
skeleton is checked, and a frame that breaks the bound gets a float32 key on every channel above
the point that breaks it.

What the delay costs: keys on every moving channel at least once a block, and no look at the
frames after the block; the benchmark (benchmarks/bench_stream.py) measures the bytes against
`engine.engine_keys` on the whole clip. numpy only; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .clip import Clip
from .engine import ErrorReference, short_values, unit_shorts
from .errors import InvalidClipError, InvalidParameterError
from .keystream import FLOAT32, NORMALIZED_INT16, ROTATION, TRANSLATION, KeyHeader, KeyRecord, linear_poses
from .metrics import ACL_SHELL_MM
from .skeleton import Skeleton
from .units import UNITS

__all__ = ["Block", "OnlineEncoder", "DEFAULT_LOOKAHEAD"]

DEFAULT_LOOKAHEAD = 8  # frames: 58 ms of waiting at 120 Hz
_SHARE = 2.0  # each channel's own error allowed, in bounds per unit of lever (rotations)
_SHORT_SHARE = 0.5  # a rotation key is a normalized short where its rounding turns it by at most this
_MAX_REPAIRS = 64


@dataclass(frozen=True)
class Block:
    """What one block adds: ``records`` (`keystream.KeyRecord`, frames absolute), and the frames
    it makes final, ``first .. through``; ``reached_mm``: the worst error on them."""

    records: tuple
    first: int
    through: int
    reached_mm: float

    @property
    def key_count(self) -> int:
        return sum(r.key_count for r in self.records)


def _levers(skeleton: Skeleton, lengths: np.ndarray, end_offsets: np.ndarray, shell: float) -> np.ndarray:
    """Per joint: the longest chain (bone lengths ``(J,)``, metres) to any point below, plus the
    shell: a rotation error ``e`` there moves no checked point by more than ``lever * e``."""
    J = skeleton.joint_count
    reach = np.zeros(J)
    for e, p in enumerate(skeleton.end_site_parents):
        reach[p] = max(reach[p], float(np.linalg.norm(end_offsets[e])))
    for j in range(J - 1, -1, -1):
        p = skeleton.parents[j]
        if p >= 0:
            reach[p] = max(reach[p], reach[j] + lengths[j])
    return reach + shell


class OnlineEncoder:
    """Keys for a live source, block by block (see the module docstring).

    Args:
        skeleton: the source's skeleton (its unit: ``metres`` per unit).
        fps: frames per second; frame k is at ``k / fps`` seconds.
        max_error_mm: the bound; lookahead: frames per block (the delay), at least 1.
    Use: ``push(rotations (n, J, 4), translations (n, J, 3))`` as frames arrive (source unit),
    which returns the blocks completed; ``flush()`` when the source ends. ``header`` (a
    `keystream.KeyHeader`) exists once the first frame has arrived.
    """

    def __init__(self, skeleton: Skeleton, fps: float, metres: float = 1.0, max_error_mm: float = 1.0,
                 lookahead: int = DEFAULT_LOOKAHEAD, shell_mm: float = ACL_SHELL_MM):
        for what, v in (("max_error", max_error_mm), ("fps", fps), ("unit", metres), ("shell distance", shell_mm)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InvalidParameterError(f"{what} must be a positive number, got {v!r}")
        if type(lookahead) is not int or not 1 <= lookahead <= 4096:
            raise InvalidParameterError(f"lookahead must be a whole number of frames from 1 to 4096, got {lookahead!r}")
        self.skeleton = skeleton
        self.fps = float(fps)
        self.metres = float(metres)
        self.bound = max_error_mm / 1000.0
        self.max_error_mm = float(max_error_mm)
        self.lookahead = lookahead
        self.shell_mm = float(shell_mm)
        J = skeleton.joint_count
        sk_m = Skeleton(skeleton.names, skeleton.parents, skeleton.offsets * metres, skeleton.end_site_parents,
                        skeleton.end_site_offsets * metres, skeleton.channels)
        self._sk_m = sk_m
        self.header: KeyHeader | None = None
        self._ref = None
        self.frames_seen = 0
        self._buf_r = np.zeros((0, J, 4))  # frames E .. (E is the last block's end)
        self._buf_t = np.zeros((0, J, 3))
        self._E = 0
        # per channel c (rotation of joint j: c = j; translation: c = J + j): its last key
        self._last_frame = np.full(2 * J, -1, dtype=np.int64)
        self._last_val = np.zeros((2 * J, 4), dtype=np.float32)
        self._last_enc = np.zeros(2 * J, dtype=np.int8)
        anc = np.zeros((J, J), dtype=bool)
        for v in range(J):
            a = v
            while a >= 0:
                anc[v, a] = True
                a = skeleton.parents[a]
        self._above = anc[np.concatenate([np.arange(J), skeleton.end_site_parents]).astype(np.int64)]

    # -- input ---------------------------------------------------------------------------------

    def push(self, rotations, translations) -> list[Block]:
        """Add frames (``(n, J, 4)`` unit quaternions, ``(n, J, 3)`` in the source unit)."""
        J = self.skeleton.joint_count
        rot = np.asarray(rotations, dtype=np.float64).reshape(-1, J, 4)
        tr = np.asarray(translations, dtype=np.float64).reshape(-1, J, 3) * self.metres
        if rot.shape[0] != tr.shape[0]:
            raise InvalidParameterError("push needs as many rotations as translations")
        if not (np.isfinite(rot).all() and np.isfinite(tr).all()):
            raise InvalidClipError(f"frame {self.frames_seen + int(np.nonzero(~(np.isfinite(rot).all(axis=(1, 2)) & np.isfinite(tr).all(axis=(1, 2))))[0][0])} "
                                   "holds NaN or infinity")
        if rot.shape[0] == 0:
            return []
        norms = np.linalg.norm(rot, axis=-1)
        if (np.abs(norms - 1.0) > 1e-3).any():
            raise InvalidClipError(f"frame {self.frames_seen + int(np.nonzero((np.abs(norms - 1.0) > 1e-3).any(axis=1))[0][0])}: "
                                   "rotations must be unit quaternions")
        rot = rot / norms[..., None]
        prev = self._buf_r[-1:] if self._buf_r.shape[0] else None
        rot = quat.continuous(rot if prev is None else np.concatenate([prev, rot]), axis=0)[0 if prev is None else 1:]
        if self.header is None:
            self._start(rot[0], tr[0])
        self._buf_r = np.concatenate([self._buf_r, rot])
        self._buf_t = np.concatenate([self._buf_t, tr])
        self.frames_seen += rot.shape[0]
        out = []
        while self._buf_r.shape[0] > self.lookahead:
            out.append(self._block(self.lookahead))
        return out

    def flush(self) -> list[Block]:
        """The keys of the frames still waiting (the source has ended)."""
        if self._buf_r.shape[0] <= 1:
            return []
        return [self._block(self._buf_r.shape[0] - 1)]

    def _start(self, rot0, tr0) -> None:
        sk = self.skeleton
        rest_r = rot0.astype(np.float32).astype(np.float64)  # float32 values: a first key equals them
        rest_t = tr0.astype(np.float32).astype(np.float64)
        self.header = KeyHeader(tuple(sk.names), sk.parents.copy(), rest_r, rest_t, sk.end_site_parents.copy(),
                                self._sk_m.end_site_offsets.copy(), self.fps, self.shell_mm, None)
        J = sk.joint_count
        self._last_val[:J] = rest_r
        self._last_val[J:, :3] = rest_t
        lengths = np.linalg.norm(np.maximum(np.abs(tr0), np.abs(self._sk_m.offsets)), axis=-1)
        self._levers = _levers(sk, lengths, self._sk_m.end_site_offsets, self.shell_mm / 1000.0)
        self._tol = np.concatenate([_SHARE * self.bound / self._levers, np.full(J, _SHARE * self.bound)])
        self._short_tol = _SHORT_SHARE * self.bound / self._levers

    # -- one block -----------------------------------------------------------------------------

    def _block(self, B: int) -> Block:
        """Keys of frames E + 1 .. E + B (the buffer holds frames E .. E + B and maybe more)."""
        J = self.skeleton.joint_count
        self._ref = None
        src_r, src_t = self._buf_r[: B + 1], self._buf_t[: B + 1]
        # per channel values (B + 1, 2J, 4): rotations, then translations (4th component unused)
        src = np.zeros((B + 1, 2 * J, 4))
        src[:, :J] = src_r
        src[:, J:, :3] = src_t
        stored = src.astype(np.float32)  # a key's value: float32, or a normalized short where close enough
        enc = np.zeros((B + 1, 2 * J), dtype=np.int8)
        shorts = unit_shorts(src_r)
        sv = short_values(shorts)
        near = quat.angle(quat.mul(quat.conj(src_r), sv / np.linalg.norm(sv, axis=-1, keepdims=True))) <= self._short_tol
        stored[:, :J][near] = sv[near]
        enc[:, :J][near] = NORMALIZED_INT16
        held = self._last_val.astype(np.float64)
        rot = np.arange(2 * J) < J
        # which channels move: the held value is off by more than their share somewhere in the block
        err_hold = self._channel_error(np.broadcast_to(held, src.shape), src, rot)[1:]
        moving = (err_hold > self._tol).any(axis=0)
        keys = np.zeros((B + 1, 2 * J), dtype=bool)
        keys[0, moving] = True
        keys[B, moving] = True
        self._split(keys, stored, src, held, rot)
        for _ in range(_MAX_REPAIRS):
            errors, local = self._errors(keys, stored, enc, src_r, src_t, B)
            bad_t, bad_v = np.nonzero(errors > self.bound * 1000.0 * (1.0 - 1e-9))
            if bad_t.size == 0:
                break
            if (bad_t == 0).any():
                raise InvalidParameterError(f"a bound of {self.max_error_mm:g} mm is below what float32 values hold "
                                            f"for this source; use a larger bound")
            # as engine_keys mends a clip: for each point over the bound, the channel above it whose own
            # error is the largest share of its tolerance gets a float32 key on that frame
            ratio = np.where(keys, -1.0, self._channel_error(local, src, rot) / np.maximum(self._tol, 1e-300))
            above = np.concatenate([self._above, self._above], axis=1)[bad_v]  # (n, 2J): both channels of each joint above
            cand = np.where(above, ratio[bad_t], -1.0)
            best = cand.argmax(axis=1)
            ok = cand[np.arange(best.size), best] > 0
            tt, cc = bad_t[ok], best[ok]
            if not ok.all():  # every channel above is keyed there: its stored value is too coarse
                t2, c2 = np.nonzero(above[~ok] & (enc[bad_t[~ok]] == NORMALIZED_INT16))
                if t2.size == 0 and tt.size == 0:
                    raise InvalidParameterError(f"a bound of {self.max_error_mm:g} mm is below what float32 values "
                                                f"hold for this source; use a larger bound")
                tt, cc = np.concatenate([tt, bad_t[~ok][t2]]), np.concatenate([cc, c2])
            start = ~keys[0, cc]  # a channel that was holding starts moving: keys on both ends
            keys[0, cc[start]] = True
            keys[B, cc[start]] = True
            stuck = keys[tt, cc]  # keyed already: its normalized short is too coarse there
            stored[tt[stuck], cc[stuck]] = src[tt[stuck], cc[stuck]].astype(np.float32)
            enc[tt[stuck], cc[stuck]] = FLOAT32
            keys[tt, cc] = True
        else:
            raise AssertionError("internal: the online check did not converge")
        return self._commit(keys, stored, enc, B, float(errors.max()) if errors.size else 0.0)

    def _channel_error(self, values, src, rot) -> np.ndarray:
        """``(n, N)``: angle (radians; rotations) or distance (metres) of values from the source."""
        out = np.empty(src.shape[:2])
        v, s = values[:, rot], src[:, rot]
        dot = np.abs(np.einsum("tck,tck->tc", v, s)) / np.maximum(np.linalg.norm(v, axis=-1), 1e-300)
        out[:, rot] = 2.0 * np.arccos(np.minimum(dot, 1.0))
        out[:, ~rot] = np.linalg.norm(values[:, ~rot, :3] - src[:, ~rot, :3], axis=-1)
        return out

    def _split(self, keys, stored, src, held, rot) -> None:
        """Add keys where a moving channel's own LINEAR error is over its share: per segment
        between keys, its worst frame, until none is over (row 0's value is the held one)."""
        B = keys.shape[0] - 1
        vals = stored.astype(np.float64)
        vals[0] = held
        idx = np.arange(B + 1)[:, None]
        for _ in range(B):
            last = np.maximum.accumulate(np.where(keys, idx, -1), axis=0)
            nxt = np.minimum.accumulate(np.where(keys, idx, B + 1)[::-1], axis=0)[::-1]
            cols = np.nonzero(keys[0])[0]
            if cols.size == 0:
                return
            a, b = last[:, cols], nxt[:, cols]
            inner = ~keys[:, cols]
            a = np.where(inner, a, idx)
            b = np.where(inner, b, idx)
            w = np.where(b > a, (idx - a) / np.maximum(b - a, 1), 0.0)[..., None]
            cc = np.broadcast_to(cols, a.shape)
            va, vb = vals[a, cc], vals[b, cc]
            r = rot[cols]
            # rotations: lerp along the shorter arc, normalized (near enough to slerp for choosing keys)
            flip = np.where((np.einsum("tck,tck->tc", va, vb) < 0) & r[None, :], -1.0, 1.0)[..., None]
            v = va * (1.0 - w) + vb * flip * w
            v[:, r] /= np.maximum(np.linalg.norm(v[:, r], axis=-1, keepdims=True), 1e-300)
            err = np.where(inner, self._channel_error(v, src[:, cols], r), 0.0)
            over = err > self._tol[cols][None, :]
            if not over.any():
                return
            # the worst frame of each segment that is over (one key per segment and round)
            t, k = np.nonzero(over)
            seg = k * (B + 1) + a[t, k]
            order = np.lexsort((-err[t, k], seg))
            first = np.ones(order.size, dtype=bool)
            first[1:] = seg[order][1:] != seg[order][:-1]
            pick = order[first]
            keys[t[pick], cols[k[pick]]] = True

    def _tracks(self, keys, stored, enc, B):
        """Per channel with keys: its frames and values, the last key held before the block first."""
        J = self.skeleton.joint_count
        E = self._E
        out = []
        for c in range(2 * J):
            rows = np.nonzero(keys[:, c])[0]
            f_prev = self._last_frame[c]
            if rows.size == 0 and f_prev < 0:
                continue
            frames = E + rows
            vals = stored[rows, c].copy()
            encs = enc[rows, c].copy()
            if rows.size and rows[0] == 0:  # the block's first frame: the value held there
                vals[0] = self._last_val[c]
                encs[0] = self._last_enc[c] if f_prev >= 0 else FLOAT32
            if f_prev >= 0 and (rows.size == 0 or frames[0] > f_prev):
                frames = np.concatenate([[f_prev], frames])
                vals = np.concatenate([self._last_val[c : c + 1], vals])
                encs = np.concatenate([self._last_enc[c : c + 1], encs])
            out.append((c, frames, vals, encs))
        return out

    def _errors(self, keys, stored, enc, src_r, src_t, B):
        """The bound's error ``(B + 1, V)`` mm of frames E .. E + B as a client computes them
        (frame E was checked with the block before: zeros, except frame 0 in the first block),
        and the client's local values ``(B + 1, 2J, 4)``."""
        J = self.skeleton.joint_count
        channels = {}
        for c, frames, vals, _ in self._tracks(keys, stored, enc, B):
            channels[(c % J, ROTATION if c < J else TRANSLATION)] = (frames, vals if c < J else vals[:, :3])
        times = (self._E + np.arange(B + 1)) / self.fps
        rot, tr = linear_poses(self.header, channels, times)
        first = 0 if self._E == 0 else 1  # frame 0 once, then each block's new frames
        if self._ref is None:  # the block's source, made once for its repair rounds
            self._ref = ErrorReference(Clip(self._sk_m, src_r[first:], src_t[first:], 1.0 / self.fps, UNITS["m"]),
                                       self.shell_mm)
        err = self._ref.errors(rot[first:], tr[first:])
        if first:
            err = np.vstack([np.zeros((1, err.shape[1])), err])
        local = np.zeros((B + 1, 2 * J, 4))
        local[:, :J] = rot
        local[:, J:, :3] = tr
        return err, local

    def _commit(self, keys, stored, enc, B, reached_mm) -> Block:
        J = self.skeleton.joint_count
        E = self._E
        records = []
        for c, frames, vals, encs in self._tracks(keys, stored, enc, B):
            new = frames >= E
            if self._last_frame[c] == E:  # the key on E was sent with the block before
                new &= frames > E
            if not new.any():
                continue
            frames, vals, encs = frames[new], vals[new], encs[new]
            ch = ROTATION if c < J else TRANSLATION
            for e in (NORMALIZED_INT16, FLOAT32):
                m = encs == e
                if not m.any():
                    continue
                v = vals[m] if ch == ROTATION else vals[m, :3]
                st = np.rint(v.astype(np.float64) * 32767.0).astype(np.int16) if e == NORMALIZED_INT16 else v
                records.append(KeyRecord(c % J, ch, int(e), frames[m], st))
            self._last_frame[c] = frames[-1]
            self._last_val[c] = vals[-1]
            self._last_enc[c] = encs[-1]
        self._E = E + B
        self._buf_r = self._buf_r[B:]
        self._buf_t = self._buf_t[B:]
        return Block(tuple(records), E + 1, E + B, reached_mm)
