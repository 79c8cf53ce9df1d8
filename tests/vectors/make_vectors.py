"""Write the committed test vectors (run from the repository root: python tests/vectors/make_vectors.py).

Run this only when the format changes, in the same commit as SPEC.md and FORMAT_VERSION: the
tests decode the committed files on every run, so last month's files keep decoding.
``python tests/vectors/make_vectors.py collections`` writes only the collection vectors (SPEC 9)
and their manifest entries, leaving every other file as committed; ``... tiers`` likewise the
tiered-clip vectors (SPEC 10) and ``future_version.mch5``. To add the vectors of a new version and
keep the committed ones (they prove old files still decode), write them elsewhere (``--out DIR``)
and copy the new ones in.
Sources are CMU clips (free to redistribute): the bundled example and CMU 131_01 (cgspeed BVH).

    python tests/vectors/make_vectors.py --invalid   # only the invalid vectors, from the committed valid ones

``--invalid`` leaves the valid vectors as they are (re-encoding them would change their bytes
whenever the encoder improves) and writes every invalid one from them: the damaged files, and
the hostile ones (``hostile.py``: names that are paths, links out of the file, tiny files that
ask for gigabytes, metadata out of range), each with its expected error in manifest.json.
"""

from __future__ import annotations

import json
import shutil
import struct
import sys
import zlib
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import zstandard

from mocodec.codec import lossless as coder
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.formats.bvh import read_bvh, write_bvh
from mocodec.formats.collection import Shard, index_bytes, write_index
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip
from mocodec.formats.lossless import TextFile, encode_source

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
# --out DIR writes the vectors there instead (to add new vectors and keep the committed ones)
OUT = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else HERE
VALID, INVALID = OUT / "valid", OUT / "invalid"
EXAMPLE = HERE.parents[1] / "tools" / "examples" / "09_06-run.amc"
EXAMPLE_ASF = HERE.parents[1] / "tools" / "examples" / "09-run.asf"
DATA = HERE.parents[2] / "shared" / "data"


def source(clip, frames, path) -> object:
    write_bvh(clip.frames(0, frames), path)
    return read_bvh(path, units=clip.unit.name)


def save_expected(out, name):
    """The decoded frames of every clip of ``out`` (a file or a collection) as ``name.expected.npz``."""
    expected = {}
    with Archive(out) as a:
        for n in a.names:
            d = a.decode(n)
            expected[f"{n}/rotations"] = d.rotations
            expected[f"{n}/translations"] = d.translations
    np.savez_compressed(VALID / f"{name}.expected.npz", **expected)


def valid(name, clips_settings, dictionary=None):
    encoded = [encode(c, s) for c, s in clips_settings]
    out = VALID / f"{name}.mch5"
    write_archive(out, encoded, dictionary=dictionary)
    save_expected(out, name)
    return out


def lossless(name, sources):
    """A lossless vector: the sources as lossless clips or text files, and the motion expected."""
    encoded = [encode_source(p, n, chunk_frames=16) for p, n in sources]
    assert all(isinstance(e, TextFile) == (str(p).endswith(".asf")) for e, (p, _) in zip(encoded, sources))
    out = VALID / f"{name}.mch5"
    write_archive(out, [e for e in encoded if not isinstance(e, TextFile)], texts=[e for e in encoded if isinstance(e, TextFile)])
    save_expected(out, name)
    with Archive(out) as a:
        for p, n in sources:
            assert a.read_file(n) == Path(p).read_bytes()
    return out




