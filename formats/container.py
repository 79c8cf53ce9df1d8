"""The mocodec container (SPEC.md): HDF5 through h5py, every frame zstd with a CRC-32.

    /                       attrs: format = "mocodec", format_version = 1, writer
    /frames                 uint8 dataset: every clip's zstd frames back to back
        attrs: catalog      uint8: one zstd frame: JSON naming the clips, their rows of the
                            index and the encoder settings, then the index, uint64 (F, 4):
                            byte offset in /frames, byte length, CRC-32, first frame
               catalog_crc32
    /skeletons/<id>         uint8 dataset: a skeleton two or more clips share (attr crc32)
    /dictionary             uint8 dataset: the zstd dictionary of every clip frame, if any (attr crc32)

A clip's first row is its metadata frame (JSON: skeleton, timing, units, tracks, steps,
constants); the rest are its chunks, each decodable on its own, so a frame range reads only the
bytes of its chunks. Any number of clips costs the same few HDF5 objects.
"""

from __future__ import annotations

import bisect
import copy
import json
import re
import threading
import zlib
from collections import Counter, OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zstandard

from ..codec import quat
from ..codec.clip import Clip, nominal_rate
from ..codec.encoder import EncoderSettings, Plan, basis_matrix, chunk_streams, plan_encoding
from ..codec.errors import CorruptDataError, FormatError, InputNotFoundError, InvalidParameterError, UnsupportedVersionError
from ..codec.lattice import dequantize_joint_major
from ..codec.skeleton import Skeleton
from ..codec.streams import join
from ..codec.units import Unit
from .atomic import atomic_path
from .packing import pack_chunk, unpack_chunk

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "EncodedClip", "encode_clip", "write_archive", "Archive", "SUFFIX"]

FORMAT_NAME = "mocodec"
FORMAT_VERSION = 1  # append-only history in SPEC.md; a decoder reads the versions it knows
SUFFIX = ".mch5"
# Level 15 writes Bandai's frames 1.3 % smaller than level 9 (within 0.2 % of 19) but costs the
# encoder 15 % of its speed and the decoder 5 %: it is part of effort "high". Ranking keyframe
# layouts uses level 3 (docs/performance.md).
ZSTD_LEVEL = 9
ZSTD_LEVEL_HIGH = 15
RANK_LEVEL = 3
WRITER = "mocodec 0.1.0"


def _level_for(effort: str) -> int:
    return ZSTD_LEVEL_HIGH if effort == "high" else ZSTD_LEVEL


# zstd contexts cost ~13 us to make, more than decompressing a chunk: one per thread and level
_contexts = threading.local()


def _compressor(level: int):
    cs = _contexts.__dict__.setdefault("compressors", {})
    if level not in cs:
        cs[level] = zstandard.ZstdCompressor(level=level, write_checksum=False, write_dict_id=False)
    return cs[level]


def _compress(data: bytes, level: int = ZSTD_LEVEL) -> bytes:
    return _compressor(level).compress(data)


def _decompressor():
    d = _contexts.__dict__.get("decompressor")
    if d is None:
        d = _contexts.__dict__.setdefault("decompressor", zstandard.ZstdDecompressor())
    return d


@dataclass
class EncodedClip:
    """One clip ready to be written: its frames (metadata first) and what was measured."""

    name: str
    frames: list[bytes]
    first_frames: list[int]
    config: dict
    meta: dict
    raw_bytes: int  # 7 float32 per joint per frame: the raw basis

    @property
    def size(self) -> int:
        return sum(len(f) for f in self.frames)


def _plan_size(plan: Plan) -> int:
    frames = int(plan.lattice.rot_ints.shape[0])
    return sum(len(_compress(pack_chunk(L, k, ref, ks, rs), RANK_LEVEL)) for _, L, k, ref, ks, rs in chunk_streams(plan, frames))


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
    meta = copy.deepcopy(meta)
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
        if len(_compress(text)) < len(_compress(arr.tobytes())):  # whichever compresses smaller
            holder[key] = arr.tolist()
        else:
            holder[key] = {"shape": list(arr.shape), "dtype": "f4" if dtype == "<f4" else "f8"}
            blobs.append(arr.tobytes())
    text = json.dumps(meta, separators=(",", ":")).encode()
    return len(text).to_bytes(4, "little") + text + b"".join(blobs)


def unpack_meta(data: bytes, what: str) -> dict:
    try:
        n = int.from_bytes(data[:4], "little")
        meta = json.loads(data[4 : 4 + n])
        pos = 4 + n
        for outer, key in BINARY_ARRAYS:
            holder = meta.get(outer, {}) if outer else meta
            if key not in holder or not isinstance(holder[key], dict):
                continue  # absent (a skeleton frame, or a clip sharing its skeleton), or JSON numbers
            shape = tuple(holder[key]["shape"])
            dtype = {"f8": "<f8", "f4": "<f4"}[holder[key].get("dtype", "f8")]
            count = int(np.prod(shape)) if shape else 1
            arr = np.frombuffer(data, dtype=dtype, count=count, offset=pos).reshape(shape)
            pos += arr.itemsize * count
            holder[key] = arr.astype(np.float64).tolist()
    except (ValueError, KeyError, TypeError) as e:
        raise FormatError(f"{what}: malformed metadata ({e})") from None
    if pos != len(data):
        raise FormatError(f"{what}: metadata has bytes past its end")
    return meta


