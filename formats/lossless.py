"""Source files kept losslessly: encode a BVH or AMC file into a lossless clip (it decodes as
motion, and its bytes come back exactly), or any file into a text file; and restore them.

`encode_source` splits a file (formats/lossless_text.py), codes its frames chunk by chunk
(codec/lossless.py), reads its skeleton with the readers (the hierarchy and the first frame
only: the values come from the text model), and checks before it returns: the chunks restore
the file byte for byte, and the first frame decodes to the motion the reader gives. A file that
is not one well-formed clip (the reader rejects it, odd lines between frames) is kept as a text
file: restored exactly, not decoded as motion.

`store` / `restore` do the same for bytes without a container (benchmarks, tests).
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from ..codec import lossless as coder
from ..codec.channels import amc_columns, amc_motion, bvh_motion
from ..codec.decimal import Columns, values
from ..codec.encoder import WRITER
from ..codec.errors import CorruptDataError, InvalidParameterError, MocodecError
from ..codec.layout import compress, decompress
from ..codec.lossless_clip import KIND, LosslessClip
from . import lossless_text as lt

__all__ = ["TextFile", "encode_source", "render_clip", "check_relative", "relative_names", "Stored", "store", "restore",
           "CHUNK_FRAMES", "LOSSLESS_VERSION"]

CHUNK_FRAMES = 256
TEXT_LEVEL = 19  # the text part is small: the best level costs nothing
LOSSLESS_VERSION = 2  # the format version that brought lossless clips and text files (SPEC 11)


@dataclass
class TextFile:
    """A source file kept as bytes: ``path`` where restore writes it; ``note`` why it is not a
    lossless clip (None for a file that is text by nature, an ASF)."""

    path: str
    data: bytes
    note: str | None = None


# --------------------------------------------------------------------------- without a container


@dataclass(eq=False)
class Stored:
    """A file as stored: ``text`` (zstd: head, tail, template gaps) and ``chunks`` (coded
    frames, chunk ``i`` holding frames ``firsts[i]`` up to the next first)."""

    kind: str
    frames: int
    columns: Columns | None
    text: bytes
    parts: list = field(default_factory=list)
    chunks: list = field(default_factory=list)
    firsts: list = field(default_factory=list)
    size: int = 0  # the source file's length
    model: lt.TextModel | None = None  # the model it was made from (not stored)

    def nbytes(self) -> int:
        return len(self.text) + sum(map(len, self.chunks))


def _pack_text(parts: list) -> bytes:
    lengths = np.array([len(p) for p in parts], dtype="<u4")
    return struct.pack("<I", len(parts)) + lengths.tobytes() + b"".join(parts)


def _unpack_text(data: bytes) -> list:
    if len(data) < 4:
        raise CorruptDataError("lossless text part is shorter than its header")
    (count,) = struct.unpack_from("<I", data)
    if 4 + 4 * count > len(data):
        raise CorruptDataError("lossless text part is shorter than its count says")
    lengths = np.frombuffer(data, dtype="<u4", count=count, offset=4).astype(np.int64)
    ends = 4 + 4 * count + np.cumsum(lengths)
    if count and ends[-1] != len(data):
        raise CorruptDataError("lossless text part's lengths do not add up")
    starts = ends - lengths
    return [data[a:b] for a, b in zip(starts.tolist(), ends.tolist())]


def _encode(model: lt.TextModel, chunk_frames: int, level: int) -> Stored:
    parts = [model.head, model.tail] + list(model.gaps)
    out = Stored(model.kind, model.frames, model.columns, compress(_pack_text(parts), TEXT_LEVEL), parts)
    if model.columns is None:
        return out
    firsts = chunk_firsts(model.frames, chunk_frames)
    for first, stop in zip(firsts, firsts[1:] + [model.frames]):
        out.chunks.append(coder.encode_chunk(lt.chunk_of(model, first, stop), model.columns, level=level))
        out.firsts.append(first)
    return out


def chunk_firsts(frames: int, chunk_frames: int) -> list:
    """First frame of each chunk: every ``chunk_frames``, a last chunk under a quarter of that
    joining the one before (a chunk's fixed cost is a few hundred bytes)."""
    firsts = list(range(0, frames, chunk_frames))
    if len(firsts) > 1 and frames - firsts[-1] < chunk_frames // 4:
        firsts.pop()
    return firsts


def _restores(stored: Stored, data: bytes) -> bool:
    return restore(stored) == data


def store(data: bytes, kind: str, chunk_frames: int = CHUNK_FRAMES, level: int = coder.DEFAULT_LEVEL) -> Stored:
    """``data`` (a whole file) as `Stored`, checked: `restore` gives ``data`` back. On a
    mismatch (never seen) the file is split again with the renderer's per-number check, and
    failing that kept whole as text."""
    for verify in (False, True):
        model = lt.split(data, kind, verify=verify)
        stored = _encode(model, chunk_frames, level)
        if _restores(stored, data):
            stored.size = len(data)
            stored.model = model
            return stored
    stored = _encode(lt.TextModel(kind, head=bytes(data)), chunk_frames, level)
    stored.size = len(data)
    return stored


def restore(stored: Stored) -> bytes:
    """The file's bytes."""
    parts = _unpack_text(decompress(stored.text, "lossless text part"))
    if len(parts) < 2:
        raise CorruptDataError("lossless text part lacks its head or tail")
    head, tail, gaps = parts[0], parts[1], parts[2:]
    if stored.columns is None:
        return head + tail
    if len(gaps) != stored.columns.count + 1:
        raise CorruptDataError("lossless text part has the wrong number of gaps")
    model = lt.TextModel(stored.kind, head, tail, stored.columns, gaps)
    body = [lt.render_chunk(coder.decode_chunk(blob, stored.columns), model) for blob in stored.chunks]
    return head + b"".join(body) + tail


# --------------------------------------------------------------------------- clips


def render_clip(decoder, frame_of) -> bytes:
    """A lossless clip's source file: ``decoder`` a `LosslessDecoder`, ``frame_of(c)`` chunk
    c's stored bytes."""
    head, tail, *gaps = decoder.text_parts
    model = lt.TextModel(decoder.meta["text"], head, tail, decoder.columns, gaps)
    body = [lt.render_chunk(decoder.chunk_content(c, frame_of(c)), model) for c in range(decoder.chunk_count)]
    return head + b"".join(body) + tail


_FRAMES_LINE = re.compile(rb"^([ \t]*Frames:[ \t]*)[0-9]+", re.M | re.I)
_DIRECTIVE = re.compile(rb"^[ \t]*:([A-Za-z]+)", re.M)
_FRAME_NUMBER = re.compile(rb"^[ \t]*[0-9]+[ \t\r]*$", re.M)


def _first_frame_view(data: bytes, head: bytes, kind: str) -> bytes:
    """The file cut after its first frame (a BVH's ``Frames:`` set to 1): what the reader reads
    to give the skeleton, the units and the first frame's motion, without parsing every frame."""
    at = len(head)
    if kind == "bvh":
        end = data.find(b"\n", at)
        return _FRAMES_LINE.sub(rb"\g<1>1", head, count=1) + (data[at:] if end < 0 else data[at : end + 1])
    nxt = _FRAME_NUMBER.search(data, data.find(b"\n", at) + 1)
    return data[: len(data) if nxt is None else nxt.start()]


@functools.lru_cache(maxsize=32)
def _asf(path: str, mtime_ns: int, size: int):
    """An ASF read once for all the AMCs that share it (the key changes when the file does)."""
    from .acclaim import read_asf

    return read_asf(path)


def _reader_view(path: Path, view: bytes, kind: str, asf, fps, units):
    """The reader's clip of ``view`` (written to a temporary file: the readers read files)."""
    from .acclaim import read_amc
    from .bvh import read_bvh

    with tempfile.TemporaryDirectory(prefix="mocodec-lossless-") as d:
        tmp = Path(d) / path.name
        tmp.write_bytes(view)
        if kind == "bvh":
            return read_bvh(tmp, units=units), None
        st = os.stat(asf)
        skel = _asf(os.path.realpath(asf), st.st_mtime_ns, st.st_size)
        return read_amc(tmp, asf=skel, fps=fps), skel


def _amc_value_columns(gaps: list, skel) -> np.ndarray | None:
    """For each text column of an AMC frame, the reader's value column (-1: the frame
    number), from the bone names in the template gaps; None if they do not cover every value."""
    start = amc_columns(skel.dofs)
    index = {n: j for j, n in enumerate(skel.skeleton.names)}
    out, bone, k = [], None, 0
    for c in range(len(gaps) - 1):
        words = [w for w in gaps[c].split() if not re.fullmatch(rb"[-+.0-9eE]+", w)]
        if words:
            bone, k = words[-1].decode("latin-1"), 0
        if bone is None:
            out.append(-1)
            continue
        j = index.get(bone)
        if j is None or j not in start or k >= start[j][1]:
            return None
        out.append(start[j][0] + k)
        k += 1
    vc = np.array(out, dtype=np.int64)
    used = vc[vc >= 0]
    width = sum(n for _, n in start.values())
    return vc if np.unique(used).size == used.size == width else None


def _clean(parts: list, kind: str) -> str | None:
    """Why lines between frames or after the last one keep a file from being a clip (the
    reader would reject them, or read them differently), or None."""
    for raw in parts:
        for line in raw.splitlines():
            s = line.strip()
            if not s:
                continue
            if kind == "amc" and s[:1] == b"#":
                continue
            return f"a line between or after the frames is not a frame: {s[:40]!r}"
    return None


def encode_source(path, stored_path: str, *, asf=None, fps: float | None = None, units: str | None = None,
                  chunk_frames: int = CHUNK_FRAMES, level: int = coder.DEFAULT_LEVEL):
    """A BVH or AMC file as a `LosslessClip`, or any file as a `TextFile` (with a ``note``
    when a BVH or AMC file cannot be a clip). ``stored_path``: where restore writes it."""
    p = Path(path)
    data = p.read_bytes()
    kind = lt.kind_of(p.name)
    if kind == "text":
        return TextFile(stored_path, data)
    stored = store(data, kind, chunk_frames, level)
    if stored.columns is None:
        return TextFile(stored_path, data, "no frames found: kept as text")
    try:
        return _lossless_clip(p, data, stored, kind, stored_path, asf, fps, units, chunk_frames, level)
    except MocodecError as e:
        return TextFile(stored_path, data, f"kept as text: {e}")


def _lossless_clip(p, data, stored, kind, stored_path, asf, fps, units, chunk_frames, level):
    from .acclaim import find_asf

    fps = 120.0 if fps is None else fps
    if kind == "amc" and asf is None:
        asf = find_asf(p)
    model = stored.model
    why = _clean(model.gap_raw + [model.tail], kind)
    if why:
        raise InvalidParameterError(why)
    for raw in model.tok_raw:
        try:
            ok = np.isfinite(float(raw))
        except ValueError:
            ok = False
        if not ok:
            raise InvalidParameterError(f"{raw[:40]!r} is not a finite number")
    clip, skel = _reader_view(p, _first_frame_view(data, model.head, kind), kind, asf, fps, units)
    if kind == "bvh":
        claimed = _FRAMES_LINE.search(stored.parts[0])
        if claimed is None or int(claimed.group(0).split(b":")[1]) != stored.frames:
            raise InvalidParameterError("its Frames: count is not the number of frames it holds")
        if stored.columns.count != clip.skeleton.channel_count:
            raise InvalidParameterError("its frames do not hold one value per channel")
        value_columns = np.arange(stored.columns.count)
        motion = {"channels": "bvh"}
        skeleton = clip.skeleton.to_dict()
    else:
        value_columns = _amc_value_columns(stored.parts[2:], skel)
        if value_columns is None:
            raise InvalidParameterError("its bone lines do not match the skeleton's degrees of freedom")
        degrees = skel.degrees
        for m in _DIRECTIVE.finditer(stored.parts[0]):
            word = m.group(1).upper()
            degrees = False if word == b"RADIANS" else True if word == b"DEGREES" else degrees
        motion = {"channels": "amc", "degrees": degrees}
        # the ASF's dofs and axes live in the skeleton, which the clips of one ASF share
        skeleton = dict(clip.skeleton.to_dict(), acclaim={"dofs": [list(d) for d in skel.dofs], "axes": skel.axes.tolist()})
    meta = {
        "kind": KIND,
        "name": clip.name,
        "frame_count": stored.frames,
        "frame_time": clip.frame_time,
        "unit": {"name": clip.unit.name, "metres": clip.unit.metres, "guessed": clip.unit_guessed},
        "skeleton": skeleton,
        "chunk_starts": list(stored.firsts),
        "text": kind,
        "motion": motion,
        "source": {"file": p.name, "bytes": len(data)},
    }
    config = {"settings": {"lossless": True, "chunk_frames": chunk_frames, "zstd_level": level}, "writer": WRITER,
              "format_version": LOSSLESS_VERSION}
    enc = LosslessClip(clip.name, [None] + stored.chunks, [0] + list(stored.firsts), config, meta,
                       raw_bytes=stored.frames * clip.joint_count * 28, path=stored_path, text=list(stored.parts),
                       sha256=hashlib.sha256(data).hexdigest(), columns=stored.columns, value_columns=value_columns)
    enc.frames[0] = enc.meta_frame(meta, level)
    _check_first_frame(enc, model, clip)
    return enc


def _check_first_frame(enc: LosslessClip, model: lt.TextModel, clip) -> None:
    """The clip's first frame must decode to the reader's: the columns map onto the channels.
    (The chunks give back the model's integers: `store` restored the file from them.)"""
    from ..codec.lossless_clip import LosslessDecoder

    dec = LosslessDecoder(enc.frames[0], what=f"{enc.path} (encoder check)")
    v = np.empty((1, dec.width))
    first = values(model.main[:1], model.code[:1], model.fine[:1], dec.columns)
    flat = first.reshape(-1)
    for k, raw in zip(model.tok_idx[model.tok_idx < dec.columns.count].tolist(), model.tok_raw):
        flat[k] = float(raw)
    keep = dec.value_columns >= 0
    v[:, dec.value_columns[keep]] = first[:, keep]
    if dec.channels == "bvh":
        rot, tr, _ = bvh_motion(dec.skeleton, v)
    else:
        rot, tr = amc_motion(dec.skeleton, dec.dofs, dec.axes, v, dec.degrees)
    same = np.abs(np.abs(np.einsum("jk,jk->j", rot[0], clip.rotations[0])) - 1.0).max() <= 1e-12
    if not same or not np.array_equal(tr[0], clip.translations[0]):
        raise InvalidParameterError("its first frame does not decode to the motion the reader gives")


# --------------------------------------------------------------------------- names


_SAFE_PART = re.compile(r"[^\x00-\x1f/\\:*?\"<>|]+")
_RESERVED = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}


def check_relative(name: str) -> PurePosixPath:
    """``name`` (read from an archive) as a safe relative path, or CorruptDataError: no
    absolute path, no ``..`` or ``.``, no drive, no control or reserved characters."""
    if not isinstance(name, str) or not name or len(name) > 4096:
        raise CorruptDataError(f"stored file name {name!r:.80} is not a usable relative path")
    parts = name.split("/")
    for part in parts:
        if part in ("", ".", "..") or not _SAFE_PART.fullmatch(part) or part.rstrip(" .") != part \
                or part.split(".")[0].lower() in _RESERVED:
            raise CorruptDataError(f"stored file name {name!r:.80} is not a safe relative path (part {part!r:.40})")
    return PurePosixPath(*parts)


def relative_names(paths: list) -> list[str]:
    """Names to store ``paths`` under: relative to their common folder, '/'-separated."""
    resolved = [Path(os.path.abspath(p)) for p in paths]
    if not resolved:
        return []
    root = Path(os.path.commonpath([str(r.parent) for r in resolved]))
    return [r.relative_to(root).as_posix() for r in resolved]
