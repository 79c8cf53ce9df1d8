"""A lossless clip's chunk: its integer columns and exceptions to bytes and back.

A chunk is ``L`` frames of ``C`` columns in the integer form of `codec.decimal` (``main``,
``code``, ``fine``), plus the exceptions of the text model (numbers and gaps kept verbatim, by
index within the chunk). It decodes on its own: random access by chunk.

Each column's ``main`` is predicted along time by differences of order 0 to 3 (chosen per column
and chunk: second differences suit most channels, first or third some); a column whose values
jump by a full turn (Euler angles wrapping at +-180 degrees: ``360 * 10^scale``) is unwrapped
first and wrapped back into ``[lo, lo + turn)`` after decoding. Residuals are zigzagged and laid
out column by column in byte planes (the lossy codec's layout: lowest bytes of every value, then
the next bytes), which zstd compresses well. ``fine`` digits, grouped by their count, and
``code`` bytes follow; their positions are implied by ``main``, so neither stores an index.

Layout before zstd (little-endian), the whole chunk one zstd frame:

    u32 L, u32 C
    C bytes    per column: order (bits 0-1), unwrapped (bit 2)
    i64 lo     per unwrapped column
    planes     the first ``order`` residuals of every column (column-major)
    planes     the other residuals of every column (column-major)
    bytes      code of every value whose main is 0, in column-major order
    per n in 1..18 with values: the fine values of n digits (column-major), in planes of the
               width 10^n needs (no width byte)
    exceptions numbers: u32 count, planes of index gaps, planes of lengths, the bytes
    exceptions gaps: the same

"Planes": a width byte ``W`` (0 when empty, else 1..8), then ``W`` planes of the zigzagged values.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from .decimal import GENERAL, Columns, fine_digits
from .errors import CorruptDataError
from .layout import compress, decompress

__all__ = ["Chunk", "encode_chunk", "decode_chunk", "split_blob", "join_blob", "TURN_DEGREES", "DEFAULT_LEVEL"]

TURN_DEGREES = 360
DEFAULT_LEVEL = 9  # within 2 % of zstd -19 on these streams at ten times the speed
_HEAD = struct.Struct("<2I")
_ORDERS = 4
_FINE_WIDTH = np.array([0, 1, 1, 2, 2, 3, 3, 3, 4, 4, 5, 5, 5, 6, 6, 7, 7, 8, 8])  # bytes for 10^n - 1


@dataclass(eq=False)
class Chunk:
    """One chunk's content: ``(L, C)`` int64 arrays and its exceptions (indices within it)."""

    main: np.ndarray
    code: np.ndarray
    fine: np.ndarray
    tok_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tok_raw: list = field(default_factory=list)
    gap_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gap_raw: list = field(default_factory=list)


# --------------------------------------------------------------------------- byte planes


def _zigzag(v: np.ndarray) -> np.ndarray:
    v = v.astype(np.int64)
    return ((v << 1) ^ (v >> 63)).view(np.uint64)


def _unzigzag(u: np.ndarray) -> np.ndarray:
    u = u.astype(np.uint64)
    return (u >> np.uint64(1)).view(np.int64) ^ -(u & np.uint64(1)).view(np.int64)


def _planes(u: np.ndarray, width: int | None = None) -> bytes:
    """Unsigned values as byte planes; with ``width`` None a width byte leads."""
    u = np.ascontiguousarray(u, dtype=np.uint64)
    lead = width is None
    if lead:
        top = int(u.max()) if u.size else 0
        width = 0 if not u.size else max(1, (top.bit_length() + 7) // 8)
    planes = u.view(np.uint8).reshape(-1, 8)[:, :width].T.tobytes() if u.size else b""
    return (bytes([width]) + planes) if lead else planes


class _Reader:
    def __init__(self, data: bytes):
        self.buf = memoryview(data)
        self.pos = 0

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.buf):
            raise CorruptDataError("lossless chunk is shorter than its content says")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def planes(self, count: int, width: int | None = None) -> np.ndarray:
        if width is None:
            width = self.take(1)[0]
            if width > 8 or (width == 0) != (count == 0):
                raise CorruptDataError(f"lossless chunk has an invalid plane width {width}")
        raw = np.frombuffer(self.take(width * count), dtype=np.uint8).reshape(width, count)
        wide = np.zeros((count, 8), np.uint8)
        wide[:, :width] = raw.T
        return wide.view("<u8").reshape(-1)


