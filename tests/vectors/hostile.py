"""Hostile invalid vectors: files an attacker crafts, each with the clean error a decoder gives.

Made by make_vectors.py (``--invalid``) from the committed valid vectors; every case comes from
issue 9's probe (names that are paths, HDF5 links and storage outside the file, tiny files that
ask for gigabytes, metadata out of range). CRCs are always recomputed: an attacker can do that,
so none of these is caught by a checksum. A case is ``name: (error class, message fragment,
make(path))``; the tests (test_hostile_container.py) also check that the command line gives one
line, writes nothing outside its output folder, and stays within time and memory.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import zstandard

GiB = 1 << 30
# a clip name decode must never turn into a path outside its folder (tests check it is not written)
ABSOLUTE_NAME = "/tmp/mocodec_hostile_absolute"
DOTDOT_NAME = "../../mocodec_hostile_dotdot"

_ARRAYS = (("skeleton", "offsets"), ("skeleton", "end_site_offsets"), (None, "rotation_steps"), (None, "translation_steps"),
           (None, "constant_rotations"), (None, "constant_translations"), (None, "basis_quaternions"))


def _fixed(text: str):
    b = text.encode()
    return np.array(b, dtype=h5py.string_dtype("utf-8", len(b)))


@dataclass
class Parts:
    """A valid file taken apart: root attributes, catalog JSON, one bytes object per index row
    (with its first frame), shared skeletons and dictionary (their stored frames)."""

    attrs: dict
    catalog: dict
    frames: list
    firsts: list
    skeletons: dict = field(default_factory=dict)
    dictionary: bytes | None = None


def load(path) -> Parts:
    with h5py.File(path, "r") as f:
        ds = f["frames"]
        data = zstandard.ZstdDecompressor().decompress(ds.attrs["catalog"].tobytes())
        n = int.from_bytes(data[:4], "little")
        index = np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)
        raw = ds[()].tobytes()
        frames = [raw[int(o): int(o) + int(ln)] for o, ln, _, _ in index]
        sk = {k: v[()].tobytes() for k, v in f["skeletons"].items()} if "skeletons" in f else {}
        dic = f["dictionary"][()].tobytes() if "dictionary" in f else None
        return Parts(dict(f.attrs), json.loads(data[4: 4 + n]), frames, [int(x) for x in index[:, 3]], sk, dic)


def catalog_frame(catalog_text: bytes, rows) -> bytes:
    index = np.array(rows, dtype="<u8").reshape(-1, 4)
    return zstandard.ZstdCompressor().compress(len(catalog_text).to_bytes(4, "little") + catalog_text + index.tobytes())


def save(path, p: Parts, frames_dataset=None, catalog_text: bytes | None = None, rows=None, catalog=None) -> None:
    """Write ``p`` as a new file. ``frames_dataset(f, data)`` makes /frames (default: a plain
    dataset of the frames back to back); ``catalog_text`` replaces the catalog's JSON, ``rows``
    its index, ``catalog`` the whole catalog frame."""
    data = b"".join(p.frames)
    if rows is None:
        rows, off = [], 0
        for fr, first in zip(p.frames, p.firsts):
            rows.append((off, len(fr), zlib.crc32(fr), first))
            off += len(fr)
    text = catalog_text if catalog_text is not None else json.dumps(p.catalog).encode()
    frame = catalog if catalog is not None else catalog_frame(text, rows)
    with h5py.File(path, "w", libver=("v110", "v110")) as f:
        ds = frames_dataset(f, data) if frames_dataset else f.create_dataset("frames", data=np.frombuffer(data, np.uint8))
        if ds is not None:  # None: /frames is a link, its target has a catalog of its own
            ds.attrs["catalog"] = np.frombuffer(frame, dtype=np.uint8)
            ds.attrs["catalog_crc32"] = np.uint64(zlib.crc32(frame))
        for ref, fr in p.skeletons.items():
            s = f.create_dataset(f"skeletons/{ref}", data=np.frombuffer(fr, np.uint8))
            s.attrs["crc32"] = np.uint64(zlib.crc32(fr))
        if p.dictionary is not None:
            d = f.create_dataset("dictionary", data=np.frombuffer(p.dictionary, np.uint8))
            d.attrs["crc32"] = np.uint64(zlib.crc32(p.dictionary))
        for k, v in p.attrs.items():
            f.attrs[k] = v


def read_meta(frame: bytes) -> dict:
    """A metadata frame's JSON with its binary arrays as lists (SPEC 4)."""
    data = zstandard.ZstdDecompressor().decompress(frame)
    n = int.from_bytes(data[:4], "little")
    meta = json.loads(data[4: 4 + n])
    pos = 4 + n
    for outer, key in _ARRAYS:
        holder = meta.get(outer, {}) if outer else meta
        if isinstance(holder.get(key), dict):
            shape = holder[key]["shape"]
            dtype = "<f4" if holder[key].get("dtype") == "f4" else "<f8"
            count = int(np.prod(shape))
            holder[key] = np.frombuffer(data, dtype, count, pos).reshape(shape).astype(float).tolist()
            pos += count * np.dtype(dtype).itemsize
    return meta


