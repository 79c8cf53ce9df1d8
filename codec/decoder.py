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
import unicodedata
import functools
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from . import quat
from .clip import Clip, nominal_rate
from .errors import CorruptDataError, FormatError, InvalidClipError, InvalidParameterError
from .lattice import chart_scales, dequantize_joint_major
from .layout import METADATA_MAX, decompress, uncoded_rotations, uncoded_translations, unpack_chunk, unpack_meta
from .metrics import matrix_columns
from .skeleton import Skeleton
from .streams import join
from .units import Unit

__all__ = ["ClipDecoder", "read_meta", "read_skeleton", "resolve_skeleton", "make_skeleton", "basis_matrix", "has_control_characters",
           "MAX_FRAMES", "EXPANSION"]

# chunk frames: a list indexed by chunk number, or a function of the chunk number
Chunks = Sequence[bytes] | Callable[[int], bytes]

# -- 4. The metadata frame -------------------------------------------------------------------------

REQUIRED = ("frame_count", "frame_time", "unit", "skeleton", "rotation_joints", "rotation_steps", "translation_joints",
            "translation_steps", "constant_rotations", "constant_translations", "chunk_starts", "residuals")

# Limits of SPEC 7, which no file mocodec writes comes near and which keep a decoder's memory
# bounded by the file's bytes: a clip has fewer than 2**31 frames, and decodes to at most
# EXPANSION joint-frames per byte it stores (a keyframes-only or constant clip expands a lot:
# measured at most ~265 with 256-frame chunks, ~4,100 for the chunk frames alone of a constant
# clip in 4096-frame chunks); a chunk's key stream stays far from 64-bit overflow.
MAX_FRAMES = 2**31 - 1
EXPANSION = 4096
KEY_STREAM_MAX = 2**58
UNIT_TOLERANCE = 1e-6  # |norm - 1| of a stored constant rotation (binary64 values)
BASIS_TOLERANCE = 1e-3  # |norm - 1| of a chart basis quaternion (binary32 values, normalised on use)


def read_meta(frame: bytes, what: str, skeletons=None, dctx=None) -> dict:
    """SPEC 4: the fields of a metadata frame (zstd), its ``skeleton_ref`` resolved (4.1), every
    required field present. ``skeletons``: a mapping or a function from a ``skeleton_ref`` to
    the skeleton's frame, its dict or its `Skeleton` (None when there is none); ``dctx``: a decompressor with the file's
    dictionary (SPEC 3.1). The fields' types and values are checked by `ClipDecoder`."""
    meta = unpack_meta(decompress(frame, f"{what} metadata", dctx, METADATA_MAX), what)
    resolve_skeleton(meta, what, skeletons)
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise FormatError(f"{what}: metadata lacks {', '.join(missing)}")
    return meta


def resolve_skeleton(meta: dict, what: str, skeletons=None) -> None:
    """SPEC 4.1: put the skeleton a ``skeleton_ref`` names into ``meta["skeleton"]``."""
    if "skeleton_ref" in meta and "skeleton" not in meta:
        ref = meta["skeleton_ref"]
        if not isinstance(ref, str):
            raise FormatError(f"{what}: skeleton_ref must be a string, got {_shown(ref)}")
        found = None
        if skeletons is not None:
            found = skeletons(ref) if callable(skeletons) else skeletons.get(ref)
        if found is None:
            raise FormatError(f"{what}: its skeleton {ref!r} is not in /skeletons")
        meta["skeleton"] = found if isinstance(found, (dict, Skeleton)) else read_skeleton(found, f"{what}: skeleton {ref!r}")


def read_skeleton(frame: bytes, where: str) -> dict:
    """SPEC 4.1: a shared skeleton's frame (zstd, never with the dictionary), read as a metadata
    frame holding only ``skeleton``."""
    skeleton = unpack_meta(decompress(frame, where, None, METADATA_MAX), where).get("skeleton")
    if not isinstance(skeleton, dict):
        raise FormatError(f"{where}: no skeleton in it")
    return skeleton