# --------------------------------------------------------------------------- prediction


def _differences(x: np.ndarray, order: int) -> np.ndarray:
    """Differences of ``order`` along time that keep the first rows small: row 0 is the value,
    row 1 its first difference, row 2 the second, ... (FLAC's warm-up)."""
    r = x.copy()
    for j in range(order):
        if r.shape[0] > j + 1:
            r[j + 1 :] = r[j + 1 :] - r[j:-1]
    return r


def _integrate(r: np.ndarray, order: int) -> np.ndarray:
    r = r.copy()
    for j in reversed(range(order)):
        if r.shape[0] > j + 1:
            r[j:] = np.cumsum(r[j:], axis=0)
    return r


def _turn(cols: Columns) -> np.ndarray:
    """One full turn in each column's integer units (0 where it does not fit an int64)."""
    scale = cols.scale
    ok = (scale >= 0) & (scale <= 15)
    return np.where(ok, TURN_DEGREES * 10 ** np.clip(scale, 0, 15), 0).astype(np.int64)


def _unwrap(x: np.ndarray, turn: np.ndarray):
    """Columns that jump by more than half a turn, unwrapped: ``(values, mask, lo)``."""
    L = x.shape[0]
    mask = np.zeros(x.shape[1], bool)
    lo = x.min(axis=0) if L else np.zeros(x.shape[1], np.int64)
    if L < 2:
        return x, mask, lo
    step = np.diff(x, axis=0)
    half = turn // 2
    jumps = (turn > 0) & (np.abs(step) > half).any(axis=0) & (x.max(axis=0) - lo < turn)
    if not jumps.any():
        return x, mask, lo
    cs = np.flatnonzero(jumps)
    t = turn[cs]
    k = np.cumsum(-np.round(step[:, cs] / t).astype(np.int64), axis=0)
    u = x[:, cs].copy()
    u[1:] += k * t
    out = x.copy()
    out[:, cs] = u
    mask[cs] = True
    return out, mask, lo


def _choose_orders(x: np.ndarray) -> np.ndarray:
    """The difference order (0-3) with the smallest sum of residual magnitudes, per column."""
    L = x.shape[0]
    cost = np.empty((_ORDERS, x.shape[1]))
    r = x.astype(np.float64)
    for k in range(_ORDERS):
        cost[k] = np.abs(r[k:]).sum(axis=0) if L > k else np.inf
        r = np.diff(r, axis=0) if r.shape[0] > 1 else r[:0]
    cost[0] *= 1.5  # raw values: their every row is as large as a chunk's first; rarely best
    return cost.argmin(axis=0) if L else np.zeros(x.shape[1], np.int64)


_REF_BITS = 6  # a reference's coefficient is p / 64
_REF_FROM = 3  # rows before this (a chunk's first values, warm-up differences) are never predicted