def _uncoded_rotations(skeleton, coded) -> np.ndarray:
    return np.setdiff1d(np.arange(skeleton.joint_count), coded)


def _uncoded_translations(skeleton, coded) -> np.ndarray:
    return np.setdiff1d(np.nonzero(skeleton.has_position)[0], coded)


def _meta(clip: Clip, plan: Plan, settings: EncoderSettings) -> dict:
    lat = plan.lattice
    return {
        "name": clip.name,
        "frame_count": clip.frame_count,
        "frame_time": clip.frame_time,
        "unit": {"name": clip.unit.name, "metres": clip.unit.metres, "guessed": clip.unit_guessed},
        "skeleton": clip.skeleton.to_dict(),
        "rotation_joints": lat.rot_joints.tolist(),
        "rotation_steps": lat.rot_steps.tolist(),
        "translation_joints": lat.tr_joints.tolist(),
        "translation_steps": lat.tr_steps.tolist(),
        # constants only for the tracks not coded; translations of joints without position
        # channels are the skeleton's offsets
        "constant_rotations": plan.const_rotations[_uncoded_rotations(clip.skeleton, lat.rot_joints)].tolist(),
        "constant_translations": plan.const_translations[_uncoded_translations(clip.skeleton, lat.tr_joints)].tolist(),
        "chunk_starts": plan.chunk_starts.tolist(),
        # chart bases: positions in rotation_joints, and their float32 quaternions
        "basis_joints": sorted(int(i) for i in plan.bases),
        "basis_quaternions": [plan.bases[i].astype(np.float64).tolist() for i in sorted(plan.bases)],
        "residuals": plan.residuals,
        "keyframe_count": int(plan.keys.size),
        "max_error_mm": plan.max_error_mm,
        "worst_joint": clip.skeleton.names[plan.worst_joint],
        "worst_frame": plan.worst_frame,
    }


def encode_clip(clip: Clip, settings: EncoderSettings | None = None, source: dict | None = None) -> EncodedClip:
    """Encode a clip under ``settings``; the bytes are decoded and checked against the bound
    before they are returned, so nothing that breaks it is ever written."""
    settings = settings or EncoderSettings()
    if not isinstance(clip, Clip):
        raise InvalidParameterError(f"encode_clip needs a Clip, got {type(clip).__name__}")
    plan = plan_encoding(clip, settings, size_of=_plan_size)
    meta = _meta(clip, plan, settings)
    if source:
        meta["source"] = source  # informative: the file the clip came from
    level = _level_for(settings.effort)
    frames = [_compress(pack_meta(meta), level)]
    firsts = [0]
    for start, L, k, ref, ks, rs in chunk_streams(plan, clip.frame_count):
        frames.append(_compress(pack_chunk(L, k, ref, ks, rs), level))
        firsts.append(start)
    config = {"settings": settings.to_dict(), "writer": WRITER, "format_version": FORMAT_VERSION}
    enc = EncodedClip(clip.name, frames, firsts, config, meta, raw_bytes=clip.frame_count * clip.joint_count * 7 * 4)
    # decode what is about to be written: it must be the motion whose error the plan measured
    # on every joint and frame (and found within the bound)
    back = _decode_frames(frames, np.array(firsts + [clip.frame_count], dtype=np.uint64), "(encoder check)")
    rot, tr = plan.decoded
    same_rot = np.abs(np.abs(np.einsum("tjk,tjk->tj", back.rotations, rot)) - 1.0).max() <= 1e-12
    if not same_rot or np.abs(back.translations - tr).max() > 1e-9 * max(1.0, np.abs(tr).max()):
        raise AssertionError("internal: the encoded bytes do not decode to the checked motion")  # never written
    return enc


def _clip_name(name: str, taken: set) -> str:
    base = re.sub(r"[/\\.\s]+", "_", name).strip("_") or "clip"
    out, n = base, 2
    while out in taken:
        out, n = f"{base}_{n}", n + 1
    taken.add(out)
    return out


def _fixed(text: str):
    import h5py

    b = text.encode("utf-8")
    return np.array(b, dtype=h5py.string_dtype("utf-8", max(1, len(b))))


def _text(value) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return _text(value[()])
    return str(value)