def make_skeleton(frame: bytes, where: str) -> Skeleton:
    """A shared skeleton's frame (SPEC 4.1) as a checked `Skeleton`, made once for every clip
    that refers to it (a `ClipDecoder` takes it as it is)."""
    return _skeleton(read_skeleton(frame, where), where)


def _shown(value, width: int = 60) -> str:
    """A value read from a file, for a message: repr (escapes control characters), cut short."""
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


class _Fields:
    """Checks of metadata fields (SPEC 4 and 7): each returns the value as the decoder uses it,
    or raises FormatError naming the clip and the field."""

    def __init__(self, meta: dict, what: str):
        self.meta, self.what = meta, what

    def fail(self, key: str, must: str):
        value = self.meta.get(key)
        raise FormatError(f"{self.what}: metadata field {key} must be {must}, got {_shown(value)}")

    def integer(self, key: str, lo: int, hi: int, value=None) -> int:
        v = self.meta[key] if value is None else value
        if type(v) is not int or not lo <= v <= hi:
            self.fail(key, f"an integer from {lo:,} to {hi:,}")
        return v

    def number(self, key: str, value=None) -> float:
        v = self.meta[key] if value is None else value
        if type(v) not in (int, float) or not np.isfinite(v):
            self.fail(key, "a finite number")
        return float(v)

    def ints(self, key: str, lo: int, hi: int, value=None, increasing: bool = False) -> np.ndarray:
        """A list of integers in ``lo .. hi - 1`` (strictly increasing if asked)."""
        v = self.meta[key] if value is None else value
        a = _int_list(v, lo, hi, increasing)
        if a is None:
            self.fail(key, f"a list of{' increasing' if increasing else ''} integers from {lo} to {hi - 1}")
        return a

    def floats(self, key: str, width: int | None, count: int, value=None) -> np.ndarray:
        """Finite numbers, ``(count,)`` or ``(count, width)`` (JSON numbers or a binary array)."""
        v = self.meta[key] if value is None else value
        shape = (count,) if width is None else (count, width)
        try:
            a = np.asarray(v, dtype=np.float64) if isinstance(v, list) else None
        except (TypeError, ValueError, OverflowError):
            a = None
        if a is not None and a.size == 0 and count == 0:
            a = a.reshape(shape)
        if a is None or a.shape != shape or not np.isfinite(a).all():
            self.fail(key, f"{count} finite number{'s' if count != 1 else ''}" + (f" in rows of {width}" if width else ""))
        return a

    def text(self, key: str, value=None, optional: bool = False) -> str:
        v = self.meta.get(key) if value is None else value
        if not isinstance(v, str) or _has_control(v):
            self.fail(key, "a string without control characters")
        return v


def _int_list(v, lo: int, hi: int, increasing: bool) -> np.ndarray | None:
    """A JSON list of integers in ``lo .. hi - 1`` (not floats, not bools), strictly increasing
    if asked, as int64; else None. Python's own loops: these lists are a skeleton's or a clip's
    chunks long, where they beat numpy's per-call cost."""
    if not isinstance(v, list):
        return None
    if not all(type(x) is int for x in v):
        return None
    if v and (min(v) < lo or max(v) >= hi):
        return None
    if increasing and not all(a < b for a, b in zip(v, v[1:])):
        return None
    return np.array(v, dtype=np.int64)