def _references(resid: np.ndarray, moving: np.ndarray):
    """Per column, an earlier column whose residuals predict its own (same frame), and the
    coefficient: ``(ref, p)``, ``ref`` -1 for none. Channels of one joint near gimbal lock, and
    joints that move together, share much of their frame-to-frame noise (HDM05: 8 % smaller)."""
    L, C = resid.shape
    ref = np.full(C, -1, np.int64)
    p = np.zeros(C, np.int64)
    if L < 16 or C < 2:
        return ref, p
    r = resid[_REF_FROM:]
    small = (np.abs(r).max(axis=0) < 1 << 40) & moving
    R = np.where(small[None, :], r, 0).astype(np.float64)
    G = R.T @ R
    d = np.diag(G).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        M = G * G / np.outer(d, d)
    M = np.where(np.isfinite(M), M, -1.0)
    M[np.tril_indices(C)] = -1.0  # a column refers only to an earlier one
    best = M.argmax(axis=0)
    cols = np.arange(C)
    rho = M[best, cols]
    with np.errstate(divide="ignore", invalid="ignore"):
        coef = np.where(d[best] > 0, G[best, cols] / d[best], 0.0)
    q = np.clip(np.round(coef * (1 << _REF_BITS)), -(1 << 13), 1 << 13).astype(np.int64)
    pred = (q[None, :] * r[:, best] + (1 << (_REF_BITS - 1))) >> _REF_BITS
    gain = np.abs(r - pred).sum(axis=0) < 0.9 * np.abs(r).sum(axis=0)
    ok = (rho >= 0.2) & (q != 0) & gain & small & small[best] & (cols > 0)
    ref[ok] = best[ok]
    p[ok] = q[ok]
    return ref, p


def _cross(resid: np.ndarray, ref: np.ndarray, p: np.ndarray, sign: int) -> np.ndarray:
    """Subtract (``sign`` -1) or add back (+1) each column's prediction from its reference,
    a reference's residuals restored before they predict (one pass per depth of the chains)."""
    out = resid.copy()
    has = ref >= 0
    if not has.any():
        return out
    depth = np.zeros(ref.size, np.int64)
    for _ in range(ref.size):
        nxt = np.where(has, depth[np.maximum(ref, 0)] + 1, 0)
        if (nxt == depth).all():
            break
        depth = nxt
    half = 1 << (_REF_BITS - 1)
    levels = range(1, int(depth.max()) + 1) if sign > 0 else [None]
    for lvl in levels:
        cs = np.flatnonzero(has if lvl is None else depth == lvl)
        src = resid if sign < 0 else out  # the encoder predicts from the originals
        pred = (p[cs][None, :] * src[_REF_FROM:, ref[cs]] + half) >> _REF_BITS
        out[_REF_FROM:, cs] += sign * pred
    return out


# --------------------------------------------------------------------------- exceptions


def _pack_exceptions(idx: np.ndarray, raw: list) -> bytes:
    idx = np.asarray(idx, dtype=np.int64)
    if idx.size == 0:
        return struct.pack("<I", 0)
    gaps = np.diff(idx, prepend=np.int64(-1)) - 1
    lengths = np.fromiter(map(len, raw), dtype=np.int64, count=len(raw))
    return struct.pack("<I", idx.size) + _planes(gaps.astype(np.uint64)) + _planes(lengths.astype(np.uint64)) + b"".join(raw)


def _read_exceptions(rd: _Reader, limit: int):
    count = struct.unpack("<I", rd.take(4))[0]
    if count == 0:
        return np.zeros(0, np.int64), []
    if count > limit:
        raise CorruptDataError("lossless chunk holds more exceptions than values")
    gaps = rd.planes(count)
    lengths = rd.planes(count)
    if int(gaps.max()) >= limit or int(lengths.max()) > 1 << 30:
        raise CorruptDataError("lossless chunk exception index out of range")
    idx = np.cumsum(gaps.astype(np.int64) + 1) - 1
    if idx[-1] >= limit:
        raise CorruptDataError("lossless chunk exception index out of range")
    data = bytes(rd.take(int(lengths.sum())))
    ends = np.cumsum(lengths.astype(np.int64))
    starts = ends - lengths.astype(np.int64)
    return idx, [data[s:e] for s, e in zip(starts.tolist(), ends.tolist())]


# --------------------------------------------------------------------------- chunk


