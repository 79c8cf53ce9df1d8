"""A source file kept losslessly: the text model's parts as bytes (chunks, text), and back.

`store` splits a file (formats/lossless_text.py), codes its frames chunk by chunk
(codec/lossless.py) and its head, tail and template gaps as one small zstd frame, then decodes
what it made and compares it with the file: a file is only ever stored in a form that gives it
back byte for byte (on a mismatch it is split again with the slow checks, then kept as text).
`restore` gives the bytes back; `chunk_values` gives one chunk's channel values, the motion.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
import zstandard

from ..codec import lossless as coder
from ..codec.decimal import Columns, values
from ..codec.errors import CorruptDataError
from . import lossless_text as lt

__all__ = ["Stored", "store", "restore", "chunk_values", "CHUNK_FRAMES"]

CHUNK_FRAMES = 256
TEXT_LEVEL = 19  # the text part is small: the best level costs nothing


@dataclass(eq=False)
class Stored:
    """A file as stored: ``text`` (zstd: head, tail, template gaps) and ``chunks`` (coded
    frames, chunk ``i`` holding frames ``firsts[i]`` up to the next first)."""

    kind: str
    frames: int
    columns: Columns | None
    text: bytes
    chunks: list = field(default_factory=list)
    firsts: list = field(default_factory=list)
    size: int = 0  # the source file's length

    def nbytes(self) -> int:
        return len(self.text) + sum(map(len, self.chunks))


def _pack_text(parts: list) -> bytes:
    out = [struct.pack("<I", len(parts))]
    for p in parts:
        out.append(struct.pack("<I", len(p)))
        out.append(p)
    return b"".join(out)


def _unpack_text(data: bytes) -> list:
    if len(data) < 4:
        raise CorruptDataError("lossless text part is shorter than its header")
    (count,) = struct.unpack_from("<I", data)
    pos, parts = 4, []
    for _ in range(count):
        if pos + 4 > len(data):
            raise CorruptDataError("lossless text part is shorter than its count says")
        (n,) = struct.unpack_from("<I", data, pos)
        pos += 4
        if pos + n > len(data):
            raise CorruptDataError("lossless text part is shorter than its lengths say")
        parts.append(data[pos : pos + n])
        pos += n
    if pos != len(data):
        raise CorruptDataError("lossless text part has bytes past its end")
    return parts


def _encode(model: lt.TextModel, chunk_frames: int, level: int) -> Stored:
    text = zstandard.ZstdCompressor(level=TEXT_LEVEL).compress(_pack_text([model.head, model.tail] + list(model.gaps)))
    out = Stored(model.kind, model.frames, model.columns, text)
    if model.columns is None:
        return out
    for first in range(0, model.frames, chunk_frames):
        chunk = lt.chunk_of(model, first, min(model.frames, first + chunk_frames))
        out.chunks.append(coder.encode_chunk(chunk, model.columns, level=level))
        out.firsts.append(first)
    return out


def store(data: bytes, kind: str, chunk_frames: int = CHUNK_FRAMES, level: int = coder.DEFAULT_LEVEL) -> Stored:
    """``data`` (a whole file) as `Stored`, checked: `restore` gives ``data`` back."""
    for verify in (False, True):
        stored = _encode(lt.split(data, kind, verify=verify), chunk_frames, level)
        if restore(stored) == data:
            stored.size = len(data)
            return stored
    stored = _encode(lt.TextModel(kind, head=bytes(data)), chunk_frames, level)
    stored.size = len(data)
    return stored


def _text_parts(stored: Stored):
    try:
        raw = zstandard.ZstdDecompressor().decompress(stored.text, max_output_size=1 << 31)
    except zstandard.ZstdError as e:
        raise CorruptDataError(f"lossless text part: zstd frame does not decode ({e})") from None
    parts = _unpack_text(raw)
    if len(parts) < 2:
        raise CorruptDataError("lossless text part lacks its head or tail")
    return parts[0], parts[1], parts[2:]


def restore(stored: Stored) -> bytes:
    """The file's bytes."""
    head, tail, gaps = _text_parts(stored)
    if stored.columns is None:
        return head + tail
    if len(gaps) != stored.columns.count + 1:
        raise CorruptDataError("lossless text part has the wrong number of gaps")
    model = lt.TextModel(stored.kind, head, tail, stored.columns, gaps)
    body = [lt.render_chunk(coder.decode_chunk(blob, stored.columns), model) for blob in stored.chunks]
    return head + b"".join(body) + tail


def chunk_values(stored: Stored, i: int) -> np.ndarray:
    """``(L, C)`` float64: chunk ``i``'s numbers as ``float()`` of their text gives them."""
    chunk = coder.decode_chunk(stored.chunks[i], stored.columns)
    out = values(chunk.main, chunk.code, chunk.fine, stored.columns)
    if chunk.tok_idx.size:
        flat = out.reshape(-1)
        for k, raw in zip(chunk.tok_idx.tolist(), chunk.tok_raw):
            try:
                flat[k] = float(raw)
            except ValueError:
                flat[k] = np.nan
    return out