def meta_frame(meta: dict | None = None, text: bytes | None = None) -> bytes:
    """A metadata frame holding ``meta`` as JSON only (every array as JSON numbers: SPEC 4 allows it)."""
    if text is None:
        text = json.dumps(meta, allow_nan=True).encode()
    return zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text)


def with_meta(base, edit):
    """A maker: ``base`` with its first clip's metadata changed by ``edit(meta)`` (in place)."""
    def make(path):
        p = load(base)
        meta = read_meta(p.frames[0])
        edit(meta)
        p.frames[0] = meta_frame(meta)
        save(path, p)
    return make


def with_catalog(base, edit=None, text: bytes | None = None):
    """A maker: ``base`` with its catalog JSON changed by ``edit(catalog)``, or replaced by ``text``."""
    def make(path):
        p = load(base)
        if edit is not None:
            edit(p.catalog)
        save(path, p, catalog_text=text)
    return make


def renamed(base, name):
    def edit(c):
        c["clips"][0]["name"] = name
    return with_catalog(base, edit)


def bomb(size: int = GiB, content_size: bool = True) -> bytes:
    """One zstd frame of ``size`` zero bytes (about 32 KB for 1 GiB), with or without the
    content size in its header."""
    cctx = zstandard.ZstdCompressor(level=3, write_content_size=content_size)
    w = cctx.compressobj(size=size if content_size else -1)
    zeros = bytes(1 << 20)
    parts = [w.compress(zeros) for _ in range(size >> 20)]
    return b"".join(parts) + w.flush()


def forged_size(frame: bytes, size: int = 3 * GiB) -> bytes:
    """``frame`` (a single-segment zstd frame) with a header claiming ``size`` content bytes."""
    fhd = frame[4]
    fcs_len = {0: 1 if fhd & 0x20 else 0, 1: 2, 2: 4, 3: 8}[fhd >> 6]
    did_len = {0: 0, 1: 1, 2: 2, 3: 4}[fhd & 3]
    head = 5 + (0 if fhd & 0x20 else 1) + did_len
    blocks = frame[head + fcs_len:]
    return frame[:4] + bytes([(2 << 6) | 0x20 | (fhd & 0x07)]) + frame[5:head] + struct.pack("<I", size) + blocks


def frames_as(make_dataset):
    def make_from(base):
        def make(path):
            save(path, load(base), frames_dataset=make_dataset)
        return make
    return make_from


def _plain(f, data):
    return f.create_dataset("frames", data=np.frombuffer(data, np.uint8))


def external_link(target: str):
    """/frames an external link to ``target``'s /frames: the clip's bytes (and catalog) live in
    another file; the file itself is a few hundred bytes."""
    def make_dataset(f, data):
        f["frames"] = h5py.ExternalLink(target, "/frames")
    return make_dataset


def soft_link(f, data):
    ds = f.create_dataset("elsewhere", data=np.frombuffer(data, np.uint8))
    f["frames"] = h5py.SoftLink("/elsewhere")
    return ds


def external_storage(target: str, size: int):
    """/frames kept in ``target`` (HDF5 external raw storage), not in the file."""
    def make_dataset(f, data):
        return f.create_dataset("frames", shape=(size,), dtype=np.uint8, external=[(target, 0, size)])
    return make_dataset


def virtual(target: str, size: int):
    """/frames a virtual dataset mapping ``target``'s /frames (made without timestamps, so the
    vector's bytes are the same on every run)."""
    def make_dataset(f, data):
        space = h5py.h5s.create_simple((size,))
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_obj_track_times(False)
        dcpl.set_virtual(space, target.encode(), b"/frames", h5py.h5s.create_simple((size,)))
        return h5py.Dataset(h5py.h5d.create(f.id, b"frames", h5py.h5t.STD_U8LE, space, dcpl=dcpl))
    return make_dataset


