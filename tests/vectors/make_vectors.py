"""Write the committed test vectors (run from the repository root: python tests/vectors/make_vectors.py).

Run this only when the format changes, in the same commit as SPEC.md and FORMAT_VERSION: the
tests decode the committed files on every run, so last month's files keep decoding.
Sources are CMU clips (free to redistribute): the bundled example and CMU 131_01 (cgspeed BVH).
"""

from __future__ import annotations

import json
import shutil
import sys
import zlib
from pathlib import Path

import h5py
import numpy as np
import zstandard

from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.formats.bvh import read_bvh, write_bvh
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

HERE = Path(__file__).resolve().parent
VALID, INVALID = HERE / "valid", HERE / "invalid"
EXAMPLE = HERE.parents[1] / "tools" / "examples" / "09_06-run.amc"
DATA = HERE.parents[2] / "shared" / "data"


def source(clip, frames, path) -> object:
    write_bvh(clip.frames(0, frames), path)
    return read_bvh(path, units=clip.unit.name)


def valid(name, clips_settings, dictionary=None):
    encoded = [encode(c, s) for c, s in clips_settings]
    out = VALID / f"{name}.mch5"
    write_archive(out, encoded, dictionary=dictionary)
    expected = {}
    with Archive(out) as a:
        for n in a.names:
            d = a.decode(n)
            expected[f"{n}/rotations"] = d.rotations
            expected[f"{n}/translations"] = d.translations
    np.savez_compressed(VALID / f"{name}.expected.npz", **expected)
    return out


def main():
    run = source(load_clip(EXAMPLE), 30, VALID / "run30.bvh")
    walk = source(read_bvh(DATA / "cmu_bvh/131_01.bvh"), 20, VALID / "walk20.bvh")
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
    bad("future_version.mch5", "UnsupportedVersionError", "format version 2", copy_then(lambda f: f.attrs.modify("format_version", np.int64(2))))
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
    (INVALID / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
