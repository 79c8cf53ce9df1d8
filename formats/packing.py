"""Integer streams to bytes and back (the layout SPEC.md section "Chunk payload" defines).

Layout of one chunk before zstd (all integers little-endian):

    u32 length L, u32 key count K, u32 residual count N, u32 columns C, u32 refs A
    key gaps                planes of (K - 1) x 1: chunk-relative k_i - k_{i-1}
    reference integers      planes of 1 x A
    key-stream values       planes of K x C (below)
    residual values         planes of N x C (absent when N = 0)

"Planes": the values are zigzagged (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...), laid out column by
column (all of column 0 in time order, then column 1, ...), and split into byte planes: one byte
``W`` (1-4, the bytes the largest value needs), then the lowest byte of every value, then the
next byte of every value, up to ``W`` planes. Measured on 35 dev clips (benchmarks/bench_layout.py,
rerun after the bolder lattices): byte planes beat u8-with-escapes by 9 % on Bandai and tie on HDM05;
column order beats frame order by 6-20 %; second differences beat first differences by 8-35 %.
"""

from __future__ import annotations

import struct

import numpy as np

from ..codec.errors import CorruptDataError

__all__ = ["pack_chunk", "unpack_chunk", "zigzag", "unzigzag"]

_HEADER = struct.Struct("<5I")


def zigzag(v: np.ndarray) -> np.ndarray:
    v = v.astype(np.int64)
    return ((v << 1) ^ (v >> 63)).astype(np.uint64)


def unzigzag(u: np.ndarray) -> np.ndarray:
    u = u.astype(np.uint64)
    return ((u >> np.uint64(1)).astype(np.int64)) ^ (-(u & np.uint64(1)).astype(np.int64))


def _planes(values: np.ndarray) -> bytes:
    u = zigzag(np.ascontiguousarray(values.T).reshape(-1))  # column-major
    top = int(u.max()) if u.size else 0
    if top >= 2**32:
        raise ValueError("lattice value out of range")
    width = max(1, (top.bit_length() + 7) // 8)
    u32 = u.astype("<u4")
    planes = [((u32 >> (8 * i)) & 0xFF).astype(np.uint8).tobytes() for i in range(width)]
    return bytes([width]) + b"".join(planes)


def _read_planes(buf: memoryview, pos: int, rows: int, cols: int, take: int | None = None) -> tuple[np.ndarray, int]:
    """The block ``(rows, cols)``, or only its first ``take`` rows (``(take, cols)``)."""
    count = rows * cols
    if pos >= len(buf):
        raise CorruptDataError("chunk payload is shorter than its header says")
    width = buf[pos]
    pos += 1
    if not 1 <= width <= 4:
        raise CorruptDataError(f"chunk payload has an invalid plane width {width}")
    if pos + width * count > len(buf):
        raise CorruptDataError("chunk payload is shorter than its header says")
    kind = np.int32 if width < 4 else np.int64  # holds the value unsigned; int32 halves the traffic
    take = rows if take is None else min(take, rows)

    def plane(at):
        p = np.frombuffer(buf, dtype=np.uint8, count=count, offset=at)
        return (p if take == rows else p.reshape(cols, rows)[:, :take]).astype(kind)

    u = plane(pos)
    pos += count
    for i in range(1, width):
        u |= plane(pos) << (8 * i)
        pos += count
    signed = (u >> 1) ^ -(u & 1)  # zigzag inverse
    return signed.reshape(cols, take).T, pos  # a view: the block is column-major


def pack_chunk(length: int, keys: np.ndarray, refs: np.ndarray, key_stream: np.ndarray, resid: np.ndarray) -> bytes:
    cols = key_stream.shape[1]
    parts = [
        _HEADER.pack(length, keys.size, resid.shape[0], cols, refs.size),
        _planes(np.diff(keys).reshape(-1, 1)),
        _planes(np.asarray(refs).reshape(1, -1)),
        _planes(key_stream),
        _planes(resid) if resid.shape[0] else b"",  # present whenever N > 0, even with no columns
    ]
    return b"".join(parts)


def unpack_chunk(data: bytes, key_rows: int | None = None):
    """(length, keys, refs (flat), key stream (K, C), residuals (N, C)); CorruptDataError on any
    inconsistency. The streams are int32 when their values fit in 24 bits (always, on real
    clips), else int64. ``key_rows``: when every frame is a key, decode only the key stream's
    first ``key_rows`` rows (the frames up to a pose need nothing after them)."""
    buf = memoryview(data)
    if len(buf) < _HEADER.size:
        raise CorruptDataError("chunk payload shorter than its header")
    length, nkeys, nres, cols, nref = _HEADER.unpack_from(buf, 0)
    if nkeys < 1 or nkeys > length or nres > length - nkeys or (nres not in (0, length - nkeys)):
        raise CorruptDataError("chunk header counts are inconsistent")
    pos = _HEADER.size
    every = nkeys == length and 1 < nkeys and pos < len(buf) and buf[pos] == 1
    if every and buf[pos + 1 : pos + nkeys] == b"\x02" * (nkeys - 1):  # every frame a key: gaps all zigzag(1)
        keys, pos = np.arange(length, dtype=np.int64), pos + nkeys
    else:
        gaps, pos = _read_planes(buf, pos, nkeys - 1, 1)
        keys = np.zeros(nkeys, dtype=np.int64)
        np.cumsum(gaps[:, 0], out=keys[1:])
        if (gaps <= 0).any() or keys[-1] != length - 1:
            raise CorruptDataError("chunk keyframes are not increasing from its first to its last frame")
    refs, pos = _read_planes(buf, pos, 1, nref)
    refs = refs.reshape(-1)
    ks, pos = _read_planes(buf, pos, nkeys, cols, key_rows if nkeys == length else None)
    rs, pos = _read_planes(buf, pos, nres, cols) if nres else (np.zeros((0, cols), dtype=np.int64), pos)
    if pos != len(buf):
        raise CorruptDataError("chunk payload has bytes past its end")
    return length, keys, refs, ks, rs