def encode_chunk(chunk: Chunk, cols: Columns, level: int = DEFAULT_LEVEL) -> bytes:
    """The chunk's bytes: ``u32 n``, a zstd frame of ``n`` bytes, then the residuals' raw low
    bits (which zstd cannot shrink: kept out of its way)."""
    packed, low = pack_chunk(chunk, cols)
    frame = compress(packed, level)
    return join_blob(frame, low)


def _shifts(zz: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Low bits per column that go raw: the median residual's bit length less 4. The rest, the
    high part, then has about the same spread in every column, so that zstd's one Huffman table
    fits them all (measured: 4-6 % smaller than whole values in byte planes)."""
    C, L = zz.shape
    if L <= 4:
        return np.zeros(C, np.int64)
    med = np.median(zz[:, 3:].astype(np.float64), axis=1)
    s = np.floor(np.log2(med + 1.0)).astype(np.int64) - 4
    return np.where(moving, np.clip(s, 0, 56), 0)


def _pack_bits(v: np.ndarray, s: int) -> bytes:
    """``s`` low bits of each value, least significant first, value after value."""
    v = np.ascontiguousarray(v, dtype="<u8")
    bits = np.unpackbits(v.view(np.uint8).reshape(-1, 8), axis=1, count=s, bitorder="little")
    return np.packbits(bits.reshape(-1), bitorder="little").tobytes()


def _unpack_bits(data: bytes, n: int, s: int) -> np.ndarray:
    bits = np.unpackbits(np.frombuffer(data, np.uint8), count=n * s, bitorder="little").reshape(n, s)
    packed = np.packbits(bits, axis=1, bitorder="little")  # (n, ceil(s / 8)) bytes, low first
    wide = np.zeros((n, 8), np.uint8)
    wide[:, : packed.shape[1]] = packed
    return wide.view("<u8").reshape(-1)


def _low_bytes(n: int, s: int) -> int:
    return (n * s + 7) // 8


def pack_chunk(chunk: Chunk, cols: Columns) -> tuple[bytes, bytes]:
    """The chunk's bytes before zstd, and the raw low bits that follow the zstd frame."""
    main = np.asarray(chunk.main, dtype=np.int64)
    code = np.asarray(chunk.code, dtype=np.int64)
    fine = np.asarray(chunk.fine, dtype=np.int64)
    L, C = main.shape
    # a column constant over the chunk (offsets on Bandai's position channels, fingers, toes)
    # stores its first row only
    still = ((main == main[:1]) & (code == code[:1]) & (fine == fine[:1])).all(axis=0) if L else np.ones(C, bool)
    x, unwrapped, lo = _unwrap(main, _turn(cols))
    unwrapped &= ~still
    x = np.where(unwrapped[None, :], x, main)
    orders = np.where(still, 0, _choose_orders(x))
    resid = np.empty_like(x)
    for k in np.unique(orders):
        cs = np.flatnonzero(orders == k)
        resid[:, cs] = _differences(x[:, cs], int(k))
    ref, coef = _references(resid, ~still)
    resid = _cross(resid, ref, coef, -1)
    rows = np.arange(L)[:, None]
    warm = (rows < np.maximum(orders, 1)[None, :]).T  # (C, L): row 0 always, then the warm-up rows
    stored = (~still[:, None]) | (rows.T == 0)  # (C, L)
    zz = _zigzag(resid).reshape(L, C).T
    moving = ~still[:, None]
    head = zz[warm & stored & moving]
    fixed = zz[still, 0]  # apart: the same from chunk to chunk, which the dictionary learns
    rmask = ~warm & stored
    shift = _shifts(zz, ~still)
    su = shift.astype(np.uint64)[:, None]
    rest = (zz >> su)[rmask]
    low = []
    low_vals = zz & ((np.uint64(1) << su) - np.uint64(1))
    for k in np.unique(shift[shift > 0]):
        sel = rmask & (shift == k)[:, None]
        low.append(_pack_bits(low_vals[sel], int(k)))
    zero = (main.T == 0) & stored
    codes = code.T[zero]
    if codes.size and (codes.min() < 0 or codes.max() > 255):
        raise ValueError("a code does not fit a byte")
    has_ref = ref >= 0
    modes = orders.astype(np.uint8) | (unwrapped.astype(np.uint8) << 2) | (still.astype(np.uint8) << 3) | (has_ref.astype(np.uint8) << 4)
    parts = [
        _HEAD.pack(L, C),
        modes.tobytes(),
        shift.astype(np.uint8).tobytes(),
        lo[unwrapped].astype("<i8").tobytes(),
        ref[has_ref].astype("<u2").tobytes(),
        coef[has_ref].astype("<i2").tobytes(),
        _planes(fixed),
        _planes(head),
        _planes(rest),
        codes.astype(np.uint8).tobytes(),
    ]
    if (cols.style == GENERAL).any():
        n = np.where(stored, fine_digits(main, code, cols).T, 0)
        fine_t = fine.T
        for k in np.unique(n[n > 0]):
            parts.append(_planes(fine_t[n == k].astype(np.uint64), int(_FINE_WIDTH[k])))
    parts.append(_pack_exceptions(chunk.tok_idx, chunk.tok_raw))
    parts.append(_pack_exceptions(chunk.gap_idx, chunk.gap_raw))
    return b"".join(parts), b"".join(low)


def split_blob(blob: bytes, what: str = "lossless chunk") -> tuple[bytes, bytes]:
    """A chunk's stored bytes as ``(zstd frame, raw low bits)``."""
    if len(blob) < 4:
        raise CorruptDataError(f"{what}: shorter than its header")
    n = struct.unpack_from("<I", blob)[0]
    if 4 + n > len(blob):
        raise CorruptDataError(f"{what}: shorter than its zstd frame")
    return bytes(blob[4 : 4 + n]), bytes(blob[4 + n :])


def join_blob(frame: bytes, low: bytes) -> bytes:
    """Inverse of `split_blob` (a container recompressing the frame with its dictionary)."""
    return struct.pack("<I", len(frame)) + frame + low


def decode_chunk(blob: bytes, cols: Columns, what: str = "lossless chunk", dctx=None) -> Chunk:
    """Inverse of `encode_chunk`; ``dctx`` a decompressor with the archive's dictionary, if it
    has one; CorruptDataError on any inconsistency."""
    frame, low = split_blob(blob, what)
    data = decompress(frame, what, dctx)
    try:
        return unpack_chunk(data, cols, low)
    except CorruptDataError as e:
        raise CorruptDataError(f"{what}: {e}") from None


def unpack_chunk(data: bytes, cols: Columns, low: bytes = b"") -> Chunk:
    rd = _Reader(data)
    L, C = _HEAD.unpack(rd.take(_HEAD.size))
    if C != cols.count:
        raise CorruptDataError(f"lossless chunk has {C} columns, the clip {cols.count}")
    modes = np.frombuffer(rd.take(C), dtype=np.uint8)
    if (modes > 31).any():
        raise CorruptDataError("lossless chunk has an invalid column mode")
    orders = (modes & 3).astype(np.int64)
    unwrapped = (modes & 4).astype(bool)
    still = (modes & 8).astype(bool)
    has_ref = (modes & 16).astype(bool)
    if (still & ((orders > 0) | unwrapped | has_ref)).any():
        raise CorruptDataError("lossless chunk has an invalid column mode")
    if L == 0:
        raise CorruptDataError("lossless chunk has no frames")
    moving = int((~still).sum())
    if moving * (L - 3) > len(data):  # every stored value but a column's first few costs a byte
        raise CorruptDataError("lossless chunk is shorter than its frame count says")
    shift = np.frombuffer(rd.take(C), dtype=np.uint8).astype(np.int64)
    if (shift > 56).any() or (still & (shift > 0)).any():
        raise CorruptDataError("lossless chunk has an invalid shift")
    lo = np.frombuffer(rd.take(8 * int(unwrapped.sum())), dtype="<i8").astype(np.int64)
    nref = int(has_ref.sum())
    ref = np.full(C, -1, np.int64)
    coef = np.zeros(C, np.int64)
    ref[has_ref] = np.frombuffer(rd.take(2 * nref), dtype="<u2")
    coef[has_ref] = np.frombuffer(rd.take(2 * nref), dtype="<i2")
    if (ref[has_ref] >= np.flatnonzero(has_ref)).any():
        raise CorruptDataError("lossless chunk has a column predicted from a later one")
    rows = np.arange(L)[None, :]
    warm = rows < np.minimum(np.maximum(orders, 1), L)[:, None]  # (C, L)
    stored = (~still[:, None]) | (rows == 0)
    zz = np.zeros((C, L), np.uint64)
    hmask = warm & stored & ~still[:, None]
    rmask = ~warm & stored
    zz[still, 0] = rd.planes(int(still.sum()))
    zz[hmask] = rd.planes(int(hmask.sum()))
    zz[rmask] = rd.planes(int(rmask.sum()))
    if shift.any():
        zz = np.where(rmask, zz << shift.astype(np.uint64)[:, None], zz)
        at = 0
        for k in np.unique(shift[shift > 0]):
            sel = rmask & (shift == k)[:, None]
            count = int(sel.sum())
            size = _low_bytes(count, int(k))
            if at + size > len(low):
                raise CorruptDataError("lossless chunk is shorter than its low bits")
            zz[sel] |= _unpack_bits(low[at : at + size], count, int(k))
            at += size
        if at != len(low):
            raise CorruptDataError("lossless chunk has bytes past its low bits")
    elif low:
        raise CorruptDataError("lossless chunk has bytes past its low bits")
    resid = _unzigzag(zz.T.reshape(-1)).reshape(L, C)
    if nref:
        resid = _cross(resid, ref, coef, 1)
    x = np.empty((L, C), np.int64)
    for k in np.unique(orders):
        cs = np.flatnonzero(orders == k)
        x[:, cs] = _integrate(resid[:, cs], int(k))
    if unwrapped.any():
        cs = np.flatnonzero(unwrapped)
        turn = _turn(cols)[cs]
        if (turn <= 0).any():
            raise CorruptDataError("lossless chunk unwraps a column that has no turn")
        x[:, cs] = lo + np.mod(x[:, cs] - lo, turn)
    x[:, still] = x[:1, still]
    main = x
    zero = (main.T == 0) & stored
    code_t = np.zeros((C, L), np.int64)
    code_t[zero] = np.frombuffer(rd.take(int(zero.sum())), dtype=np.uint8)
    code_t[still] = code_t[still][:, :1]
    code = code_t.T
    fine_t = np.zeros((C, L), np.int64)
    if (cols.style == GENERAL).any():
        n = np.where(stored, fine_digits(main, code, cols).T, 0)
        if (n > 18).any():
            raise CorruptDataError("lossless chunk has a value with more than 18 fine digits")
        for k in np.unique(n[n > 0]):
            sel = n == k
            vals = rd.planes(int(sel.sum()), int(_FINE_WIDTH[k])).astype(np.int64)
            if (vals >= 10 ** int(k)).any():
                raise CorruptDataError("lossless chunk has fine digits out of range")
            fine_t[sel] = vals
        fine_t[still] = fine_t[still][:, :1]
    tok_idx, tok_raw = _read_exceptions(rd, L * C)
    gap_idx, gap_raw = _read_exceptions(rd, L * (C + 1))
    if rd.pos != len(rd.buf):
        raise CorruptDataError("lossless chunk has bytes past its end")
    return Chunk(np.ascontiguousarray(main), np.ascontiguousarray(code), np.ascontiguousarray(fine_t.T), tok_idx, tok_raw, gap_idx, gap_raw)