def unallocated(size: int):
    """/frames of ``size`` bytes that were never written: the file holds none of them."""
    def make_dataset(f, data):
        return f.create_dataset("frames", shape=(size,), dtype=np.uint8)
    return make_dataset


def gzip_chunks(f, data):
    return f.create_dataset("frames", data=np.frombuffer(data, np.uint8), chunks=(256,), compression="gzip")


def cases(base: Path, shared: Path, with_dict: Path) -> dict:
    """{file name: (error class, message fragment, make(path))} of every hostile vector."""
    valid = base.parent
    passwd_rows = [(0, 32, 0x12345678, 0), (32, 32, 0x9ABCDEF0, 0)]

    def meta_set(key, value, inner=None):
        def edit(m):
            (m[inner] if inner else m)[key] = value
        return with_meta(base, edit)

    def meta_del(*keys):
        def edit(m):
            for k in keys:
                m.pop(k, None)
        return with_meta(base, edit)

    def row_bytes(row: int, content: bytes, what=base):
        def make(path):
            p = load(what)
            p.frames[row] = content
            save(path, p)
        return make

    def catalog_is(frame_bytes):
        def make(path):
            save(path, load(base), catalog=frame_bytes)
        return make

    def index_rows(fn):
        def make(path):
            p = load(base)
            rows, off = [], 0
            for fr, first in zip(p.frames, p.firsts):
                rows.append([off, len(fr), zlib.crc32(fr), first])
                off += len(fr)
            fn(rows, p)
            save(path, p, rows=rows)
        return make

    def overlap(rows, p):
        # a second clip whose rows name the first clip's bytes: every byte counted twice
        p.catalog["clips"].append({"name": "again", "rows": [len(rows), 2 * len(rows)]})
        rows.extend([list(r) for r in rows])

    def huge_row(rows, p):
        rows[1][1] = 3 * GiB

    def frames_then(make_dataset, fix_rows=None):
        def make(path):
            p = load(base)
            save(path, p, frames_dataset=make_dataset, rows=fix_rows)
        return make

    def deep(depth=100_000):
        return b"[" * depth + b"]" * depth

    def attr(name, value):
        def make(path):
            p = load(base)
            p.attrs[name] = value
            save(path, p)
        return make

    def skeleton_edit(fn):
        def edit(m):
            fn(m["skeleton"])
        return with_meta(base, edit)

    rows_of_base = None  # index rows of the base as written by `save`
    p0 = load(base)
    off, rows_of_base = 0, []
    for fr, first in zip(p0.frames, p0.firsts):
        rows_of_base.append((off, len(fr), zlib.crc32(fr), first))
        off += len(fr)
    size = off

    out = {
        # 1. names that are paths, or that would reach the terminal
        "name_absolute.mch5": ("FormatError", "clip name", renamed(base, ABSOLUTE_NAME)),
        "name_dotdot.mch5": ("FormatError", "clip name", renamed(base, DOTDOT_NAME)),
        "name_dot.mch5": ("FormatError", "clip name", renamed(base, "..")),
        "name_backslash.mch5": ("FormatError", "clip name", renamed(base, "..\\..\\x")),
        "name_nul.mch5": ("FormatError", "clip name", renamed(base, "run\x0030")),
        "name_newline_ansi.mch5": ("FormatError", "clip name", renamed(base, "run\n\x1b[31mred\x1b[0m")),
        "name_empty.mch5": ("FormatError", "clip name", renamed(base, "")),
        "name_too_long.mch5": ("FormatError", "clip name", renamed(base, "x" * 300)),
        "name_not_a_string.mch5": ("FormatError", "clip name", renamed(base, ["run30"])),
        # 2. bytes outside the file: links, external raw storage, virtual datasets
        "external_link.mch5": ("FormatError", "link", frames_then(external_link(str(Path("..") / "valid" / base.name)))),
        "soft_link.mch5": ("FormatError", "link", frames_then(soft_link)),
        "external_storage_passwd.mch5": ("FormatError", "outside the file",
                                         frames_then(external_storage("/etc/passwd", 64), passwd_rows)),
        "external_storage_zero.mch5": ("FormatError", "outside the file",
                                       frames_then(external_storage("/dev/zero", 2 * GiB),
                                                   [(0, 2 * GiB - 64, 1, 0), (2 * GiB - 64, 32, 2, 0), (2 * GiB - 32, 32, 3, 15)])),
        "virtual_frames.mch5": ("FormatError", "outside the file",
                                frames_then(virtual(str(Path("..") / "valid" / base.name), size))),
        "frames_gzip_filter.mch5": ("FormatError", "filter", frames_then(gzip_chunks)),
        # 3. tiny files that ask for gigabytes
        "frames_unallocated_3gib.mch5": ("CorruptDataError", "larger than the file",
                                         frames_then(unallocated(3 * GiB), [(0, 3 * GiB - 64, 1, 0), (3 * GiB - 64, 32, 2, 0),
                                                                             (3 * GiB - 32, 32, 3, 15)])),
        "dictionary_unallocated.mch5": ("CorruptDataError", "larger than the file", dictionary_unallocated(with_dict)),
        "metadata_bomb.mch5": ("CorruptDataError", "more than", row_bytes(0, bomb())),
        "metadata_bomb_no_size.mch5": ("CorruptDataError", "more than", row_bytes(0, bomb(content_size=False))),
        "metadata_forged_size.mch5": ("CorruptDataError", "more than", row_bytes(0, forged_size(p0.frames[0]))),
        "chunk_bomb.mch5": ("CorruptDataError", "more than", row_bytes(1, bomb())),
        "chunk_forged_size.mch5": ("CorruptDataError", "more than", row_bytes(1, forged_size(p0.frames[1]))),
        "catalog_bomb.mch5": ("CorruptDataError", "more than", catalog_is(bomb())),
        "skeleton_bomb.mch5": ("CorruptDataError", "more than", skeleton_bytes(shared, bomb())),
        "dictionary_bomb.mch5": ("CorruptDataError", "more than", dictionary_bytes(with_dict, bomb())),
        "index_overlapping.mch5": ("FormatError", "overlap", index_rows(overlap)),
        "index_huge_row.mch5": ("CorruptDataError", "truncated", index_rows(huge_row)),
        # 4. metadata and catalog fields of the wrong type or out of range
        "frame_time_zero.mch5": ("FormatError", "frame_time", meta_set("frame_time", 0)),
        "frame_time_text.mch5": ("FormatError", "frame_time", meta_set("frame_time", "abc")),
        "frame_time_nan.mch5": ("FormatError", "frame_time", meta_set("frame_time", float("nan"))),
        "frame_time_negative.mch5": ("FormatError", "frame_time", meta_set("frame_time", -0.008)),
        "frame_time_tiny.mch5": ("FormatError", "frame_time", meta_set("frame_time", 1e-320)),
        "unit_text.mch5": ("FormatError", "unit", meta_set("unit", "cm")),
        "unit_metres_negative.mch5": ("FormatError", "unit", meta_set("metres", -1.0, inner="unit")),
        "unit_name_number.mch5": ("FormatError", "unit", meta_set("name", 5, inner="unit")),
        "metadata_deep_json.mch5": ("FormatError", "nested", row_bytes(0, meta_frame(text=deep()))),
        "catalog_deep_json.mch5": ("FormatError", "nested", with_catalog(base, text=deep())),
        "format_version_array.mch5": ("FormatError", "format_version", attr("format_version", np.array([1, 2], dtype=np.int64))),
        "format_version_float.mch5": ("FormatError", "format_version", attr("format_version", np.float64(1.0))),
        "format_huge_attribute.mch5": ("FormatError", "format attribute", attr("format", _fixed("mocodec" * 2000))),
        "config_not_object.mch5": ("FormatError", "config", with_catalog(base, lambda c: c.__setitem__("config", 5))),
        "clip_config_not_object.mch5": ("FormatError", "config",
                                        with_catalog(base, lambda c: c["clips"][0].__setitem__("config", [1]))),
        "rows_huge.mch5": ("FormatError", "rows", with_catalog(base, lambda c: c["clips"][0].__setitem__("rows", [0, 10**30]))),
        "frame_count_1e12.mch5": ("FormatError", "frame_count", meta_set("frame_count", 10**12)),
        "frame_count_1e30.mch5": ("FormatError", "frame_count", meta_set("frame_count", 10**30)),
        "frame_count_float.mch5": ("FormatError", "frame_count", meta_set("frame_count", 30.0)),
        "frame_count_expands.mch5": ("FormatError", "frame_count", expands(base)),
        "parents_huge.mch5": ("FormatError", "parents", skeleton_edit(lambda s: s["parents"].__setitem__(1, 10**30))),
        "parents_text.mch5": ("FormatError", "parents", skeleton_edit(lambda s: s["parents"].__setitem__(1, "0"))),
        "offsets_wrong_shape.mch5": ("FormatError", "offsets", skeleton_edit(lambda s: s.__setitem__("offsets", [[0.0, 1.0]] * len(s["names"])))),
        "offsets_nan.mch5": ("FormatError", "offsets", skeleton_edit(lambda s: s["offsets"][1].__setitem__(0, float("nan")))),
        "names_not_list.mch5": ("FormatError", "names", skeleton_edit(lambda s: s.__setitem__("names", "root"))),
        "joint_name_ansi.mch5": ("FormatError", "joint name", skeleton_edit(lambda s: s["names"].__setitem__(1, "lhip\x1b[2J"))),
        "channels_wrong.mch5": ("FormatError", "channels", skeleton_edit(lambda s: s.__setitem__("channels", [["Wrotation"]] * len(s["names"])))),
        "end_sites_wrong.mch5": ("FormatError", "end_site", skeleton_edit(lambda s: s.__setitem__("end_site_parents", [10**6]))),
        "chunk_starts_absurd.mch5": ("FormatError", "chunk_starts", meta_set("chunk_starts", [0, 10**20])),
        "chunk_starts_text.mch5": ("FormatError", "chunk_starts", meta_set("chunk_starts", "0,15")),
        "rotation_joints_huge.mch5": ("FormatError", "rotation_joints", meta_set("rotation_joints", [0, 10**25])),
        "rotation_steps_nan.mch5": ("FormatError", "rotation_steps", with_meta(base, lambda m: m["rotation_steps"].__setitem__(0, float("nan")))),
        "translation_steps_inf.mch5": ("FormatError", "translation_steps", with_meta(base, lambda m: m["translation_steps"].__setitem__(0, float("inf")))),
        "residuals_not_bool.mch5": ("FormatError", "residuals", meta_set("residuals", "yes")),
        "keyframe_count_text.mch5": ("FormatError", "keyframe_count", meta_set("keyframe_count", "many")),
        "source_not_object.mch5": ("FormatError", "source", meta_set("source", 7)),
        # 5. out-of-spec constants
        "constant_rotation_nan.mch5": ("FormatError", "constant_rotations",
                                       with_meta(base, lambda m: m["constant_rotations"][0].__setitem__(0, float("nan")))),
        "constant_rotation_not_unit.mch5": ("FormatError", "constant_rotations",
                                            with_meta(base, lambda m: m["constant_rotations"].__setitem__(0, [0.0, 0.0, 0.0, 2.0]))),
        "basis_quaternion_zero.mch5": ("FormatError", "basis_quaternions",
                                       with_meta(base, lambda m: m["basis_quaternions"].__setitem__(0, [0.0, 0.0, 0.0, 0.0]))),
    }
    return out


