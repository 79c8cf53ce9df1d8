"""C3D (optical marker data) reading: 3D points, no hierarchy.

The parts of the format mocodec reads (C3D.org's "The C3D File Format User Guide"):

- 512-byte blocks. Block 1 is the header: byte 0 the first parameter block, word 2 the number of
  points, word 3 the analog values per frame, words 4-5 the first and last frame, words 7-8 the
  scale (negative: float data), word 9 the first data block, words 11-12 the frame rate.
- The parameter section: byte 3 of its first block names the processor (84 Intel, 85 DEC,
  86 MIPS), which fixes byte order and float format. Records: name length, group or parameter
  id, name, offset to the next record; parameters then carry a type, dimensions and data.
  ``POINT:LABELS``, ``POINT:UNITS``, ``POINT:SCALE`` and ``POINT:DATA_START`` are used.
- Data: per frame, X Y Z and a residual word per point (float32, or int16 times the scale),
  then the analog samples, which are skipped. A negative residual marks the point missing: NaN.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from ..codec.errors import InvalidClipError, ParseError
from ..codec.markers import Markers
from ..codec.units import UNITS, Unit
from ._text import MAX_ABS, MAX_FRAME_TIME, MIN_FRAME_TIME, check_input

__all__ = ["read_c3d"]

BLOCK = 512


def _dec_to_ieee(raw: np.ndarray) -> np.ndarray:
    """VAX F-floats (DEC processors) to IEEE float32: swap the 16-bit halves, divide by 4."""
    words = raw.view("<u2").reshape(-1, 2)[:, ::-1].copy()
    return words.view("<f4").reshape(raw.shape) / 4.0


def _parameters(data: bytes, start: int, order: str, path: str) -> dict:
    """{(GROUP, PARAM): value} of the parameter section starting at byte ``start``.

    Every record is checked against the file's end before it is read, and each "next record"
    offset must point forward: the walk ends after at most one record per 3 bytes.
    """
    groups: dict[int, str] = {}
    params: list[tuple[int, str, object]] = []
    pos = start + 4
    end = len(data)
    while pos + 2 <= end:
        nchars = abs(struct.unpack_from("b", data, pos)[0])
        ident = struct.unpack_from("b", data, pos + 1)[0]
        if nchars == 0 or ident == 0:
            break
        here = pos + 2 + nchars  # the next-record offset counts from its own first byte
        if here + 2 > end:
            raise ParseError(f"the parameter record at byte offset {pos} runs past the end of the file", path)
        name = _printable(data[pos + 2: here].decode("latin-1").strip().upper())
        offset = struct.unpack_from(order + "h", data, here)[0]
        body = here + 2
        if ident < 0:
            groups[-ident] = name
        else:
            if body + 2 > end or body + 2 + data[body + 1] > end:
                raise ParseError(f"parameter {name!r} (byte offset {pos}) runs past the end of the file", path)
            kind = struct.unpack_from("b", data, body)[0]
            ndims = data[body + 1]
            dims = list(data[body + 2: body + 2 + ndims])
            vstart = body + 2 + ndims
            count = math.prod(dims)
            size = abs(kind) if kind in (-1, 1, 2, 4) else 0
            if size == 0 or vstart + count * size > end:
                raise ParseError(f"parameter {name!r} (byte offset {pos}) has an invalid type or runs past the file", path)
            raw = data[vstart: vstart + count * size]
            if kind == -1:
                if ndims >= 2:
                    width = dims[0]
                    value = ([_printable(raw[i: i + width].decode("latin-1").strip()) for i in range(0, len(raw), width)]
                             if width else [""] * count)
                else:
                    value = _printable(raw.decode("latin-1").strip())
            elif kind == 1:
                value = np.frombuffer(raw, dtype=np.uint8)
            elif kind == 2:
                value = np.frombuffer(raw, dtype=order + "i2")
            else:
                value = np.frombuffer(raw, dtype=order + "f4")
            params.append((ident, name, value))
        if offset == 0:
            break
        if offset < 2:
            raise ParseError(f"parameter record {name!r} (byte offset {pos}): its next-record offset {offset} "
                             "does not point forward", path)
        pos = here + offset
    return {(groups.get(g, "?"), n): v for g, n, v in params}


def _printable(text: str) -> str:
    """``text`` with control characters shown as '?': names from a file reach terminals."""
    return text if text.isprintable() else "".join(c if c.isprintable() else "?" for c in text)


# a frame rate a capture can have: 1/60 Hz to 100 kHz (formats._text's frame-time range)
_RATES = (1.0 / MAX_FRAME_TIME, 1.0 / MIN_FRAME_TIME)


def read_c3d(path) -> Markers:
    """Read the 3D points of a C3D file into `Markers` (analog channels are skipped).

    Raises ParseError, naming the file and the byte offset or section at fault, for a file that
    is not C3D, a parameter section that does not parse (a record past the end, a next-record
    offset that does not point forward), data shorter than the header claims (the claimed frame
    count is never allocated unless the file holds it), a frame rate outside 1/60-100,000 Hz, or
    a coordinate beyond ±1e9. Non-finite coordinates, like a negative residual, mark a sample
    missing (NaN).
    """
    p = check_input(path)
    spath = str(p)
    data = p.read_bytes()
    if len(data) < BLOCK:
        raise ParseError("shorter than one 512-byte C3D header block", spath)
    if data[1] != 0x50:
        raise ParseError("not a C3D file (byte 2 of the header is not 0x50)", spath)
    pblock = data[0]
    pstart = (pblock - 1) * BLOCK
    if pblock < 1 or pstart + 4 > len(data):
        raise ParseError("the header points to a parameter section past the end of the file", spath)
    processor = data[pstart + 3]
    if processor not in (84, 85, 86):
        raise ParseError(f"unknown processor type {processor} in the parameter section (84, 85 or 86 expected)", spath)
    order = ">" if processor == 86 else "<"
    points, analog, first, last = struct.unpack_from(order + "hhHH", data, 2)
    scale_raw = np.frombuffer(data[12:16], dtype=order + "f4")
    rate_raw = np.frombuffer(data[20:24], dtype=order + "f4")
    if processor == 85:
        scale_raw, rate_raw = _dec_to_ieee(scale_raw.copy()), _dec_to_ieee(rate_raw.copy())
    scale, rate = float(scale_raw[0]), float(rate_raw[0])
    data_block = struct.unpack_from(order + "H", data, 16)[0]
    params = _parameters(data, pstart, order, spath)
    if ("POINT", "DATA_START") in params:
        start = params[("POINT", "DATA_START")]
        if not isinstance(start, np.ndarray) or start.dtype.kind not in "iu" or start.size == 0:
            raise ParseError("parameter POINT:DATA_START holds no block number", spath)
        data_block = int(start.reshape(-1)[0]) & 0xFFFF
    if points < 0 or analog < 0 or last < first:
        raise ParseError(f"header counts are invalid (points {points}, analog {analog}, frames {first}-{last})", spath)
    if not (_RATES[0] <= rate <= _RATES[1]):
        raise ParseError(f"frame rate {rate:.6g} Hz in the header is not a rate a capture has "
                         f"(1/{MAX_FRAME_TIME:g} to {_RATES[1]:,.0f} Hz)", spath)
    frames = last - first + 1
    is_float = scale < 0
    if not is_float and not np.isfinite(scale):
        raise ParseError(f"the header's point scale {scale!r} is not a number", spath)
    value = 4 if is_float else 2
    frame_bytes = (4 * points + analog) * value
    offset = (data_block - 1) * BLOCK
    if data_block < 1 or offset > len(data):
        raise ParseError("the data section starts past the end of the file", spath)
    held = (len(data) - offset) // frame_bytes if frame_bytes else frames
    if held < frames:
        raise ParseError(f"the header claims {frames} frames but the file holds {held} (truncated?)", spath)
    if points == 0:
        raise ParseError("the file holds no 3D points", spath)
    raw = np.frombuffer(data, dtype=order + ("f4" if is_float else "i2"), count=frames * frame_bytes // value, offset=offset)
    with np.errstate(invalid="ignore", over="ignore"):  # signalling NaNs and overflow become missing samples
        if is_float and processor == 85:
            raw = _dec_to_ieee(raw.copy())
        block = raw.reshape(frames, -1)[:, : 4 * points].reshape(frames, points, 4).astype(np.float64)
        if not is_float:
            block[..., :3] *= abs(scale)
    residual = block[..., 3]
    pos = block[..., :3].copy()
    del block
    pos[residual < 0] = np.nan
    pos[~np.isfinite(pos).all(axis=-1)] = np.nan
    labels = params.get(("POINT", "LABELS"), [])
    labels = list(labels) if isinstance(labels, list) else []
    labels = (labels + [f"point{i + 1}" for i in range(len(labels), points)])[:points]
    huge = np.abs(pos) > MAX_ABS  # NaN compares False
    if huge.any():
        f, m, axis = (int(x) for x in np.argwhere(huge)[0])
        at = offset + f * frame_bytes + (4 * m + axis) * value
        raise ParseError(f"frame {f}, point {labels[m]!r}: coordinate {pos[f, m, axis]:.6g} is beyond ±{MAX_ABS:g}, "
                         f"more than any capture holds (byte offset {at})", spath)
    units = params.get(("POINT", "UNITS"), "mm")
    if isinstance(units, list):
        units = units[0] if units else "mm"
    units = (units if isinstance(units, str) else "mm").strip().lower() or "mm"
    unit = UNITS.get(units, Unit(units, 0.001))
    try:
        return Markers(pos, tuple(labels), 1.0 / rate, unit, name=p.stem)
    except InvalidClipError as e:
        raise ParseError(str(e), spath) from None
