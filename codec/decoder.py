"""The decoder: a clip's bytes to its motion, in the order of SPEC.md sections 4 to 6.

A clip is one metadata frame and one frame per chunk, each a zstd frame (`layout`). A
`ClipDecoder` is made from the metadata frame; it then decodes any chunk, frame range or pose
from chunk frames handed to it as bytes, wherever they were kept (an HDF5 file, a message, a
buffer). Checksums and where the bytes live are the container's business, not this module's::

    dec = ClipDecoder(enc.frames[0])
    clip = dec.decode(enc.frames[1:])            # or dec.decode(chunks, start, stop)
    rotations, translations = dec.pose(1.5, enc.frames[1:])
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from . import quat
from .clip import Clip, nominal_rate
from .errors import CorruptDataError, FormatError, InvalidParameterError
from .lattice import dequantize_joint_major
from .layout import decompress, uncoded_rotations, uncoded_translations, unpack_chunk, unpack_meta
from .metrics import matrix_columns
from .skeleton import Skeleton
from .streams import join
from .units import Unit

__all__ = ["ClipDecoder", "read_meta", "read_skeleton", "resolve_skeleton", "basis_matrix"]

# chunk frames: a list indexed by chunk number, or a function of the chunk number
Chunks = Sequence[bytes] | Callable[[int], bytes]

# -- 4. The metadata frame -------------------------------------------------------------------------

REQUIRED = ("frame_count", "frame_time", "unit", "skeleton", "rotation_joints", "rotation_steps", "translation_joints",
            "translation_steps", "constant_rotations", "constant_translations", "chunk_starts", "residuals")


def read_meta(frame: bytes, what: str, skeletons=None, dctx=None) -> dict:
    """SPEC 4: the fields of a metadata frame (zstd), its ``skeleton_ref`` resolved (4.1), every
    required field present. ``skeletons``: a mapping or a function from a ``skeleton_ref`` to
    the skeleton's frame (None when there is none); ``dctx``: a decompressor with the file's
    dictionary (SPEC 3.1)."""
    meta = unpack_meta(decompress(frame, f"{what} metadata", dctx), what)
    resolve_skeleton(meta, what, skeletons)
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise FormatError(f"{what}: metadata lacks {', '.join(missing)}")
    return meta


def resolve_skeleton(meta: dict, what: str, skeletons=None) -> None:
    """SPEC 4.1: put the skeleton a ``skeleton_ref`` names into ``meta["skeleton"]``."""
    if "skeleton_ref" in meta and "skeleton" not in meta:
        ref = meta["skeleton_ref"]
        found = None
        if skeletons is not None:
            found = skeletons(str(ref)) if callable(skeletons) else skeletons.get(str(ref))
        if found is None:
            raise FormatError(f"{what}: its skeleton {ref!r} is not in /skeletons")
        meta["skeleton"] = found if isinstance(found, dict) else read_skeleton(found, f"{what}: skeleton {ref!r}")


def read_skeleton(frame: bytes, where: str) -> dict:
    """SPEC 4.1: a shared skeleton's frame (zstd, never with the dictionary), read as a metadata
    frame holding only ``skeleton``."""
    skeleton = unpack_meta(decompress(frame, where), where).get("skeleton")
    if not isinstance(skeleton, dict):
        raise FormatError(f"{where}: no skeleton in it")
    return skeleton


class ClipDecoder:
    """One clip's decoder, made from its metadata frame (SPEC 4), which it checks.

    Attributes: ``meta`` (the metadata's fields), ``skeleton``, ``frame_count``, ``rate``
    (frames per second), ``starts`` (first frame of each chunk), ``chunk_count``.

    ``skeletons`` resolves a ``skeleton_ref`` (SPEC 4.1): a mapping or a function from the ref
    to the skeleton's zstd frame (or to its already read dict); ``dctx``: a zstd decompressor
    with the file's dictionary (`layout.dictionary_decompressor`), or None; ``what`` names the
    clip in error messages (e.g. ``"walk.mch5: clip 'walk'"``).
    """

    def __init__(self, meta_frame: bytes, skeletons: Mapping | Callable | None = None, dctx=None, what: str = "clip"):
        self.what = what
        self._dctx = dctx
        meta = read_meta(meta_frame, what, skeletons, dctx)
        try:
            self.skeleton = Skeleton.from_dict(meta["skeleton"])
            self.frame_count = int(meta["frame_count"])
            self.rot_joints = np.asarray(meta["rotation_joints"], dtype=np.int64)
            self.rot_steps = np.asarray(meta["rotation_steps"], dtype=np.float64)
            self.tr_joints = np.asarray(meta["translation_joints"], dtype=np.int64)
            self.tr_steps = np.asarray(meta["translation_steps"], dtype=np.float64)
            rot_const = np.asarray(meta["constant_rotations"], dtype=np.float64).reshape(-1, 4)
            tr_const = np.asarray(meta["constant_translations"], dtype=np.float64).reshape(-1, 3)
            self.starts = np.asarray(meta["chunk_starts"], dtype=np.int64)
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(f"{what}: malformed metadata ({e})") from None
        J = self.skeleton.joint_count
        sk = self.skeleton
        ur, ut = uncoded_rotations(sk, self.rot_joints), uncoded_translations(sk, self.tr_joints)
        if (rot_const.shape[0] != ur.size or tr_const.shape[0] != ut.size or self.rot_steps.shape != self.rot_joints.shape
                or self.tr_steps.shape != self.tr_joints.shape or (self.rot_joints.size and self.rot_joints.max() >= J)
                or (self.tr_joints.size and self.tr_joints.max() >= J)):
            raise FormatError(f"{what}: metadata arrays do not match the skeleton")
        # full (J, ...) constants: offsets everywhere, stored constants where given (SPEC 6.4)
        self.const_rot = quat.identity((J,))
        self.const_rot[ur] = rot_const
        self.const_tr = sk.offsets.copy()
        self.const_tr[ut] = tr_const
        st = self.starts
        if st.ndim != 1 or st.size < 1 or st[0] != 0 or (np.diff(st) <= 0).any() or st[-1] >= self.frame_count:
            raise FormatError(f"{what}: chunk_starts must start at 0 and increase below frame_count")
        try:
            bj = np.asarray(meta.get("basis_joints", []), dtype=np.int64)
            bq = np.asarray(meta.get("basis_quaternions", []), dtype=np.float64).reshape(-1, 4)
        except (TypeError, ValueError) as e:
            raise FormatError(f"{what}: malformed chart bases ({e})") from None
        if bj.size != bq.shape[0] or (bj.size and (bj.min() < 0 or bj.max() >= self.rot_joints.size)):
            raise FormatError(f"{what}: chart bases do not match the rotation joints")
        self.bases = np.broadcast_to(np.eye(3), (self.rot_joints.size, 3, 3)).copy()
        for i, q in zip(bj, bq):
            self.bases[i] = basis_matrix(q)
        self.meta = meta
        self.rate = nominal_rate(float(meta["frame_time"]))
        self.chunk_count = int(self.starts.size)
        self._starts = self.starts.tolist()
        self._cols = 3 * (self.rot_joints.size + self.tr_joints.size)

    # -- 5. Chunk payload ----------------------------------------------------------------------

    def _parse(self, c: int, frame: bytes, key_rows: int | None = None):
        """SPEC 5: chunk c's payload, checked against the metadata: (L, keys, refs, key stream,
        residual stream)."""
        what = f"{self.what}, chunk {c}"
        payload = decompress(frame, what, self._dctx)
        try:
            L, keys, refs, ks, rs = unpack_chunk(payload, key_rows)
        except CorruptDataError as e:
            raise CorruptDataError(f"{what}: {e}") from None
        end = self.starts[c + 1] if c + 1 < self.starts.size else self.frame_count
        if L != end - self.starts[c] or ks.shape[1] != self._cols or refs.size != 3 * self.rot_joints.size:
            raise CorruptDataError(f"{what}: sizes do not match the clip's metadata")
        return L, keys, refs, ks, rs

    # -- 6. Decoding a chunk -------------------------------------------------------------------

    def chunk(self, c: int, frame: bytes, out=None):
        """SPEC 6: local rotations (L, J, 4) and translations (L, J, 3) of chunk c from its
        frame, written into ``out = (rotations, translations)`` when given."""
        L, keys, refs, ks, rs = self._parse(c, frame)
        if keys.size == L and _exact_in_float(ks, L):
            # 6.1 with every frame a key: integrate the second differences column by column, in
            # float64 (exact here, and what dequantization needs): v = d0 + cumsum(cumsum(d1..))
            ints = ks.T.astype(np.float64)  # (C, L), contiguous: the planes are column-major
            d0 = ints[:, 0].copy()
            ints[:, 0] = 0.0
            np.cumsum(ints, axis=1, out=ints)
            ints[:, 0] = d0
            np.cumsum(ints, axis=1, out=ints)
        else:
            ints = self._lattice_values(L, keys, ks, rs)
        return self._motion(ints, refs, out)

    def rows(self, c: int, frame: bytes, rows: Sequence[int]):
        """SPEC 6 for a few chunk-relative frames ``rows`` (increasing) of chunk c, without
        decoding the whole chunk (what a pose needs): rotations (m, J, 4), translations (m, J, 3)."""
        rows = list(rows)
        L, keys, refs, ks, rs = self._parse(c, frame, key_rows=rows[-1] + 1)
        if keys.size == L and _exact_in_float(ks, L):
            # 6.1: v_r = d_0 + sum over 1 <= j <= r of (r - j + 1) d_j: one product with integer
            # weights, exact in float64 for the same reason as the cumulative sums; only the
            # rows up to the last wanted frame were decoded
            j = _RAMP[: ks.shape[0]] if ks.shape[0] <= _RAMP.shape[0] else np.arange(ks.shape[0], dtype=np.float64)[:, None]
            weights = np.maximum(np.array(rows, dtype=np.float64) + 1.0 - j, 0.0)
            weights[0] = 1.0
            ints = ks.T @ weights  # (C, m)
        else:
            ints = np.ascontiguousarray(self._lattice_values(L, keys, ks, rs)[:, rows])
        return self._motion(ints, refs, None, continuous=False)  # pose() picks the hemisphere

    def _lattice_values(self, L, keys, ks, rs):
        """SPEC 6.1-6.3: the lattice values n(t) of every frame of the chunk, ``(C, L)``: key
        values, the spline prediction, plus residuals (none in a keyframes-only chunk)."""
        if rs.shape[0] == 0:
            rs = np.zeros((L - keys.size, self._cols), dtype=np.int64)  # keyframes only
        return np.ascontiguousarray(join(ks, rs, keys, L).T)

    def _motion(self, ints: np.ndarray, refs: np.ndarray, out, continuous: bool = True):
        """SPEC 6.4: rotations and translations ``(m, J, ...)`` from a chunk's lattice values
        ``(C, m)`` and reference integers."""
        m = ints.shape[1]
        R, P = self.rot_joints.size, self.tr_joints.size
        if out is None:
            out = (np.empty((m,) + self.const_rot.shape), np.empty((m,) + self.const_tr.shape))
        out_r, out_t = out
        # constants first, over every joint: a broadcast copy is far cheaper than a fancy-indexed one
        if R < self.const_rot.shape[0]:
            out_r[...] = self.const_rot
        if R:
            rot = dequantize_joint_major(self.rot_steps, refs.reshape(R, 3), ints[: 3 * R].reshape(R, 3, m), self.bases,
                                         continuous)
            out_r[:, self.rot_joints] = rot.transpose(2, 0, 1)
        if P < self.const_tr.shape[0]:
            out_t[...] = self.const_tr
        if P:
            tr = ints[3 * R :].reshape(P, 3, m) * self.tr_steps[:, None, None]
            out_t[:, self.tr_joints] = tr.transpose(2, 0, 1)
        return out_r, out_t

    # -- the decoded clip, a frame range, a pose -----------------------------------------------

    def frame_range(self, start: int = 0, stop: int | None = None) -> tuple[int, int]:
        """``(a, b)``: frames ``start:stop`` (Python slice rules), not empty."""
        s = range(self.frame_count)[slice(start, stop)]
        if len(s) == 0:
            raise InvalidParameterError(f"frame range {start}:{stop} is empty for a clip of {self.frame_count} frames")
        return s.start, s.stop

    def chunks_of(self, a: int, b: int) -> range:
        """The chunks that hold frames ``a .. b - 1``."""
        return range(bisect.bisect_right(self._starts, a) - 1, bisect.bisect_left(self._starts, b))

    def decode(self, chunks: Chunks, start: int = 0, stop: int | None = None, name: str | None = None) -> Clip:
        """The clip, or its frames ``start:stop``, as a `Clip`. ``chunks``: the clip's chunk
        frames, a list of all of them or a function of the chunk number (only the chunks of
        the range are asked for); ``name`` defaults to the metadata's."""
        get = self._getter(chunks)
        a, b = self.frame_range(start, stop)
        J = self.skeleton.joint_count
        rot = np.empty((b - a, J, 4))
        tr = np.empty((b - a, J, 3))
        bounds = self._starts + [self.frame_count]
        for c in self.chunks_of(a, b):
            lo, hi = bounds[c], bounds[c + 1]
            x, y = max(a, lo), min(b, hi)
            whole = x == lo and y == hi  # decode straight into the output
            out = (rot[x - a : y - a], tr[x - a : y - a]) if whole else None
            r, t = self.chunk(c, get(c), out)
            if not whole:
                rot[x - a : y - a] = r[x - lo : y - lo]
                tr[x - a : y - a] = t[x - lo : y - lo]
        return self._clip(rot, tr, self.meta.get("name", "") if name is None else name, first=a)

    def _getter(self, chunks: Chunks):
        if callable(chunks):
            return chunks
        if len(chunks) != self.chunk_count:
            raise FormatError(f"{self.what}: {len(chunks)} chunk frames given, its metadata has {self.chunk_count} chunks")
        return chunks.__getitem__

    def _clip(self, rotations, translations, name: str, first: int = 0) -> Clip:
        """The decoded frames ``first:first + len(rotations)`` with the metadata's skeleton,
        frame_time and unit. Chunks are sign-continuous inside; whole chunks are flipped to
        continue their predecessor, so the Clip invariant holds without re-checking."""
        count = rotations.shape[0]
        bounds = self.starts[(self.starts > first) & (self.starts < first + count)] - first
        if bounds.size:
            dots = np.einsum("cjk,cjk->cj", rotations[bounds - 1], rotations[bounds])
            flips = np.cumsum(dots < 0, axis=0) % 2 == 1  # (pieces - 1, J)
            edges = np.concatenate([bounds, [count]])
            for p in np.nonzero(flips.any(axis=1))[0]:  # only the chunks that flip, per chunk
                rotations[edges[p] : edges[p + 1], flips[p]] *= -1.0
        u = self.meta["unit"]
        return Clip._trusted(self.skeleton, rotations, translations, float(self.meta["frame_time"]),
                             Unit(u["name"], float(u["metres"])), name=name, unit_guessed=bool(u.get("guessed", False)))

    def pose(self, time: float, chunks: Chunks):
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` at ``time`` seconds from the
        clip's chunk frames (a list, or a function of the chunk number): see `interpolate`."""
        get = self._getter(chunks)
        return self.interpolate(time, lambda c, k, n: self.rows(c, get(c), range(k, k + n)))

    def interpolate(self, time: float, rows_of: Callable):
        """The pose at ``time`` seconds, between the two nearest frames (normalised lerp of
        rotations), from ``rows_of(c, k, n)``: frames ``k .. k + n - 1`` of chunk c as
        (rotations, translations), e.g. `rows`, or a caller's cache of decoded chunks."""
        frames = self.frame_count
        f = float(time) * self.rate
        if not (0.0 <= f <= frames - 1 + 1e-9):
            raise InvalidParameterError(f"time {time} s is outside the clip (0 to {(frames - 1) / self.rate:.4f} s)")
        i = min(int(f), frames - 1)
        w = f - i
        starts = self._starts
        c = bisect.bisect_right(starts, i) - 1
        k = i - starts[c]
        if w <= 0.0 or i + 1 >= frames:
            r, t = rows_of(c, k, 1)
            return r[0].copy(), t[0].copy()
        end = starts[c + 1] if c + 1 < len(starts) else frames
        if i + 1 < end:
            (r0, r1), (t0, t1) = rows_of(c, k, 2)
        else:
            (r0,), (t0,) = rows_of(c, k, 1)
            (r1,), (t1,) = rows_of(c + 1, 0, 1)
        r1 = r1 * np.copysign(1.0, np.einsum("ij,ij->i", r0, r1))[:, None]  # the nearer of r1, -r1
        q = r0 + w * (r1 - r0)
        q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
        return q, t0 + w * (t1 - t0)


def basis_matrix(q32: np.ndarray) -> np.ndarray:
    """SPEC 6.4: the chart basis ``B_j`` of a stored float32 quaternion (normalised in float64),
    ``(3, 3)``; the encoder makes its bases with this too."""
    q = np.asarray(q32, dtype=np.float64)
    return matrix_columns(q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]))


_RAMP = np.arange(1024, dtype=np.float64)[:, None]  # row indices of a chunk's key stream, as floats


def _exact_in_float(d: np.ndarray, length: int) -> bool:
    """Whether every partial sum of integrating second differences ``d`` twice over ``length``
    frames stays below 2**53, so float64 sums are exact integers (always, on real clips)."""
    if d.dtype == np.int32 and length < 46_000:  # planes of at most 3 bytes: |d| < 2**23, no pass needed
        return True
    top = int(np.abs(d).max()) if d.size else 0
    return top * (1 + length * (length + 1) // 2) < 2**53