def collections(run, walk, manifest):
    """SPEC 9: a valid collection of two shards, and collections broken one way each."""
    folder = VALID / "collection"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    shards = []
    for file, clip, settings in (("shard-000000.mch5", run, EncoderSettings(chunk_frames=16)),
                                 ("shard-000001.mch5", walk, EncoderSettings(max_error_mm=1.0))):
        written = write_archive(folder / file, [encode(clip, settings)])
        shards.append(Shard(file, written["file_bytes"], written["catalog_crc32"], tuple(written["names"]), (clip.frame_count,)))
    write_index(folder, shards)
    save_expected(folder, "collection")
    one, two = shards

    def broken(name, error, match, shards, change=None, index=None):
        out = INVALID / name
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(folder, out, symlinks=True)
        if change:
            change(out)
        if index is None:
            write_index(out, shards)
        else:
            (out / "index.mcc").write_bytes(index)
        manifest[name] = {"error": error, "match": match}

    data = index_bytes(shards)
    bad_crc = bytearray(data)
    bad_crc[data.index(b"run30") + 1] ^= 0x01  # "run30" becomes "rtn30": the CRC no longer matches
    broken("collection_bad_index_crc", "CorruptDataError", "checksum mismatch", shards, index=bytes(bad_crc))
    broken("collection_future_version", "UnsupportedVersionError", "collection format version 99", shards,
           index=data.replace(b"mocodec-collection 1 ", b"mocodec-collection 99 ", 1))
    broken("collection_not_an_index", "FormatError", "not a mocodec collection index", shards, index=b"{}\n")
    broken("collection_shard_path", "FormatError", "is not a plain .mch5 file name",
           [replace(one, file="../collection/shard-000000.mch5"), two])

    def link_out(out):  # a shard that is a link to a file outside the folder
        (out / "shard-000000.mch5").unlink()
        (out / "shard-000000.mch5").symlink_to(Path("..") / ".." / "valid" / "collection" / "shard-000000.mch5")

    broken("collection_shard_link_outside", "FormatError", "leads outside the collection folder", shards, link_out)
    broken("collection_missing_shard", "CorruptDataError", "is missing", shards,
           lambda out: (out / "shard-000001.mch5").unlink())

    def cut(out):
        p = out / "shard-000001.mch5"
        p.write_bytes(p.read_bytes()[:-100])

    broken("collection_truncated_shard", "CorruptDataError", "truncated or replaced", shards, cut)

    def swap(out):  # the two files exchanged, and each entry's size made the file's: only the catalog CRC-32 tells
        a, b = out / "shard-000000.mch5", out / "shard-000001.mch5"
        da, db = a.read_bytes(), b.read_bytes()
        a.write_bytes(db)
        b.write_bytes(da)

    broken("collection_swapped_shards", "CorruptDataError", "catalog checksum is not the index's",
           [replace(one, bytes=two.bytes), replace(two, bytes=one.bytes)], swap)
    broken("collection_wrong_clips", "CorruptDataError", "holds other clips than the index says",
           [replace(one, clips=("run31",)), two])
    broken("collection_clip_twice", "FormatError", "is in two shards",
           [one, replace(two, clips=one.clips)])
    broken("collection_clip_name_path", "FormatError", "clips must be a non-empty list of clip names",
           [replace(one, clips=("../run30",)), two])


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="write the committed test vectors")
    ap.add_argument("only", nargs="?", choices=["collections", "tiers"],
                    help="collections: only the collection vectors (SPEC 9) and their manifest entries; tiers: only "
                         "the tiered-clip vectors (SPEC 10) and future_version.mch5")
    ap.add_argument("--invalid", action="store_true",
                    help="only the invalid vectors of single files, from the committed valid ones (the collection "
                         "vectors and their manifest entries are left as committed)")
    ap.add_argument("--out", metavar="DIR", help="write the vectors under DIR instead (to add new vectors and keep the committed ones)")
    args = ap.parse_args(argv)
    VALID.mkdir(parents=True, exist_ok=True)
    INVALID.mkdir(parents=True, exist_ok=True)
    if args.invalid:
        base, shared, with_dict = (VALID / f"{n}.mch5" for n in ("run30_default", "archive_shared_skeleton", "archive_dictionary"))
        kept = {k: v for k, v in json.loads((INVALID / "manifest.json").read_text()).items() if k.startswith("collection_")}
        make_invalid(base, shared, with_dict, kept=kept)
        return
    run = source(load_clip(EXAMPLE), 30, VALID / "run30.bvh")
    walk = source(read_bvh(DATA / "cmu_bvh/131_01.bvh"), 20, VALID / "walk20.bvh")
    if args.only == "collections":
        manifest = json.loads((INVALID / "manifest.json").read_text())
        collections(run, walk, manifest)
        (INVALID / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        return
    if args.only == "tiers":
        manifest = json.loads((INVALID / "manifest.json").read_text())
        tiers_only(run, manifest)
        (INVALID / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        return
    base, shared, with_dict = make_valid(run, walk)
    make_invalid(base, shared, with_dict, clips=(run, walk))


def make_valid(run, walk):
    base = valid("run30_default", [(run, EncoderSettings(chunk_frames=16))])
    valid("run30_keys_only", [(run, EncoderSettings(max_error_mm=5.0, residuals=False, method="uniform"))])
    valid("walk20_1mm_chunks", [(walk, EncoderSettings(max_error_mm=1.0, chunk_frames=8, keyframes=7, method="uniform"))])
    valid("archive_two_clips", [(run, EncoderSettings()), (walk, EncoderSettings(max_error_mm=0.5))])
    # two clips of one skeleton: it is stored once, in /skeletons
    first, second = run.frames(0, 15), run.frames(15, 30)
    object.__setattr__(second, "name", "run30_second_half")
    shared = valid("archive_shared_skeleton", [(first, EncoderSettings()), (second, EncoderSettings())])
    # every frame compressed with a zstd dictionary stored in /dictionary
    small = EncoderSettings(chunk_frames=4)
    with_dict = valid("archive_dictionary", [(run, small), (walk, small)], dictionary=True)
    with h5py.File(with_dict, "r") as f:
        assert "dictionary" in f, "the dictionary vector has no dictionary"
    # lossless: a BVH (CMU 131_01's first 40 frames, CRLF header, FIXED and STRIP columns, one
    # number and one gap that do not fit them) and an AMC (the example's first 30 frames, GENERAL
    # columns) with its ASF, in 16-frame chunks
    lines = (DATA / "cmu_bvh/131_01.bvh").read_bytes().split(b"\n")
    motion = next(i for i, x in enumerate(lines) if x.strip() == b"MOTION")
    frames = lines[motion + 3 : motion + 43]
    toks = frames[7].split(b" ")
    toks[2] += b"0"  # five decimals in a column of four
    frames[7] = b"  ".join(toks[:2]) + b" " + b" ".join(toks[2:])  # and two spaces for one
    head = b"\n".join(lines[: motion + 1]) + b"\nFrames: 40\r\n" + lines[motion + 2] + b"\n"
    (VALID / "lossless_walk.bvh").write_bytes(head + b"\n".join(frames) + b"\n")
    amc = EXAMPLE.read_bytes()
    cut = amc.index(b"\n31\n") + 1 if b"\n31\n" in amc else amc.index(b"\n31\r\n") + 1
    (VALID / "lossless_run.amc").write_bytes(amc[:cut])
    shutil.copy(EXAMPLE_ASF, VALID / "lossless_run.asf")
    lossless("lossless_bvh", [(VALID / "lossless_walk.bvh", "lossless_walk.bvh")])
    lossless("lossless_amc", [(VALID / "lossless_run.amc", "lossless_run.amc"), (VALID / "lossless_run.asf", "lossless_run.asf")])
    tiered_valid(run)
    return base, shared, with_dict


def make_invalid(base, shared, with_dict, clips=None, kept=None):
    import hostile

    # a valid file with none of the optional informative metadata fields: readers must not need them
    hostile.without_informative(base, VALID / "run30_no_informative.mch5")
    shutil.copy(VALID / "run30_default.expected.npz", VALID / "run30_no_informative.expected.npz")
    manifest = {}

    def bad(name, error, match, make):
        path = INVALID / name
        make(path)
        manifest[name] = {"error": error, "match": match}

    def copy_then(fn, source=base):
        """A maker of an invalid vector: a copy of the valid ``source``, then ``fn`` on it."""
        def make(path):
            shutil.copy(source, path)
            with h5py.File(path, "r+") as f:
                fn(f)
        return make

    data = base.read_bytes()
    bad("truncated.mch5", "FormatError", "not a mocodec file", lambda p: p.write_bytes(data[: len(data) // 2]))
    bad("not_hdf5.mch5", "FormatError", "not a mocodec file", lambda p: p.write_bytes(b"HIERARCHY\nROOT x\n"))
    bad("bad_format_name.mch5", "FormatError", "format attribute", copy_then(lambda f: f.attrs.modify("format", np.bytes_(b"mocodex"))))
    future_version(bad, copy_then)
    bad("missing_catalog.mch5", "FormatError", "has no catalog attribute", copy_then(lambda f: f["frames"].attrs.__delitem__("catalog")))
    bad("missing_frames.mch5", "FormatError", "missing the /frames dataset", copy_then(lambda f: f.__delitem__("frames")))

    def read_catalog(f):
        data = zstandard.ZstdDecompressor().decompress(f["frames"].attrs["catalog"].tobytes())
        n = int.from_bytes(data[:4], "little")
        return json.loads(data[4 : 4 + n]), np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4).copy()

    def put(f, name, content: bytes):
        """Replace dataset ``name`` by ``content``, keeping its attributes."""
        attrs = dict(f[name].attrs)
        del f[name]
        ds = f.create_dataset(name, data=np.frombuffer(content, dtype=np.uint8))
        for k, v in attrs.items():
            ds.attrs[k] = v
        return ds

    def put_catalog(f, catalog, index):
        """A new catalog frame, with a matching CRC-32."""
        text = json.dumps(catalog).encode()
        frame = zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text + index.astype("<u8").tobytes())
        f["frames"].attrs["catalog"] = np.frombuffer(frame, dtype=np.uint8)
        f["frames"].attrs["catalog_crc32"] = np.uint64(zlib.crc32(frame))

    def no_rows(f):
        catalog, index = read_catalog(f)
        del catalog["clips"][0]["rows"]
        put_catalog(f, catalog, index)

    bad("bad_catalog.mch5", "FormatError", "the catalog is malformed", copy_then(no_rows))

    def flip_catalog(f):
        raw = f["frames"].attrs["catalog"].copy()
        raw[9] ^= 0x44
        f["frames"].attrs["catalog"] = raw

    bad("corrupted_catalog.mch5", "CorruptDataError", "checksum mismatch", copy_then(flip_catalog))

    def flip(f):
        _, index = read_catalog(f)
        pos = int(index[1, 0] + index[1, 1] // 2)
        ds = f["frames"]
        ds[pos] = ds[pos] ^ 0x5A

    bad("corrupted_chunk.mch5", "CorruptDataError", "checksum mismatch", copy_then(flip))

    def cut_frames(f):
        _, index = read_catalog(f)
        put(f, "frames", f["frames"][: int(index[-1, 0] + index[-1, 1]) - 10].tobytes())

    bad("frames_cut_short.mch5", "CorruptDataError", "is truncated", copy_then(cut_frames))

    def bad_meta(f):
        catalog, index = read_catalog(f)
        junk = zstandard.ZstdCompressor().compress(b"\x05\x00\x00\x00{oops")
        frames = f["frames"][()].tobytes()
        shift = len(junk) - int(index[0, 1])
        put(f, "frames", junk + frames[int(index[0, 1]) :])
        index[0, 1:3] = len(junk), zlib.crc32(junk)
        index[1:, 0] = (index[1:, 0].astype(np.int64) + shift).astype(np.uint64)
        put_catalog(f, catalog, index)

    bad("bad_metadata.mch5", "FormatError", "malformed metadata", copy_then(bad_meta))

    def flip_skeleton(f):
        ds = f["skeletons"]["0"]
        ds[5] = ds[5] ^ 0x21

    bad("corrupted_skeleton.mch5", "CorruptDataError", "checksum mismatch", copy_then(flip_skeleton, shared))
    def flip_dictionary(f):
        ds = f["dictionary"]
        ds[7] = ds[7] ^ 0x10

    bad("corrupted_dictionary.mch5", "CorruptDataError", "checksum mismatch", copy_then(flip_dictionary, with_dict))
    bad("missing_skeleton.mch5", "FormatError", "is not in /skeletons", copy_then(lambda f: f.__delitem__("skeletons"), shared))

    # lossless: a chunk, its zstd content, its low bits, its exceptions, the metadata, the files
    lossless_bvh = VALID / "lossless_bvh.mch5"
    def replace_row(f, row, content: bytes):
        """Row ``row`` of /frames replaced by ``content``, the index (offsets, length, CRC) kept true."""
        catalog, index = read_catalog(f)
        frames = f["frames"][()].tobytes()
        off, length = int(index[row, 0]), int(index[row, 1])
        put(f, "frames", frames[:off] + content + frames[off + length :])
        index[row, 1:3] = len(content), zlib.crc32(content)
        index[row + 1 :, 0] = (index[row + 1 :, 0].astype(np.int64) + len(content) - length).astype(np.uint64)
        put_catalog(f, catalog, index)

    def stored_row(f, row):
        _, index = read_catalog(f)
        return f["frames"][int(index[row, 0]) : int(index[row, 0] + index[row, 1])].tobytes()

    def cut_content(f):
        frame, low = coder.split_blob(stored_row(f, 2))
        content = zstandard.ZstdDecompressor().decompress(frame)
        replace_row(f, 2, coder.join_blob(zstandard.ZstdCompressor().compress(content[:-9]), low))

    def cut_low_bits(f):
        frame, low = coder.split_blob(stored_row(f, 2))
        replace_row(f, 2, coder.join_blob(frame, low[:-1]))

    def exception_past_the_chunk(f):
        with Archive(lossless_bvh) as a:
            dec = a.decoder(a.names[0])
        chunk = dec.chunk_content(1, stored_row(f, 2))
        chunk.tok_idx = np.array([chunk.main.size + 3])
        chunk.tok_raw = [b"1.0"]
        replace_row(f, 2, coder.encode_chunk(chunk, dec.columns))

    def bad_text_lengths(f):
        content = zstandard.ZstdDecompressor().decompress(stored_row(f, 0))
        n = int.from_bytes(content[:4], "little")
        meta = json.loads(content[4 : 4 + n])
        meta["text_lengths"][0] += 1
        text = json.dumps(meta).encode()
        replace_row(f, 0, zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text + content[4 + n :]))

    def edit_files(fn):
        def edit(f):
            catalog, index = read_catalog(f)
            fn(catalog["files"])
            put_catalog(f, catalog, index)
        return edit

    def flip_chunk(f):
        _, index = read_catalog(f)
        ds = f["frames"]
        pos = int(index[2, 0] + index[2, 1] - 3)  # in the low bits
        ds[pos] = ds[pos] ^ 0x24

    bad("lossless_corrupted_chunk.mch5", "CorruptDataError", "checksum mismatch", copy_then(flip_chunk, lossless_bvh))
    bad("lossless_chunk_cut_short.mch5", "CorruptDataError", "shorter than its content says", copy_then(cut_content, lossless_bvh))
    bad("lossless_chunk_low_bits_cut_short.mch5", "CorruptDataError", "shorter than its low bits", copy_then(cut_low_bits, lossless_bvh))
    bad("lossless_exception_past_chunk.mch5", "CorruptDataError", "exception index out of range",
        copy_then(exception_past_the_chunk, lossless_bvh))
    bad("lossless_bad_metadata.mch5", "FormatError", "malformed metadata", copy_then(bad_text_lengths, lossless_bvh))
    bad("lossless_unsafe_path.mch5", "FormatError", "not a safe relative path",
        copy_then(edit_files(lambda files: files[0].update(path="../escape.bvh")), lossless_bvh))
    bad("lossless_wrong_sha256.mch5", "CorruptDataError", "sha256 mismatch",
        copy_then(edit_files(lambda files: files[0].update(sha256="0" * 64)), lossless_bvh))
    for name, (error, match, make) in hostile.cases(base, shared, with_dict).items():
        bad(name, error, match, make)
    tiered_invalid(bad)
    if clips is not None:
        collections(*clips, manifest)
    else:
        manifest.update(kept)
    (INVALID / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def future_version(bad, copy_then):
    """A version no decoder knows (the policy: beyond every number taken, SPEC.md's change log)."""
    bad("future_version.mch5", "UnsupportedVersionError", "format version 99",
        copy_then(lambda f: f.attrs.modify("format_version", np.int64(99)), VALID / "run30_default.mch5"))


def _replace_row(f, row: int, frame: bytes) -> None:
    """Put ``frame`` in place of row ``row`` of /frames (index, CRC and later offsets updated)."""
    data = zstandard.ZstdDecompressor().decompress(f["frames"].attrs["catalog"].tobytes())
    n = int.from_bytes(data[:4], "little")
    catalog, index = json.loads(data[4 : 4 + n]), np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4).copy()
    raw = f["frames"][()].tobytes()
    off, length = int(index[row, 0]), int(index[row, 1])
    raw = raw[:off] + frame + raw[off + length :]
    index[row + 1 :, 0] = (index[row + 1 :, 0].astype(np.int64) + len(frame) - length).astype(np.uint64)
    index[row, 1:3] = len(frame), zlib.crc32(frame)
    del f["frames"]
    ds = f.create_dataset("frames", data=np.frombuffer(raw, dtype=np.uint8))
    text = json.dumps(catalog).encode()
    cat = zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text + index.astype("<u8").tobytes())
    ds.attrs["catalog"] = np.frombuffer(cat, dtype=np.uint8)
    ds.attrs["catalog_crc32"] = np.uint64(zlib.crc32(cat))


def _row(f, row: int) -> bytes:
    data = zstandard.ZstdDecompressor().decompress(f["frames"].attrs["catalog"].tobytes())
    n = int.from_bytes(data[:4], "little")
    index = np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)
    off, length = int(index[row, 0]), int(index[row, 1])
    return zstandard.ZstdDecompressor().decompress(f["frames"][off : off + length].tobytes())


def tiered_valid(run):
    """SPEC 10: a tiered clip (10, 1 and 0.1 mm), and its frames at every tier."""
    from mocodec.codec.tiers import encode_tiers

    out = VALID / "tiers_run30.mch5"
    write_archive(out, [encode_tiers(run, (10.0, 1.0, 0.1))])
    expected = {}
    with Archive(out) as a:
        name = a.names[0]
        for k in range(3):
            d = a.decode(name, tier=k)
            expected[f"{name}/tier{k}/rotations"] = d.rotations
            expected[f"{name}/tier{k}/translations"] = d.translations
        expected[f"{name}/rotations"], expected[f"{name}/translations"] = d.rotations, d.translations
    np.savez_compressed(VALID / "tiers_run30.expected.npz", **expected)


def tiered_invalid(bad):
    """SPEC 10: tiered files that must be refused, from the committed valid one."""
    out = VALID / "tiers_run30.mch5"

    def edit(fn):
        def make(path):
            shutil.copy(out, path)
            with h5py.File(path, "r+") as f:
                fn(f)
        return make

    def record_field(tier: int, offset: int, value: bytes):
        """Overwrite bytes of tier ``tier``'s first record (offset from the record's start)."""
        def fn(f):
            block = bytearray(_row(f, 1 + tier))
            block[4 + offset : 4 + offset + len(value)] = value
            _replace_row(f, 1 + tier, zstandard.ZstdCompressor().compress(bytes(block)))
        return fn

    bad("tier_bad_joint.mch5", "FormatError", "does not exist", edit(record_field(0, 0, (999).to_bytes(2, "little"))))
    bad("tier_predictor_without_keys.mch5", "FormatError", "holds no keys", edit(record_field(0, 4, b"\x01")))
    bad("tier_bad_encoding.mch5", "FormatError", "unknown channel", edit(record_field(0, 3, b"\x07")))

    def nan_value(f):
        block = bytearray(_row(f, 1))
        # a record of float32 translations (the root's): its first key's x becomes a NaN
        pos, (count,) = 4, struct.unpack_from("<I", block, 0)
        for _ in range(count):
            joint, channel, encoding, predictor, K, first = struct.unpack_from("<HBBBII", block, pos)
            start = pos
            pos += 13
            w = block[pos]
            pos += 1 + w * (K - 1)
            C = 4 if channel == 0 else 3
            if encoding == 0 and predictor == 0:
                w2 = block[pos]
                if w2 == 4:  # residual of key 0, component 0 is its raw bits: make them a NaN's
                    nan = 0x7FC00001
                    u = (nan << 1) ^ (nan >> 31)
                    for p in range(4):
                        block[pos + 1 + p * K * C] = (u >> (8 * p)) & 0xFF
                    _replace_row(f, 1, zstandard.ZstdCompressor().compress(bytes(block)))
                    return
            pos += 1 + block[pos] * K * C
        raise AssertionError("no float32 record with 4-byte residuals in tier 0")

    bad("tier_nan_value.mch5", "FormatError", "NaN or infinite", edit(nan_value))

    def extra_tier(f):
        meta = _row(f, 0)
        n = int.from_bytes(meta[:4], "little")
        m = json.loads(meta[4 : 4 + n])
        m["tiers"].append({"max_error_mm": 0.01})
        text = json.dumps(m).encode()
        _replace_row(f, 0, zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text + meta[4 + n :]))

    bad("tier_frame_missing.mch5", "FormatError", "chunks, its metadata", edit(extra_tier))


def tiers_only(run, manifest):
    """The tiered vectors and future_version.mch5 alone (the others stay byte for byte)."""
    def bad(name, error, match, make):
        make(INVALID / name)
        manifest[name] = {"error": error, "match": match}

    def copy_then(fn, source):
        def make(path):
            shutil.copy(source, path)
            with h5py.File(path, "r+") as f:
                fn(f)
        return make

    future_version(bad, copy_then)
    tiered_valid(run)
    tiered_invalid(bad)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