def write_archive(path, clips: list[EncodedClip], dictionary: bool | None = None) -> dict:
    """Write clips into one new file at ``path`` atomically; returns their stored names.

    ``dictionary``: compress the clips' frames with a zstd dictionary trained on them, stored
    once in the file (SPEC 3.1). None (default): for 8 clips or more, when that makes the file
    1 % smaller; True: whenever one can be trained; False: never.
    """
    import h5py

    if not clips:
        raise InvalidParameterError("nothing to write: no clips")
    names = {}
    taken: set = set()
    with atomic_path(path) as tmp:
        # 1.10 object headers (the newest that SPEC.md promises readers: no later feature slips in with
        # a newer libhdf5) and no metadata block aggregation keep a small file small;
        # fixed-length strings stay in the object header (variable-length ones cost a 4 KiB heap)
        with h5py.File(tmp, "w", libver=("v110", "v110"), meta_block_size=0) as f:
            # the root's attributes are written last, once its links exist: 128 bytes less
            # unused header space in a one-clip file
            root = {"format": _fixed(FORMAT_NAME), "format_version": np.int64(FORMAT_VERSION), "writer": _fixed(WRITER)}
            # one configuration in the catalog when every clip shares it (an archive made by
            # one command), else one per clip
            configs = {json.dumps(enc.config, sort_keys=True, separators=(",", ":")) for enc in clips}
            shared = len(configs) == 1
            # a skeleton that two or more clips share is stored once, in /skeletons
            skeleton_of = [json.dumps(enc.meta["skeleton"], sort_keys=True) for enc in clips]
            counts = Counter(skeleton_of)
            refs = {key: str(n) for n, key in enumerate(k for k, c in counts.items() if c >= 2)}
            if refs:
                sg = f.create_group("skeletons")
                for key, ref in refs.items():
                    _write_frame(sg, ref, _compress(pack_meta({"skeleton": json.loads(key)})))
            levels = [_level_for(enc.config["settings"].get("effort")) for enc in clips]
            stored = []
            for enc, key, level in zip(clips, skeleton_of, levels):
                frames = enc.frames
                if key in refs:
                    meta = {k: v for k, v in enc.meta.items() if k != "skeleton"}
                    meta["skeleton_ref"] = refs[key]
                    frames = [_compress(pack_meta(meta), level)] + frames[1:]
                stored.append(frames)
            # many clips: a zstd dictionary trained on their own frames, stored once (SPEC 3.1)
            use = len(clips) >= DICTIONARY_MIN_CLIPS if dictionary is None else dictionary
            trained = _train_dictionary(stored, max(levels), always=dictionary is True) if use else None
            if trained is not None:
                content, stored = trained
                _write_frame(f, "dictionary", _compress(content))
            # every clip's frames back to back in /frames, and one catalog frame naming each
            # clip's rows of the index: one dataset for any number of clips (SPEC 2). The
            # catalog is an attribute of /frames, in the header space HDF5 reserves anyway.
            entries, rows, parts, offset = [], [], [], 0
            for enc, frames in zip(clips, stored):
                name = _clip_name(enc.name, taken)
                entry = {"name": name, "rows": [len(rows), len(rows) + len(frames)]}
                if not shared:
                    entry["config"] = enc.config
                entries.append(entry)
                for b, first in zip(frames, enc.first_frames):
                    rows.append((offset, len(b), zlib.crc32(b), first))
                    offset += len(b)
                parts.append(b"".join(frames))
                names[enc.name] = name
            catalog = {"clips": entries} | ({"config": clips[0].config} if shared else {})
            text = json.dumps(catalog, sort_keys=True, separators=(",", ":")).encode("utf-8")
            index = np.array(rows, dtype="<u8").reshape(-1, 4)
            frame = _compress(len(text).to_bytes(4, "little") + text + index.tobytes(), max(levels))
            ds = _byte_dataset(f, "frames", parts)
            ds.attrs["catalog"] = np.frombuffer(frame, dtype=np.uint8)
            ds.attrs["catalog_crc32"] = np.uint64(zlib.crc32(frame))
            for key, value in root.items():
                f.attrs[key] = value
    return names


# A dataset this small is kept in its object header (HDF5's compact layout): no block of its
# own, and none carved from libhdf5's 2 KiB small-data block, whose unused rest would stay in the
# file. Header messages are limited to 64 KiB, so larger ones are contiguous.
COMPACT_MAX = 60_000


def _layout(nbytes: int):
    """A dataset creation property list for the compact layout, or None (h5py's default)."""
    import h5py

    if not 0 < nbytes <= COMPACT_MAX:
        return None
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_layout(h5py.h5d.COMPACT)
    return dcpl


def _byte_dataset(group, name: str, parts: list[bytes]):
    """A new 1-D uint8 dataset holding ``parts`` back to back, written part by part (no copy of
    the whole). The layout does not change what a decoder reads."""
    size = sum(len(b) for b in parts)
    ds = group.create_dataset(name, shape=(size,), dtype=np.uint8, dcpl=_layout(size))
    offset = 0
    for b in parts:
        if b:
            ds[offset : offset + len(b)] = np.frombuffer(b, dtype=np.uint8)
        offset += len(b)
    return ds