def dictionary_unallocated(with_dict):
    def make(path):
        p = load(with_dict)
        dic = p.dictionary
        p.dictionary = None
        save(path, p)
        with h5py.File(path, "r+") as f:
            d = f.create_dataset("dictionary", shape=(2 * GiB,), dtype=np.uint8)
            d.attrs["crc32"] = np.uint64(zlib.crc32(dic))
    return make


def skeleton_bytes(shared, content):
    def make(path):
        p = load(shared)
        ref = next(iter(p.skeletons))
        p.skeletons[ref] = content
        save(path, p)
    return make


def dictionary_bytes(with_dict, content):
    def make(path):
        p = load(with_dict)
        p.dictionary = content
        save(path, p)
    return make


def expands(base):
    """frame_count 2**27 over the base's two chunks: 2**27 x 31 joint-frames from a few KB."""
    def make(path):
        p = load(base)
        meta = read_meta(p.frames[0])
        meta["frame_count"] = 2**27
        meta["chunk_starts"] = [0, 2**26]
        p.frames[0] = meta_frame(meta)
        save(path, p)
    return make


def without_informative(base, path) -> None:
    """``base`` with its first clip's optional informative fields (SPEC 4) removed: a valid file."""
    p = load(base)
    meta = read_meta(p.frames[0])
    for key in ("keyframe_count", "max_error_mm", "worst_joint", "worst_frame", "source"):
        meta.pop(key, None)
    p.frames[0] = meta_frame(meta)
    save(path, p)
