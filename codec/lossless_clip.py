"""A lossless clip (SPEC.md section 11): its metadata frame, and its decoder to motion.

The metadata frame of a lossless clip is ``u32 n``, ``n`` bytes of JSON with ``"kind":
"lossless"``, a 12-byte record per column (its number style and channel), then the source
file's text part: its head, its tail and the template gaps, back to back (their lengths in
``text_lengths``). Its chunks are `codec.lossless` chunks. The clip
decodes to the channel values the source file wrote, and those to motion with the readers' own
math (`codec.channels`), so a lossless clip's motion is what reading the source file gives.
With the archive's zstd dictionary, a lossless clip's metadata frame and its chunks' zstd
frames are compressed with it, like every clip's frames.
"""

from __future__ import annotations

import json

import numpy as np

from . import quat
from .channels import amc_motion, bvh_motion
from .clip import nominal_rate
from .decimal import FIXED, GENERAL, Columns, values
from .decoder import ClipDecoder, resolve_skeleton
from .encoder import EncodedClip
from .errors import CorruptDataError, FormatError
from .layout import compress, decompress, parse_json
from .lossless import Chunk, decode_chunk
from .skeleton import Skeleton
from .units import Unit

__all__ = ["KIND", "TEXT_KINDS", "pack_meta", "unpack_meta", "LosslessClip", "LosslessDecoder"]

KIND = "lossless"  # the metadata's "kind" (stored: never renamed)
TEXT_KINDS = ("bvh", "amc")
REQUIRED = ("kind", "frame_count", "frame_time", "unit", "skeleton", "chunk_starts", "text", "columns", "motion",
            "text_lengths")


_COLUMN = np.dtype([("style", "u1"), ("digits", "u1"), ("least", "u1"), ("lead", "u1"), ("expw", "u1"), ("upper", "u1"),
                    ("scale", "<i2"), ("value", "<i4")])  # 12 bytes a column


def pack_meta(meta: dict, columns: Columns, value_columns: np.ndarray, text: list) -> bytes:
    """The metadata frame's content: ``u32 n``, JSON, a 12-byte record per column (its style,
    and its channel value column as the difference from the previous column's), the text parts
    (head, tail, gaps)."""
    meta = dict(meta, columns=columns.count, text_lengths=[len(t) for t in text])
    body = json.dumps(meta, separators=(",", ":")).encode("utf-8")
    rec = np.zeros(columns.count, _COLUMN)
    for k in ("style", "digits", "least", "lead", "expw", "upper", "scale"):
        rec[k] = getattr(columns, k)
    vc = np.asarray(value_columns, dtype=np.int64)
    rec["value"] = np.diff(vc, prepend=np.int64(-1))
    return len(body).to_bytes(4, "little") + body + rec.tobytes() + b"".join(text)


def unpack_meta(data: bytes, what: str) -> tuple[dict, Columns, np.ndarray, list]:
    """``(JSON fields, columns, value columns, text parts)`` of a metadata frame's content
    (fields not yet checked)."""
    try:
        n = int.from_bytes(data[:4], "little")
        if 4 + n > len(data):
            raise ValueError("its JSON runs past the frame")
        meta = parse_json(data[4 : 4 + n], what)
        count = int(meta["columns"])
        lengths = [int(x) for x in meta["text_lengths"]]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise FormatError(f"{what}: malformed metadata ({e})") from None
    pos = 4 + n
    if count < 1 or any(x < 0 for x in lengths) or pos + count * _COLUMN.itemsize + sum(lengths) != len(data):
        raise FormatError(f"{what}: malformed metadata (its columns and text_lengths do not add up to the bytes after the JSON)")
    rec = np.frombuffer(data, _COLUMN, count=count, offset=pos)
    pos += count * _COLUMN.itemsize
    columns = Columns.of(**{k: rec[k].astype(np.int64) for k in ("style", "digits", "least", "lead", "expw", "upper", "scale")})
    value_columns = np.cumsum(rec["value"].astype(np.int64)) - 1
    parts = []
    for x in lengths:
        parts.append(data[pos : pos + x])
        pos += x
    return meta, columns, value_columns, parts


class LosslessClip(EncodedClip):
    """An encoded lossless clip: `EncodedClip` plus where `restore` writes its source file
    (``path``, relative), the text parts its metadata frame carries and the source's sha256."""

    lossless = True

    def __init__(self, name, frames, first_frames, config, meta, raw_bytes, path: str, text: list, sha256: str,
                 columns: Columns, value_columns: np.ndarray):
        super().__init__(name, frames, first_frames, config, meta, raw_bytes)
        self.path = path
        self.text = text
        self.sha256 = sha256  # of the source file, hex
        self.columns = columns
        self.value_columns = value_columns

    def meta_frame(self, meta: dict, level: int) -> bytes:
        return compress(pack_meta(meta, self.columns, self.value_columns, self.text), level)


