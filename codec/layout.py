"""The codec's bytes, both directions: zstd frames, the metadata frame (SPEC.md section 4) and
the chunk payload (section 5). `encoder` writes them, `decoder` reads them; a container (HDF5,
a message, a buffer) only stores them.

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

import json
import struct
import threading

import numpy as np
import zstandard

from .errors import CorruptDataError, FormatError

__all__ = ["FORMAT_VERSION", "ZSTD_LEVEL", "ZSTD_LEVEL_HIGH", "zstd_level", "compress", "decompress",
           "dictionary_decompressor", "train_dictionary", "METADATA_MAX", "parse_json", "meta_kind", "DICTIONARY_MIN_CLIPS", "pack_meta", "unpack_meta", "uncoded_rotations", "uncoded_translations",
           "pack_chunk", "unpack_chunk", "planes", "read_planes", "zigzag", "unzigzag"]

FORMAT_VERSION = 3  # append-only history in SPEC.md; a decoder reads the versions it knows

# -- zstd frames (SPEC 3) -------------------------------------------------------------------------

# Level 15 writes Bandai's frames 1.3 % smaller than level 9 (within 0.2 % of 19) but costs the
# encoder 15 % of its speed and the decoder 5 %: it is part of effort "high". Ranking keyframe
# layouts uses level 3 (docs/performance.md).
ZSTD_LEVEL = 9
ZSTD_LEVEL_HIGH = 15


def zstd_level(effort: str | None) -> int:
    """The zstd level of an encoder effort (`EncoderSettings.effort`)."""
    return ZSTD_LEVEL_HIGH if effort == "high" else ZSTD_LEVEL


# zstd contexts cost ~13 us to make, more than decompressing a chunk: one per thread and level
_contexts = threading.local()


def _compressor(level: int):
    cs = _contexts.__dict__.setdefault("compressors", {})
    if level not in cs:
        cs[level] = zstandard.ZstdCompressor(level=level, write_checksum=False, write_dict_id=False)
    return cs[level]


def _decompressor():
    d = _contexts.__dict__.get("decompressor")
    if d is None:
        d = _contexts.__dict__.setdefault("decompressor", zstandard.ZstdDecompressor())
    return d


def compress(data: bytes, level: int = ZSTD_LEVEL) -> bytes:
    """One zstd frame, without checksum or dictionary id (the container checksums frames)."""
    return _compressor(level).compress(data)


# What a frame may decompress to (SPEC 7): a metadata frame or a shared skeleton's frame; a
# chunk's limit follows from its metadata (`decoder.ClipDecoder`), the catalog's from the file.
METADATA_MAX = 64 << 20


def decompress(frame: bytes, what: str, dctx=None, limit: int | None = METADATA_MAX) -> bytes:
    """The content of one zstd frame, at most ``limit`` bytes (else CorruptDataError, before
    anything that size is allocated; None: no limit, for frames mocodec has just made itself);
    ``dctx`` a decompressor with a dictionary (SPEC 3.1).

    A frame's header may state its content size, and zstd would allocate that much: it is
    checked against ``limit`` first; a frame that does not state it decodes into at most
    ``limit`` bytes."""
    if limit is None:
        try:
            return (_decompressor() if dctx is None else dctx).decompress(frame)
        except zstandard.ZstdError as e:
            raise CorruptDataError(f"{what}: zstd frame does not decode ({e})") from None
    size = None
    try:
        size = zstandard.frame_content_size(frame)
        if size > limit:
            raise CorruptDataError(f"{what}: the zstd frame claims {size:,} bytes, more than the {limit:,} it can hold; "
                                   f"the file is corrupt (this part is not decoded)")
        d = _decompressor() if dctx is None else dctx
        if size >= 0:
            return d.decompress(frame)
        out = d.decompress(frame, max_output_size=limit)
    except zstandard.ZstdError as e:
        if size is not None and size < 0 and "did not decompress full frame" in str(e):
            raise CorruptDataError(f"{what}: the zstd frame decompresses to more than the {limit:,} bytes it can hold; "
                                   f"the file is corrupt (this part is not decoded)") from None
        raise CorruptDataError(f"{what}: zstd frame does not decode ({e})") from None
    return out


def dictionary_decompressor(content: bytes, what: str):
    """A decompressor for frames compressed with the zstd dictionary ``content`` (SPEC 3.1)."""
    try:
        return zstandard.ZstdDecompressor(dict_data=zstandard.ZstdCompressionDict(content))
    except zstandard.ZstdError as e:
        raise CorruptDataError(f"{what} is not a zstd dictionary ({e})") from None


# -- a dictionary for many frames (SPEC 3.1) ------------------------------------------------------

# An archive of many clips shares their byte statistics: a dictionary trained on its own frames
# saves 6-9 % on HDM05 and Bandai archives, net of the dictionary (docs/performance.md).
DICTIONARY_MIN_CLIPS = 8
DICTIONARY_SIZES = (4096, 16384)
_DICTIONARY_SAMPLE = 8 << 20  # train on at most this many bytes of frames, spread over the clips


def train_dictionary(stored: list[list[bytes]], level: int, always: bool = False):
    """``(dictionary content, frames recompressed with it)`` if that is smaller than the frames
    as they are by 1 % or more (or ``always``, where training succeeds), else None. Training
    and the choice of dictionary size see a sample of at most ~8 MiB of frames; then the frames
    are recompressed once, a clip at a time."""
    flat = [fr for frames in stored for fr in frames]
    every = max(1, -(-sum(len(fr) for fr in flat) * 4 // _DICTIONARY_SAMPLE))  # ~4x raw to stored
    picked = flat[::every]
    samples = [decompress(fr, "a frame being written", limit=None) for fr in picked]
    best = None
    for size in DICTIONARY_SIZES:
        try:
            d = zstandard.train_dictionary(size, samples, level=level)
        except zstandard.ZstdError:  # too few or too small samples to train on
            continue
        c = zstandard.ZstdCompressor(level=level, dict_data=d, write_checksum=False, write_dict_id=False)
        cost = sum(len(c.compress(x)) for x in samples) + len(compress(d.as_bytes())) / every
        if best is None or cost < best[0]:
            best = (cost, d, c)
    if best is None:
        return None
    _, d, c = best
    out = [[c.compress(decompress(fr, "a frame being written", limit=None)) for fr in frames] for frames in stored]
    after = sum(len(fr) for frames in out for fr in frames) + len(compress(d.as_bytes()))
    if after > 0.99 * sum(len(fr) for fr in flat) and not always:
        return None
    return d.as_bytes(), out


# -- the metadata frame (SPEC 4) ------------------------------------------------------------------

# Numeric arrays of the metadata, each stored the way that compresses smaller: as JSON numbers
# (BVH offsets like 93.9241 print short) or as little-endian float64 after the JSON (ASF offsets
# like 2.2839899999999999 take 8 bytes, not 19 characters). Both are exact.
BINARY_ARRAYS = (("skeleton", "offsets"), ("skeleton", "end_site_offsets"), (None, "rotation_steps"),
                 (None, "translation_steps"), (None, "constant_rotations"), (None, "constant_translations"),
                 (None, "basis_quaternions"))
_ARRAY_WIDTH = {"offsets": 3, "end_site_offsets": 3, "constant_rotations": 4, "constant_translations": 3,
                "basis_quaternions": 4}
# steps and bases are float32 values (the encoder picks them so), stored in 4 bytes
_ARRAY_DTYPE = {"rotation_steps": "<f4", "translation_steps": "<f4", "basis_quaternions": "<f4"}


def pack_meta(meta: dict) -> bytes:
    """Metadata frame: u32 JSON length, JSON, then the arrays stored in binary, in BINARY_ARRAYS order."""
    # only the top level and its sub-dicts get new values: copying them leaves the caller's meta as it was
    meta = {k: dict(v) if isinstance(v, dict) else v for k, v in meta.items()}
    blobs = []
    for outer, key in BINARY_ARRAYS:
        holder = meta.get(outer, {}) if outer else meta
        if key not in holder:  # a skeleton frame holds only the skeleton's arrays
            continue
        dtype = _ARRAY_DTYPE.get(key, "<f8")
        arr = np.asarray(holder[key], dtype=np.float64)
        if key in _ARRAY_WIDTH:
            arr = arr.reshape(-1, _ARRAY_WIDTH[key])
        if dtype == "<f4" and not np.array_equal(arr.astype("<f4").astype(np.float64), arr):
            dtype = "<f8"  # not float32 values: keep them exact
        arr = arr.astype(dtype)
        text = json.dumps(arr.astype(np.float64).tolist(), separators=(",", ":")).encode()
        if len(compress(text)) < len(compress(arr.tobytes())):  # whichever compresses smaller
            holder[key] = arr.tolist()
        else:
            holder[key] = {"shape": list(arr.shape), "dtype": "f4" if dtype == "<f4" else "f8"}
            blobs.append(arr.tobytes())
    text = json.dumps(meta, separators=(",", ":")).encode()
    return len(text).to_bytes(4, "little") + text + b"".join(blobs)


def unpack_meta(data: bytes, what: str) -> dict:
    """The JSON of a metadata frame with its binary arrays read back as lists (SPEC 4; the
    fields are not checked here: `decoder.read_meta` does that)."""
    if len(data) < 4 or 4 + int.from_bytes(data[:4], "little") > len(data):
        raise FormatError(f"{what}: malformed metadata (its JSON length is past its end)")
    n = int.from_bytes(data[:4], "little")
    meta = parse_json(data[4 : 4 + n], f"{what}: malformed metadata")
    if not isinstance(meta, dict):
        raise FormatError(f"{what}: malformed metadata (its JSON is not an object)")
    pos = 4 + n
    for outer, key in BINARY_ARRAYS:
        holder = meta.get(outer) if outer else meta
        if not isinstance(holder, dict) or not isinstance(holder.get(key), dict):
            continue  # absent (a skeleton frame, or a clip sharing its skeleton), or JSON numbers
        desc = holder[key]
        shape, dtype = desc.get("shape"), {"f8": "<f8", "f4": "<f4"}.get(desc.get("dtype", "f8"))
        if (dtype is None or not isinstance(shape, list) or len(shape) > 2
                or not all(type(d) is int and 0 <= d <= len(data) for d in shape)):
            raise FormatError(f"{what}: malformed metadata ({key}: a binary array needs a shape of at most two "
                              f"sizes and a dtype f8 or f4, got {str(desc)[:80]})")
        count = 1
        for d in shape:
            count *= d
        size = 4 if dtype == "<f4" else 8
        if count * size > len(data) - pos:
            raise FormatError(f"{what}: malformed metadata ({key}: its binary values run past the end of the frame)")
        holder[key] = np.frombuffer(data, dtype=dtype, count=count, offset=pos).reshape(shape).astype(np.float64).tolist()
        pos += size * count
    if pos != len(data):
        raise FormatError(f"{what}: metadata has bytes past its end")
    return meta


def parse_json(text: bytes, what: str):
    """JSON from a file: UTF-8, nesting within Python's recursion limit; else FormatError."""
    try:
        return json.loads(text.decode("utf-8"))
    except RecursionError:
        raise FormatError(f"{what}: its JSON is nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as e:
        raise FormatError(f"{what}: its JSON does not parse ({str(e)[:120]})") from None


def meta_kind(content: bytes) -> str | None:
    """The ``kind`` field of a metadata frame's content, read before the decoder is chosen:
    None for section 4's clips (they have none), ``"keys"`` for tiered (SPEC 10), ``"lossless"``
    (SPEC 11); content that does not parse is None too, left to the decoder to refuse."""
    try:
        n = int.from_bytes(content[:4], "little")
        meta = parse_json(content[4 : 4 + n], "metadata")
    except FormatError:
        return None
    return meta.get("kind") if isinstance(meta, dict) else None


def uncoded_rotations(skeleton, coded) -> np.ndarray:
    """Joints whose rotation is a stored constant (``constant_rotations``), in joint order."""
    return np.flatnonzero(_uncoded(np.ones(skeleton.joint_count, dtype=bool), coded))


def uncoded_translations(skeleton, coded) -> np.ndarray:
    """Joints with a position channel whose translation is a stored constant, in joint order."""
    return np.flatnonzero(_uncoded(skeleton.has_position.copy(), coded))


def _uncoded(mask: np.ndarray, coded) -> np.ndarray:
    """``mask`` without the joints ``coded`` (indices out of range ignored, as a set difference
    would; a mask costs a few calls, ``setdiff1d`` a sort)."""
    coded = np.asarray(coded, dtype=np.int64).reshape(-1)
    mask[coded[(coded >= 0) & (coded < mask.size)]] = False
    return mask


# -- the chunk payload (SPEC 5) -------------------------------------------------------------------

_HEADER = struct.Struct("<5I")


def zigzag(v: np.ndarray) -> np.ndarray:
    v = v.astype(np.int64)
    return ((v << 1) ^ (v >> 63)).astype(np.uint64)


def unzigzag(u: np.ndarray) -> np.ndarray:
    u = u.astype(np.uint64)
    return ((u >> np.uint64(1)).astype(np.int64)) ^ (-(u & np.uint64(1)).astype(np.int64))


def planes(values: np.ndarray) -> bytes:
    """A block of integers ``(rows, cols)`` as planes (SPEC 5.1)."""
    u = zigzag(np.ascontiguousarray(values.T).reshape(-1))  # column-major
    top = int(u.max()) if u.size else 0
    if top >= 2**32:
        raise ValueError("lattice value out of range")
    width = max(1, (top.bit_length() + 7) // 8)
    u32 = u.astype("<u4")
    parts = [((u32 >> (8 * i)) & 0xFF).astype(np.uint8).tobytes() for i in range(width)]
    return bytes([width]) + b"".join(parts)


def _read_planes(buf: memoryview, pos: int, rows: int, cols: int, take: int | None = None) -> tuple[np.ndarray, int]:
    """The block ``(rows, cols)``, or only its first ``take`` rows (``(take, cols)``). Few numpy
    calls (a pose decodes small blocks, where each call's overhead is most of the cost): every
    plane is one view of the buffer, and a value of one byte (or two, in a small block) is
    unzigzagged by table."""
    count = rows * cols
    if pos >= len(buf):
        raise CorruptDataError("chunk payload is shorter than its header says")
    width = buf[pos]
    pos += 1
    if not 1 <= width <= 4:
        raise CorruptDataError(f"chunk payload has an invalid plane width {width}")
    end = pos + width * count
    if end > len(buf):
        raise CorruptDataError("chunk payload is shorter than its header says")
    take = rows if take is None else min(take, rows)
    p = np.frombuffer(buf, dtype=np.uint8, count=width * count, offset=pos).reshape(width, cols, rows)
    if take < rows:
        p = p[:, :, :take]
    if width == 1:
        return _UNZIGZAG[p[0]].T, end  # a view: the block is column-major
    kind = np.int32 if width < 4 else np.int64  # holds the value unsigned; int32 halves the traffic
    u = p[width - 1].astype(kind)
    for i in range(width - 2, -1, -1):
        u <<= 8
        u |= p[i]
    if width == 2 and u.size <= 8192:  # a large block is faster by arithmetic than by gathering
        return _UNZIGZAG[u].T, end
    signed = u & 1
    np.negative(signed, out=signed)
    u >>= 1
    u ^= signed  # zigzag inverse
    return u.T, end


# zigzag inverse of every value of one or two bytes (256 KiB)
_UNZIGZAG = ((np.arange(1 << 16, dtype=np.int32) >> 1) ^ -(np.arange(1 << 16, dtype=np.int32) & 1)).astype(np.int32)


def read_planes(buf, pos: int, rows: int, cols: int) -> tuple[np.ndarray, int]:
    """The block ``(rows, cols)`` of SPEC 5.1 planes at ``pos`` of ``buf``, and the position after
    it; CorruptDataError when the bytes run out or a width is outside 1-4."""
    return _read_planes(memoryview(buf), pos, rows, cols)


def pack_chunk(length: int, keys: np.ndarray, refs: np.ndarray, key_stream: np.ndarray, resid: np.ndarray) -> bytes:
    cols = key_stream.shape[1]
    parts = [
        _HEADER.pack(length, keys.size, resid.shape[0], cols, refs.size),
        planes(np.diff(keys).reshape(-1, 1)),
        planes(np.asarray(refs).reshape(1, -1)),
        planes(key_stream),
        planes(resid) if resid.shape[0] else b"",  # present whenever N > 0, even with no columns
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