def _write_frame(group, name: str, frame: bytes) -> None:
    """A dataset holding one zstd frame, with its CRC-32 (shared skeletons, the dictionary)."""
    ds = _byte_dataset(group, name, [frame])
    ds.attrs["crc32"] = np.uint64(zlib.crc32(frame))


def _read_frame(ds, where: str) -> bytes:
    """The checked, decompressed content of a `_write_frame` dataset."""
    if "crc32" not in ds.attrs:
        raise FormatError(f"{where} has no crc32")
    return _decompress(_verified(ds[()].tobytes(), int(ds.attrs["crc32"]), where), where)


# An archive of many clips shares their byte statistics: a dictionary trained on its own frames
# saves 6-9 % on HDM05 and Bandai archives, net of the dictionary (docs/performance.md).
DICTIONARY_MIN_CLIPS = 8
DICTIONARY_SIZES = (4096, 16384)
_DICTIONARY_SAMPLE = 8 << 20  # train on at most this many bytes of frames, spread over the clips


def _train_dictionary(stored: list[list[bytes]], level: int, always: bool = False):
    """``(dictionary content, frames recompressed with it)`` if that is smaller than the frames
    as they are by 1 % or more (or ``always``, where training succeeds), else None. Training
    and the choice of dictionary size see a sample of at most ~8 MiB of frames; then the frames
    are recompressed once, a clip at a time."""
    flat = [fr for frames in stored for fr in frames]
    every = max(1, -(-sum(len(fr) for fr in flat) * 4 // _DICTIONARY_SAMPLE))  # ~4x raw to stored
    picked = flat[::every]
    samples = [_decompress(fr, "a frame being written") for fr in picked]
    best = None
    for size in DICTIONARY_SIZES:
        try:
            d = zstandard.train_dictionary(size, samples, level=level)
        except zstandard.ZstdError:  # too few or too small samples to train on
            continue
        c = zstandard.ZstdCompressor(level=level, dict_data=d, write_checksum=False, write_dict_id=False)
        cost = sum(len(c.compress(x)) for x in samples) + len(_compress(d.as_bytes())) / every
        if best is None or cost < best[0]:
            best = (cost, d, c)
    if best is None:
        return None
    _, d, c = best
    out = [[c.compress(_decompress(fr, "a frame being written")) for fr in frames] for frames in stored]
    after = sum(len(fr) for frames in out for fr in frames) + len(_compress(d.as_bytes()))
    if after > 0.99 * sum(len(fr) for fr in flat) and not always:
        return None
    return d.as_bytes(), out


# -- reading ------------------------------------------------------------------------------------


def _decompress(frame: bytes, what: str, dctx=None) -> bytes:
    try:
        return (_decompressor() if dctx is None else dctx).decompress(frame)
    except zstandard.ZstdError as e:
        raise CorruptDataError(f"{what}: zstd frame does not decode ({e})") from None


def _check_meta(meta: dict, what: str) -> dict:
    need = ("frame_count", "frame_time", "unit", "skeleton", "rotation_joints", "rotation_steps", "translation_joints",
            "translation_steps", "constant_rotations", "constant_translations", "chunk_starts", "residuals")
    missing = [k for k in need if k not in meta]
    if missing:
        raise FormatError(f"{what}: metadata lacks {', '.join(missing)}")
    return meta


class _ClipDecoder:
    """What decoding one clip needs, parsed once from its metadata."""

    def __init__(self, meta: dict, what: str):
        try:
            self.skeleton = Skeleton.from_dict(meta["skeleton"])
            self.frames = int(meta["frame_count"])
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
        ur, ut = _uncoded_rotations(sk, self.rot_joints), _uncoded_translations(sk, self.tr_joints)
        if (rot_const.shape[0] != ur.size or tr_const.shape[0] != ut.size or self.rot_steps.shape != self.rot_joints.shape
                or self.tr_steps.shape != self.tr_joints.shape or (self.rot_joints.size and self.rot_joints.max() >= J)
                or (self.tr_joints.size and self.tr_joints.max() >= J)):
            raise FormatError(f"{what}: metadata arrays do not match the skeleton")
        # full (J, ...) constants: offsets everywhere, stored constants where given
        self.const_rot = quat.identity((J,))
        self.const_rot[ur] = rot_const
        self.const_tr = sk.offsets.copy()
        self.const_tr[ut] = tr_const
        st = self.starts
        if st.ndim != 1 or st.size < 1 or st[0] != 0 or (np.diff(st) <= 0).any() or st[-1] >= self.frames:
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
        self.starts_list = self.starts.tolist()
        self.cols = 3 * (self.rot_joints.size + self.tr_joints.size)
        self._zero = np.zeros(1, dtype=np.int64)

    def _parse(self, payload: bytes, c: int, what: str, key_rows: int | None = None):
        try:
            L, keys, refs, ks, rs = unpack_chunk(payload, key_rows)
        except CorruptDataError as e:
            raise CorruptDataError(f"{what}, chunk {c}: {e}") from None
        end = self.starts[c + 1] if c + 1 < self.starts.size else self.frames
        if L != end - self.starts[c] or ks.shape[1] != self.cols or refs.size != 3 * self.rot_joints.size:
            raise CorruptDataError(f"{what}, chunk {c}: sizes do not match the clip's metadata")
        return L, keys, refs, ks, rs

    def chunk(self, payload: bytes, c: int, what: str, out=None):
        """Local rotations (L, J, 4) and translations (L, J, 3) of chunk c, written into
        ``out = (rotations, translations)`` when given (the whole-clip decoder's slices)."""
        L, keys, refs, ks, rs = self._parse(payload, c, what)
        if keys.size == L and _exact_in_float(ks, L):
            # every frame a key: integrate the second differences column by column, in float64
            # (exact here, and what dequantization needs): v = d0 + cumsum(cumsum(d1..))
            ints = ks.T.astype(np.float64)  # (C, L), contiguous: the planes are column-major
            d0 = ints[:, 0].copy()
            ints[:, 0] = 0.0
            np.cumsum(ints, axis=1, out=ints)
            ints[:, 0] = d0
            np.cumsum(ints, axis=1, out=ints)
        else:
            ints = self._joined(L, keys, ks, rs)
        return self._assemble(ints, refs, out)

    def rows(self, payload: bytes, c: int, rows: list[int], what: str):
        """Local rotations (m, J, 4) and translations (m, J, 3) of a few chunk-relative frames
        ``rows`` (increasing), without decoding the whole chunk: what a pose needs."""
        L, keys, refs, ks, rs = self._parse(payload, c, what, key_rows=rows[-1] + 1)
        if keys.size == L and _exact_in_float(ks, L):
            # v_r = d_0 + sum over 1 <= j <= r of (r - j + 1) d_j: one product with integer
            # weights, exact in float64 for the same reason as the cumulative sums; only the
            # rows up to the last wanted frame were decoded
            j = _RAMP[: ks.shape[0]] if ks.shape[0] <= _RAMP.shape[0] else np.arange(ks.shape[0], dtype=np.float64)[:, None]
            weights = np.maximum(np.array(rows, dtype=np.float64) + 1.0 - j, 0.0)
            weights[0] = 1.0
            ints = ks.T @ weights  # (C, m)
        else:
            ints = np.ascontiguousarray(self._joined(L, keys, ks, rs)[:, rows])
        return self._assemble(ints, refs, None, continuous=False)  # pose() picks the hemisphere

    def _joined(self, L, keys, ks, rs):
        if rs.shape[0] == 0:
            rs = np.zeros((L - keys.size, self.cols), dtype=np.int64)  # keyframes only
        return np.ascontiguousarray(join(ks, rs, keys, L).T)

    def _assemble(self, ints: np.ndarray, refs: np.ndarray, out, continuous: bool = True):
        """Rotations and translations ``(m, J, ...)`` from a chunk's integers ``(C, m)``."""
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

    def clip(self, rotations, translations, name: str, first: int = 0) -> Clip:
        """The decoded frames ``first:first + len(rotations)`` as a clip. Chunks are
        sign-continuous inside; whole chunks are flipped to continue their predecessor, so the
        Clip invariant holds without re-checking."""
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


_RAMP = np.arange(1024, dtype=np.float64)[:, None]  # row indices of a chunk's key stream, as floats
RAW_CACHE_BYTES = 16 << 20  # stored (compressed) bytes of the clips poses were taken from
CHUNK_CACHE = 64  # decoded chunks an open file keeps for poses (~250 KB each for 31 joints)


def _exact_in_float(d: np.ndarray, length: int) -> bool:
    """Whether every partial sum of integrating second differences ``d`` twice over ``length``
    frames stays below 2**53, so float64 sums are exact integers (always, on real clips)."""
    if d.dtype == np.int32 and length < 46_000:  # planes of at most 3 bytes: |d| < 2**23, no pass needed
        return True
    top = int(np.abs(d).max()) if d.size else 0
    return top * (1 + length * (length + 1) // 2) < 2**53


@contextmanager
def _hdf5_errors(path: str):
    """libhdf5 reports a damaged object (a header checksum, an address past the end) through
    h5py as KeyError, OSError or RuntimeError; they become CorruptDataError naming the file."""
    try:
        yield
    except (KeyError, OSError, RuntimeError) as e:
        raise CorruptDataError(f"{path}: the file is damaged: HDF5 cannot read part of it ({e}); "
                               f"that part is not decoded") from None


def _verified(frame: bytes, crc: int, what: str) -> bytes:
    if zlib.crc32(frame) != crc:
        raise CorruptDataError(f"{what}: checksum mismatch; the file is damaged (this part is not decoded)")
    return frame


def _decode_frames(frames: list[bytes], firsts: np.ndarray, what: str) -> Clip:
    meta = _check_meta(unpack_meta(_decompress(frames[0], what), what), what)
    dec = _ClipDecoder(meta, what)
    rot = np.empty((dec.frames, dec.skeleton.joint_count, 4))
    tr = np.empty((dec.frames, dec.skeleton.joint_count, 3))
    bounds = np.append(dec.starts, dec.frames)
    for c, fr in enumerate(frames[1:]):
        a, b = int(bounds[c]), int(bounds[c + 1])
        dec.chunk(_decompress(fr, what), c, what, (rot[a:b], tr[a:b]))
    return dec.clip(rot, tr, meta.get("name", ""))


class Archive:
    """A mocodec file open for reading: ``with Archive(path) as a: clip = a.decode(a.names[0])``.

    Opening checks the format name and version; every frame's CRC-32 is checked before it is
    decompressed. Decoded chunks of the last few clips are cached for `pose`.
    """

    def __init__(self, path):
        import h5py

        p = Path(path)
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such file", str(p))
        if p.is_dir():
            raise InputNotFoundError(f"{p}: is a folder, expected a file", str(p))
        self.path = str(p)
        try:
            self._file = h5py.File(p, "r")
        except OSError as e:
            raise FormatError(f"{p}: not a mocodec file (not HDF5, or truncated: {e})") from None
        try:
            with _hdf5_errors(self.path):
                self._open()
        except BaseException:
            self._file.close()
            raise
        self._decoders: dict[str, _ClipDecoder] = {}
        self._datasets: dict = {}
        self._skeletons: dict = {}
        self._cache: OrderedDict = OrderedDict()
        self._touched: OrderedDict = OrderedDict()  # chunks a pose has read once, not yet kept
        self._raw: OrderedDict = OrderedDict()  # clips' stored bytes, for poses

    def _open(self):
        """Check the format name and version, read the catalog and the dictionary."""
        attrs = self._file.attrs
        name = _text(attrs["format"]) if "format" in attrs else None
        if name != FORMAT_NAME:
            raise FormatError(f"{self.path}: not a mocodec file (format attribute is {name!r})")
        version = attrs.get("format_version")
        if version is None or not np.issubdtype(np.asarray(version).dtype, np.integer):
            raise FormatError(f"{self.path}: no valid format_version")
        if int(version) > FORMAT_VERSION or int(version) < 1:
            raise UnsupportedVersionError(
                f"{self.path}: format version {int(version)}; this mocodec reads version {FORMAT_VERSION} (upgrade mocodec)"
            )
        if "frames" not in self._file:
            raise FormatError(f"{self.path}: missing the /frames dataset (an incomplete or damaged file)")
        for key in ("catalog", "catalog_crc32"):
            if key not in self._file["frames"].attrs:
                raise FormatError(f"{self.path}: /frames has no {key} attribute (an incomplete or damaged file)")
        self._entries, self._index, self._config = self._catalog()
        self.names = list(self._entries)
        self._dctx = self._dictionary()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._file.close()

    def _catalog(self):
        """({clip name: its entry} in stored order, the index (F, 4), the shared config or
        None), checked (SPEC 2)."""
        where = f"{self.path}: the catalog"
        attrs = self._file["frames"].attrs
        raw, crc = np.asarray(attrs["catalog"]), np.asarray(attrs["catalog_crc32"])
        if raw.dtype != np.uint8 or raw.ndim != 1 or not np.issubdtype(crc.dtype, np.integer) or crc.ndim:
            raise FormatError(f"{where} is malformed: catalog must be 1-D uint8 and catalog_crc32 an integer")
        data = _decompress(_verified(raw.tobytes(), int(crc), where), where)
        self.catalog_bytes = int(raw.size)  # stored, compressed
        n = int.from_bytes(data[:4], "little")
        if len(data) < 4 + n or (len(data) - 4 - n) % 32:
            raise FormatError(f"{where} is malformed: its index is not whole rows of 4 u64")
        try:
            catalog = json.loads(data[4 : 4 + n].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise FormatError(f"{where} is malformed: its JSON does not parse ({e})") from None
        index = np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)
        clips = catalog.get("clips") if isinstance(catalog, dict) else None
        entries: dict = {}
        for e in clips if isinstance(clips, list) and clips else [None]:
            ok = isinstance(e, dict) and isinstance(e.get("name"), str) and e["name"] not in entries
            rows = e.get("rows") if ok else None
            if not (isinstance(rows, list) and len(rows) == 2 and all(type(r) is int for r in rows)
                    and 0 <= rows[0] and rows[0] + 2 <= rows[1] <= index.shape[0]):
                raise FormatError(f"{where} is malformed: each clip needs a unique name and rows [a, b] "
                                  f"with 0 <= a, a + 2 <= b <= {index.shape[0]} (entry {e!r:.200})")
            entries[e["name"]] = e
        if self._file["frames"].ndim != 1:
            raise FormatError(f"{self.path}: /frames is not a 1-D dataset")
        return entries, index, catalog.get("config")

    def _dataset(self, name: str):
        """(/frames, the clip's index rows, /frames' length), checked once."""
        hit = self._datasets.get(name)
        if hit is not None:
            return hit
        if name not in self._entries:
            raise InvalidParameterError(f"{self.path}: no clip named {name!r}; it holds {', '.join(self.names[:10])}")
        a, b = self._entries[name]["rows"]
        with _hdf5_errors(self.path):
            ds = self._file["frames"]
            size = ds.shape[0]
        index = self._index[a:b]
        if int((index[:, 0] + index[:, 1]).max()) > size:
            raise CorruptDataError(f"{self.path}: clip {name!r} is truncated (its index points past /frames)")
        self._datasets[name] = (ds, index, size)
        return self._datasets[name]

    def _frame(self, name: str, row: int, block: tuple[int, bytes] | None = None) -> bytes:
        """Frame ``row`` of a clip, checked and decompressed; read from ``block = (offset,
        bytes)`` when the caller has already read the span that holds it."""
        ds, index, size = self._dataset(name)
        off, length, crc, _ = (int(x) for x in index[row])
        what = f"{self.path}: clip {name!r}" + (" metadata" if row == 0 else f", chunk {row - 1}")
        if off + length > size:
            raise CorruptDataError(f"{what}: the frame lies past the end of the data (truncated file?)")
        if block is None:
            with _hdf5_errors(self.path):
                raw = ds[off : off + length].tobytes()
        else:
            raw = block[1][off - block[0] : off - block[0] + length]
        return _decompress(_verified(raw, crc, what), what, self._dctx)

    def _span(self, name: str, first: int, last: int) -> tuple[int, bytes]:
        """The stored bytes of chunks ``first..last`` in one read (one h5py call, not one a chunk)."""
        ds, index, size = self._dataset(name)
        rows = index[first + 1 : last + 2]
        lo = int(rows[:, 0].min())
        hi = min(size, int((rows[:, 0] + rows[:, 1]).max()))
        with _hdf5_errors(self.path):
            return lo, ds[lo:hi].tobytes()

    def _stored(self, name: str) -> tuple[int, bytes] | None:
        """A clip's stored bytes ``(offset, bytes)``, read once for all its poses (one h5py read
        instead of one a chunk), the last few clips kept up to RAW_CACHE_BYTES; None for a clip
        larger than that."""
        hit = self._raw.get(name)
        if hit is not None:
            self._raw.move_to_end(name)
            return hit
        _, index, _ = self._dataset(name)
        if int(index[:, 1].sum()) > RAW_CACHE_BYTES:
            return None
        hit = self._span(name, 0, index.shape[0] - 2)
        self._raw[name] = hit
        while sum(len(b) for _, b in self._raw.values()) > RAW_CACHE_BYTES:
            self._raw.popitem(last=False)
        return hit

    def decoder(self, name: str) -> _ClipDecoder:
        dec = self._decoders.get(name)
        if dec is None:
            what = f"{self.path}: clip {name!r}"
            meta = unpack_meta(self._frame(name, 0), what)
            if "skeleton_ref" in meta and "skeleton" not in meta:
                meta["skeleton"] = self._shared_skeleton(meta["skeleton_ref"], what)
            dec = _ClipDecoder(_check_meta(meta, what), what)
            _, index, _ = self._dataset(name)
            if index.shape[0] != dec.starts.size + 1:
                raise FormatError(f"{what}: its index has {index.shape[0] - 1} chunks, its metadata {dec.starts.size}")
            self._decoders[name] = dec
        return dec

    def shared_bytes(self) -> dict:
        """Stored bytes the clips share: ``{"skeletons": ..., "dictionary": ...}``."""
        f = self._file
        with _hdf5_errors(self.path):
            return {"skeletons": sum(int(ds.size) for ds in f.get("skeletons", {}).values()),
                    "dictionary": int(f["dictionary"].size) if "dictionary" in f else 0}

    def _dictionary(self):
        """A decompressor with the file's zstd dictionary (SPEC 3.1), or None (the default one)."""
        ds = self._file.get("dictionary")
        if ds is None:
            return None
        where = f"{self.path}: the zstd dictionary"
        content = _read_frame(ds, where)
        try:
            return zstandard.ZstdDecompressor(dict_data=zstandard.ZstdCompressionDict(content))
        except zstandard.ZstdError as e:
            raise CorruptDataError(f"{where} is not a zstd dictionary ({e})") from None

    def _shared_skeleton(self, ref, what: str) -> dict:
        """A skeleton stored once in /skeletons for the clips that share it (checked, cached)."""
        hit = self._skeletons.get(str(ref))
        if hit is not None:
            return hit
        with _hdf5_errors(self.path):
            group = self._file.get("skeletons")
            if group is None or str(ref) not in group:
                raise FormatError(f"{what}: its skeleton {ref!r} is not in /skeletons")
            where = f"{self.path}: skeleton {ref!r}"
            data = _read_frame(group[str(ref)], where)
        skeleton = unpack_meta(data, where).get("skeleton")
        if not isinstance(skeleton, dict):
            raise FormatError(f"{where}: no skeleton in it")
        self._skeletons[str(ref)] = skeleton
        return skeleton

    def info(self, name: str) -> dict:
        _, index, _ = self._dataset(name)
        dec = self.decoder(name)
        meta = dict(dec.meta)
        meta.pop("skeleton")
        for k in ("constant_rotations", "constant_translations", "rotation_steps", "translation_steps"):
            meta.pop(k)
        meta["bytes"] = int(index[:, 1].sum())
        meta["chunk_count"] = int(index.shape[0] - 1)
        meta["config"] = self._entries[name].get("config", self._config)
        meta["joint_count"] = dec.skeleton.joint_count
        return meta

    def _rows(self, name: str, c: int, k: int, n: int):
        """Frames ``k .. k + n - 1`` of chunk c (views of a kept chunk: read, do not write). The
        first touch of a chunk decodes only those rows; a chunk touched again is decoded whole
        and kept, so nearby poses are cheap."""
        key = (name, c)
        if key in self._cache or key in self._touched:
            r, t = self._chunk(name, c)
            return r[k : k + n], t[k : k + n]
        self._touched[key] = None
        if len(self._touched) > 4 * CHUNK_CACHE:
            self._touched.popitem(last=False)
        dec = self.decoder(name)
        return dec.rows(self._frame(name, c + 1, self._stored(name)), c, list(range(k, k + n)), f"{self.path}: clip {name!r}")

    def _chunk(self, name: str, c: int):
        key = (name, c)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        dec = self.decoder(name)
        what = f"{self.path}: clip {name!r}"
        out = dec.chunk(self._frame(name, c + 1, self._stored(name)), c, what)
        self._cache[key] = out
        if len(self._cache) > CHUNK_CACHE:
            self._cache.popitem(last=False)
        return out

    def decode(self, name: str, start: int = 0, stop: int | None = None) -> Clip:
        """The clip, or its frames ``start:stop``, as a `Clip` (reads only the chunks needed)."""
        dec = self.decoder(name)
        frames = dec.frames
        s = range(frames)[slice(start, stop)]
        if len(s) == 0:
            raise InvalidParameterError(f"frame range {start}:{stop} is empty for a clip of {frames} frames")
        a, b = s.start, s.stop
        J = dec.skeleton.joint_count
        rot = np.empty((b - a, J, 4))
        tr = np.empty((b - a, J, 3))
        starts = np.append(dec.starts, frames)
        what = f"{self.path}: clip {name!r}"
        first = int(np.searchsorted(starts, a, side="right") - 1)
        last = int(np.searchsorted(starts, b, side="left") - 1)
        block = self._span(name, first, last)
        for c in range(first, last + 1):
            lo, hi = int(starts[c]), int(starts[c + 1])
            x, y = max(a, lo), min(b, hi)
            whole = x == lo and y == hi  # decode straight into the output
            out = (rot[x - a : y - a], tr[x - a : y - a]) if whole else None
            r, t = dec.chunk(self._frame(name, c + 1, block), c, what, out)
            if not whole:
                rot[x - a : y - a] = r[x - lo : y - lo]
                tr[x - a : y - a] = t[x - lo : y - lo]
        return dec.clip(rot, tr, name, first=a)

    def pose(self, name: str, time: float):
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` at ``time`` seconds, interpolated
        between the two nearest frames (normalised lerp of rotations). Decoded chunks are kept,
        so poses near each other cost a few array operations."""
        dec = self._decoders.get(name) or self.decoder(name)
        f = float(time) * dec.rate
        if not (0.0 <= f <= dec.frames - 1 + 1e-9):
            raise InvalidParameterError(f"time {time} s is outside the clip (0 to {(dec.frames - 1) / dec.rate:.4f} s)")
        i = min(int(f), dec.frames - 1)
        w = f - i
        c = bisect.bisect_right(dec.starts_list, i) - 1
        k = i - dec.starts_list[c]
        if w <= 0.0 or i + 1 >= dec.frames:
            r, t = self._rows(name, c, k, 1)
            return r[0].copy(), t[0].copy()
        end = dec.starts_list[c + 1] if c + 1 < len(dec.starts_list) else dec.frames
        if i + 1 < end:
            (r0, r1), (t0, t1) = self._rows(name, c, k, 2)
        else:
            (r0,), (t0,) = self._rows(name, c, k, 1)
            (r1,), (t1,) = self._rows(name, c + 1, 0, 1)
        r1 = r1 * np.copysign(1.0, np.einsum("ij,ij->i", r0, r1))[:, None]  # the nearer of r1, -r1
        q = r0 + w * (r1 - r0)
        q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
        return q, t0 + w * (t1 - t0)