class LosslessDecoder(ClipDecoder):
    """A lossless clip's decoder: the `ClipDecoder` interface (chunks, ranges, poses), plus the
    source's text: ``text_parts`` (head, tail, template gaps), ``columns`` (the number styles)
    and `chunk_content` (a chunk's integers and exceptions, from which formats/lossless.py
    renders its text)."""

    def __init__(self, meta_frame: bytes, skeletons=None, dctx=None, what: str = "clip"):
        self.what = what
        self._dctx = dctx
        meta, self.columns, self.value_columns, parts = unpack_meta(decompress(meta_frame, f"{what} metadata", dctx), what)
        resolve_skeleton(meta, what, skeletons)
        missing = [k for k in REQUIRED if k not in meta]
        if missing or meta.get("kind") != KIND:
            raise FormatError(f"{what}: lossless metadata lacks {', '.join(missing) or 'kind lossless'}")
        try:
            self.skeleton = Skeleton.from_dict(meta["skeleton"])
            self.frame_count = int(meta["frame_count"])
            self.starts = np.asarray(meta["chunk_starts"], dtype=np.int64)
            motion = meta["motion"]
            self.channels = motion["channels"]
            if self.channels == "amc":
                acclaim = meta["skeleton"]["acclaim"]
                self.dofs = [tuple(str(d) for d in dof) for dof in acclaim["dofs"]]
                self.axes = np.asarray(acclaim["axes"], dtype=np.float64).reshape(-1, 4)
                self.degrees = bool(motion["degrees"])
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(f"{what}: malformed metadata ({e})") from None
        self._check(meta, parts)
        self.meta = meta
        self.text_parts = parts
        try:
            self.frame_time = float(meta["frame_time"])
            self.unit = Unit(str(meta["unit"]["name"]), float(meta["unit"]["metres"]))
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(f"{what}: malformed metadata (frame_time or unit: {e})") from None
        if not (self.frame_time > 0 and np.isfinite(1.0 / self.frame_time)):
            raise FormatError(f"{what}: malformed metadata (frame_time must be a positive number of seconds)")
        self.rate = nominal_rate(self.frame_time)
        self.chunk_count = int(self.starts.size)
        self._starts = self.starts.tolist()

    def _check(self, meta, parts):
        what, cols = self.what, self.columns
        C = cols.count
        shapes = {getattr(cols, k).shape for k in Columns.FIELDS}
        if shapes != {(C,)} or C < 1 or not np.isin(cols.style, (FIXED, 1, GENERAL)).all():
            raise FormatError(f"{what}: lossless columns are malformed")
        if (cols.digits < 0).any() or (cols.digits > 17).any() or (cols.least < 0).any() or (cols.least > cols.digits).any():
            raise FormatError(f"{what}: lossless columns have digits out of range")
        if (np.abs(cols.scale) > 400).any() or (cols.expw < 0).any() or (cols.expw > 4).any():
            raise FormatError(f"{what}: lossless columns have a scale or exponent width out of range")
        if ((cols.style == GENERAL) & (cols.digits < 1)).any():
            raise FormatError(f"{what}: a GENERAL lossless column needs at least 1 significant digit")
        if len(parts) != C + 3:
            raise FormatError(f"{what}: lossless text part needs head, tail and {C + 1} gaps, has {len(parts)} parts")
        if self.channels == "bvh":
            width = self.skeleton.channel_count
        elif self.channels == "amc":
            if len(self.dofs) != self.skeleton.joint_count or self.axes.shape != (self.skeleton.joint_count, 4):
                raise FormatError(f"{what}: AMC dofs and axes do not match the skeleton")
            width = sum(len(d) for d in self.dofs)
        else:
            raise FormatError(f"{what}: unknown motion channels {self.channels!r}")
        vc = self.value_columns
        used = vc[vc >= 0]
        if vc.shape != (C,) or (vc < -1).any() or (vc >= width).any() or np.unique(used).size != used.size or used.size != width:
            raise FormatError(f"{what}: value_columns must give each of the {width} channel values exactly one column")
        st = self.starts
        if st.ndim != 1 or st.size < 1 or st[0] != 0 or (np.diff(st) <= 0).any() or st[-1] >= self.frame_count:
            raise FormatError(f"{what}: chunk_starts must start at 0 and increase below frame_count")
        self.width = width

    def _length(self, c: int) -> int:
        return (self._starts[c + 1] if c + 1 < len(self._starts) else self.frame_count) - self._starts[c]

    def chunk_content(self, c: int, frame: bytes) -> Chunk:
        """Chunk c's integers and exceptions, checked against the metadata."""
        what = f"{self.what}, chunk {c}"
        out = decode_chunk(frame, self.columns, what, self._dctx)
        if out.main.shape[0] != self._length(c):
            raise CorruptDataError(f"{what}: {out.main.shape[0]} frames, its metadata says {self._length(c)}")
        return out

    def values(self, c: int, frame: bytes) -> np.ndarray:
        """``(L, W)`` float64: chunk c's channel values in the readers' layout, each the
        ``float()`` of its text."""
        ch = self.chunk_content(c, frame)
        text_values = values(ch.main, ch.code, ch.fine, self.columns)
        if ch.tok_idx.size:
            flat = text_values.reshape(-1)
            for k, raw in zip(ch.tok_idx.tolist(), ch.tok_raw):
                try:
                    flat[k] = float(raw)
                except ValueError:
                    flat[k] = np.nan
        out = np.empty((text_values.shape[0], self.width))
        keep = self.value_columns >= 0
        out[:, self.value_columns[keep]] = text_values[:, keep]
        return out

    def keyframes(self, chunks) -> np.ndarray:
        """Every frame: a lossless clip stores each frame's numbers exactly (no keys, no
        interpolation), so each frame is its own key."""
        return np.arange(self.frame_count, dtype=np.int64)

    def chunk(self, c: int, frame: bytes, out=None):
        """Local rotations ``(L, J, 4)`` (sign-continuous) and translations ``(L, J, 3)`` of chunk c."""
        v = self.values(c, frame)
        if self.channels == "bvh":
            rot, tr, _ = bvh_motion(self.skeleton, v)
        else:
            rot, tr = amc_motion(self.skeleton, self.dofs, self.axes, v, self.degrees)
        rot = quat.continuous(rot, axis=0)
        if out is None:
            return rot, tr
        out[0][...] = rot
        out[1][...] = tr
        return out

    def rows(self, c: int, frame: bytes, rows):
        r, t = self.chunk(c, frame)
        rows = list(rows)
        return r[rows], t[rows]