def has_control_characters(text: str) -> bool:
    """Whether ``text`` holds control, format, surrogate, line or paragraph separator characters
    (Unicode Cc, Cf, Cs, Zl, Zp): from a file, they would reach a terminal or a file's structure
    (a NUL, a newline, an ANSI escape, a right-to-left override)."""
    return not text.isprintable() and any(unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Zl", "Zp") for ch in text)


_has_control = has_control_characters


def _skeleton(d, what: str) -> Skeleton:
    """SPEC 4: the metadata's skeleton, every field checked, as a `Skeleton`."""
    if not isinstance(d, dict):
        raise FormatError(f"{what}: metadata field skeleton must be an object, got {_shown(d)}")
    f = _Fields(d, what)
    for key in ("names", "parents", "offsets", "end_site_parents", "end_site_offsets", "channels"):
        if key not in d:
            raise FormatError(f"{what}: the skeleton lacks {key}")
    names = d["names"]
    if not isinstance(names, list) or not names:
        f.fail("names", "a list of joint names")
    for n in names:
        if not isinstance(n, str) or _has_control(n) or len(n) > 256:
            raise FormatError(f"{what}: joint name {_shown(n)} is not a string of at most 256 characters without "
                              f"control characters")
    J = len(names)
    parents = f.ints("parents", -1, J)
    if parents.size != J:
        f.fail("parents", f"{J} integers (one per joint)")
    offsets = f.floats("offsets", 3, J)
    es_parents = f.ints("end_site_parents", 0, J)
    es_offsets = f.floats("end_site_offsets", 3, es_parents.size)
    channels = d["channels"]
    if not isinstance(channels, list) or len(channels) != J or not all(isinstance(c, list) for c in channels):
        f.fail("channels", f"{J} lists of channel names")
    try:  # Skeleton checks every channel name against the six it knows
        return Skeleton(names=tuple(names), parents=parents, offsets=offsets, end_site_parents=es_parents,
                        end_site_offsets=es_offsets, channels=tuple(tuple(c) for c in channels))
    except (InvalidClipError, TypeError) as e:
        raise FormatError(f"{what}: the skeleton is malformed ({str(e)[:120]})") from None


def _informative(f: _Fields, joints: int) -> None:
    """SPEC 4's optional informative fields: absent, or of their stated type."""
    m = f.meta
    if "name" in m:
        f.text("name")
    if "keyframe_count" in m:
        f.integer("keyframe_count", 0, MAX_FRAMES)
    if "max_error_mm" in m:
        if f.number("max_error_mm") < 0:
            f.fail("max_error_mm", "a number of millimetres, 0 or more")
    if "worst_joint" in m:
        f.text("worst_joint")
    if "worst_frame" in m:
        f.integer("worst_frame", 0, MAX_FRAMES)
    if "source" in m:
        src = m["source"]
        if (not isinstance(src, dict) or not isinstance(src.get("file", ""), str) or _has_control(src.get("file", ""))
                or not (type(src.get("bytes", 0)) is int and src.get("bytes", 0) >= 0)
                or not (isinstance(src.get("sha256", "0" * 64), str) and len(src.get("sha256", "0" * 64)) == 64)):
            f.fail("source", 'an object {"file": a name, "bytes": a size, "sha256": 64 hex digits}')


class ClipDecoder:
    """One clip's decoder, made from its metadata frame (SPEC 4), which it checks.

    Attributes: ``meta`` (the metadata's fields), ``skeleton``, ``frame_count``, ``rate``
    (frames per second), ``starts`` (first frame of each chunk), ``chunk_count``.

    ``skeletons`` resolves a ``skeleton_ref`` (SPEC 4.1): a mapping or a function from the ref
    to the skeleton's zstd frame (or to its already read dict or `Skeleton`); ``dctx``: a zstd decompressor
    with the file's dictionary (`layout.dictionary_decompressor`), or None; ``what`` names the
    clip in error messages (e.g. ``"walk.mch5: clip 'walk'"``); ``stored_bytes``: the bytes the
    clip stores (its metadata and chunk frames), which bounds how far it may expand (SPEC 7:
    a container reading untrusted bytes gives it; None skips that check).

    Every field is checked here, once (SPEC 7): a FormatError names the clip and the field.
    """

    def __init__(self, meta_frame: bytes, skeletons: Mapping | Callable | None = None, dctx=None, what: str = "clip",
                 stored_bytes: int | None = None):
        self.what = what
        self._dctx = dctx
        meta = read_meta(meta_frame, what, skeletons, dctx)
        f = _Fields(meta, what)
        self.frame_count = f.integer("frame_count", 1, MAX_FRAMES)
        frame_time = f.number("frame_time")
        if not (frame_time > 0 and np.isfinite(1.0 / frame_time)):
            f.fail("frame_time", "a positive number of seconds with a finite rate (1 / frame_time)")
        unit = meta["unit"]
        if (not isinstance(unit, dict) or not isinstance(unit.get("name"), str) or not unit["name"]
                or len(unit["name"]) > 64 or _has_control(unit["name"]) or type(unit.get("metres")) not in (int, float)
                or not (np.isfinite(unit["metres"]) and unit["metres"] > 0)
                or not isinstance(unit.get("guessed", False), bool)):
            f.fail("unit", 'an object {"name": a short string, "metres": a positive number, "guessed": true or false}')
        sk = meta["skeleton"]  # a shared skeleton comes checked and made already
        self.skeleton = sk if isinstance(sk, Skeleton) else _skeleton(sk, what)
        sk = self.skeleton
        J = sk.joint_count
        if stored_bytes is not None and self.frame_count * J > EXPANSION * stored_bytes:
            raise FormatError(f"{what}: metadata field frame_count {self.frame_count:,} with {J} joints is more than the "
                              f"{stored_bytes:,} bytes the clip stores can hold ({EXPANSION:,} joint-frames a byte); "
                              f"the file is corrupt")
        self.rot_joints = f.ints("rotation_joints", 0, J, increasing=True)
        self.tr_joints = f.ints("translation_joints", 0, J, increasing=True)
        R, P = self.rot_joints.size, self.tr_joints.size
        self.rot_steps = f.floats("rotation_steps", None, R)
        self.tr_steps = f.floats("translation_steps", None, P)
        if R and not ((self.rot_steps > 0) & (self.rot_steps <= 1)).all():
            f.fail("rotation_steps", "numbers above 0 and at most 1 (modified Rodrigues parameters)")
        if P and not ((self.tr_steps > 0) & (self.tr_steps <= 1e30)).all():
            f.fail("translation_steps", "numbers above 0 and at most 1e30")
        ur, ut = uncoded_rotations(sk, self.rot_joints), uncoded_translations(sk, self.tr_joints)
        rot_const = f.floats("constant_rotations", 4, ur.size)
        if ur.size and np.abs(np.sqrt(np.einsum("ij,ij->i", rot_const, rot_const)) - 1.0).max() > UNIT_TOLERANCE:
            f.fail("constant_rotations", f"unit quaternions (norm within {UNIT_TOLERANCE:g} of 1)")
        tr_const = f.floats("constant_translations", 3, ut.size)
        self.starts = f.ints("chunk_starts", 0, self.frame_count, increasing=True)
        if self.starts.size < 1 or self.starts[0] != 0:
            f.fail("chunk_starts", "a list of increasing frame numbers starting at 0 and below frame_count")
        # full (J, ...) constants: offsets everywhere, stored constants where given (SPEC 6.4)
        self.const_rot = quat.identity((J,))
        self.const_rot[ur] = rot_const
        self.const_tr = sk.offsets.copy()
        self.const_tr[ut] = tr_const
        bj = f.ints("basis_joints", 0, R, value=meta.get("basis_joints", []), increasing=True)
        bq = f.floats("basis_quaternions", 4, bj.size, value=meta.get("basis_quaternions", []))
        if bj.size and np.abs(np.sqrt(np.einsum("ij,ij->i", bq, bq)) - 1.0).max() > BASIS_TOLERANCE:
            f.fail("basis_quaternions", f"unit quaternions (norm within {BASIS_TOLERANCE:g} of 1)")
        if not isinstance(meta["residuals"], bool):
            f.fail("residuals", "true or false")
        _informative(f, J)
        self.bases = np.repeat(_EYE3, R, axis=0)
        if bj.size:
            self.bases[bj] = basis_matrix(bq)
        self.meta = meta
        self.frame_time = frame_time
        self.unit = Unit(unit["name"], float(unit["metres"]))
        self.rate = nominal_rate(frame_time)
        self.chunk_count = int(self.starts.size)
        self._starts = self.starts.tolist()
        self._cols = 3 * (R + P)
        self._scale = None  # chart_scales, made on first use

    # -- 5. Chunk payload ----------------------------------------------------------------------

    def _parse(self, c: int, frame: bytes, key_rows: int | None = None):
        """SPEC 5: chunk c's payload, checked against the metadata: (L, keys, refs, key stream,
        residual stream)."""
        what = f"{self.what}, chunk {c}"
        end = self._starts[c + 1] if c + 1 < len(self._starts) else self.frame_count
        length = end - self._starts[c]
        # the largest payload the header's counts allow: 4-byte planes, K + N <= L rows (SPEC 5)
        limit = 24 + 4 * (length - 1 + 3 * self.rot_joints.size + length * self._cols)
        payload = decompress(frame, what, self._dctx, limit)
        try:
            L, keys, refs, ks, rs = unpack_chunk(payload, key_rows)
        except CorruptDataError as e:
            raise CorruptDataError(f"{what}: {e}") from None
        if L != length or ks.shape[1] != self._cols or refs.size != 3 * self.rot_joints.size:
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
            ints = self._lattice_values(L, keys, ks, rs, c)
        return self._motion(ints, refs, out)

    def rows(self, c: int, frame: bytes, rows: Sequence[int]):
        """SPEC 6 for a few chunk-relative frames ``rows`` (increasing) of chunk c, without
        decoding the whole chunk (what a pose needs): rotations (m, J, 4), translations (m, J, 3)."""
        rows = tuple(rows)
        L, keys, refs, ks, rs = self._parse(c, frame, key_rows=rows[-1] + 1)
        if keys.size == L and _exact_in_float(ks, L):
            # 6.1: v_r = d_0 + sum over 1 <= j <= r of (r - j + 1) d_j: one product with integer
            # weights, exact in float64 for the same reason as the cumulative sums; only the
            # rows up to the last wanted frame were decoded
            ints = ks.T @ _weights(rows, ks.shape[0])  # (C, m)
        else:
            ints = np.ascontiguousarray(self._lattice_values(L, keys, ks, rs, c)[:, rows])
        return self._motion(ints, refs, None, continuous=False)  # pose() picks the hemisphere

    def keyframes(self, chunks: Chunks) -> np.ndarray:
        """``(K,)`` int64: the clip's keyframes (SPEC 5, each chunk's key rows) as frame indices,
        from its chunk frames (a list, or a function of the chunk number)."""
        get = self._getter(chunks)
        return np.concatenate([self._parse(c, get(c))[1] + self.starts[c] for c in range(self.chunk_count)])

    def _lattice_values(self, L, keys, ks, rs, c):
        """SPEC 6.1-6.3: the lattice values n(t) of every frame of the chunk, ``(C, L)``: key
        values, the spline prediction, plus residuals (none in a keyframes-only chunk)."""
        top = int(np.abs(ks).max()) if ks.size else 0
        if top * (1 + keys.size * (keys.size + 1) // 2) >= KEY_STREAM_MAX:  # SPEC 7: far from int64 overflow
            raise CorruptDataError(f"{self.what}, chunk {c}: its key stream integrates past the format's "
                                   f"range (2**58); the file is corrupt")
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
            if self._scale is None:
                self._scale = chart_scales(self.rot_steps, self.bases)
            rot = dequantize_joint_major(self.rot_steps, refs.reshape(R, 3), ints[: 3 * R].reshape(R, 3, m), self.bases,
                                         continuous, self._scale)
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
        self.continue_signs(rotations, first)
        return Clip._trusted(self.skeleton, rotations, translations, self.frame_time, self.unit, name=name,
                             unit_guessed=self.meta["unit"].get("guessed", False))

    def continue_signs(self, rotations: np.ndarray, first: int = 0) -> None:
        """Flip, in place, whole chunks of decoded frames ``first:first + len(rotations)`` (each
        sign-continuous inside) so that each continues its predecessor."""
        count = rotations.shape[0]
        bounds = self.starts[(self.starts > first) & (self.starts < first + count)] - first
        if bounds.size:
            dots = np.einsum("cjk,cjk->cj", rotations[bounds - 1], rotations[bounds])
            flips = np.cumsum(dots < 0, axis=0) % 2 == 1  # (pieces - 1, J)
            edges = np.concatenate([bounds, [count]])
            for p in np.nonzero(flips.any(axis=1))[0]:  # only the chunks that flip, per chunk
                rotations[edges[p] : edges[p + 1], flips[p]] *= -1.0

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
    ``(3, 3)``, or of several ``(n, 4)`` at once (``(n, 3, 3)``); the encoder makes its bases
    with this too."""
    q = np.asarray(q32, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    q = q / np.sqrt(x * x + y * y + z * z + w * w)[..., None]
    if q.ndim == 1:
        return matrix_columns(q)
    # matrix_columns' entries for n quaternions in a few calls, the same operations in the same
    # order (so the same bits): products of pairs, then 1 - 2 (a + b) or 2 (a - b), 2 (a + b)
    p = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    return (_BASIS_ONE + _BASIS_TWO * (p[:, _BASIS_A] + _BASIS_SIGN * p[:, _BASIS_B])).reshape(-1, 3, 3)


_EYE3 = np.eye(3)[None]

# basis_matrix's entries, row by row: m = one + two * (p[a] + sign * p[b]) with p the products of
# the quaternion's components (x, y, z, w = 0..3; p[4 i + j] = q_i q_j): matrix_columns' formulas
_BASIS_A = np.array([5, 1, 2, 1, 0, 6, 2, 6, 0])  # yy xy xz / xy xx yz / xz yz xx
_BASIS_B = np.array([10, 14, 13, 14, 10, 12, 13, 12, 5])  # zz wz wy / wz zz wx / wy wx yy
_BASIS_SIGN = np.array([1.0, -1, 1, 1, 1, -1, -1, 1, 1])
_BASIS_ONE = np.array([1.0, 0, 0, 0, 1, 0, 0, 0, 1])
_BASIS_TWO = np.array([-2.0, 2, 2, 2, -2, 2, 2, 2, -2])


@functools.lru_cache(maxsize=2048)
def _weights(rows: tuple[int, ...], count: int) -> np.ndarray:
    """The integer weights ``(count, m)`` that integrate the first ``count`` second differences
    twice at chunk-relative ``rows`` (6.1; made once for each, as a pose asks for the same few)."""
    j = np.arange(count, dtype=np.float64)[:, None]
    w = np.maximum(np.array(rows, dtype=np.float64) + 1.0 - j, 0.0)
    w[0] = 1.0
    w.setflags(write=False)
    return w


def _exact_in_float(d: np.ndarray, length: int) -> bool:
    """Whether every partial sum of integrating second differences ``d`` twice over ``length``
    frames stays below 2**53, so float64 sums are exact integers (always, on real clips)."""
    if d.dtype == np.int32 and length < 46_000:  # planes of at most 3 bytes: |d| < 2**23, no pass needed
        return True
    top = int(np.abs(d).max()) if d.size else 0
    return top * (1 + length * (length + 1) // 2) < 2**53
