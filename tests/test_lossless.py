"""Lossless mode (issue 14): every real file back byte for byte, odd files too, and the motion
of a lossless clip is what the readers give."""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest
import zstandard

from conftest import DATA
from crafted import GOOD_BVH
from mocodec.codec import lossless as coder
from mocodec.codec.decimal import FIXED, GENERAL, STRIP, Columns
from mocodec.codec.errors import CorruptDataError, FormatError, InvalidParameterError
from mocodec.formats import lossless as lf
from mocodec.formats import lossless_text as lt
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip
from mocodec.tools.cli import main

import spec_decoder

SOURCES = sorted(p for p in DATA.rglob("*") if p.suffix.lower() in (".bvh", ".amc", ".asf")) if DATA.exists() else []
# Every dev file restores byte for byte: by default a sample (the two smallest and the largest
# BVH/AMC of each set, and its smallest ASF); all of them with MOCODEC_FULL_DATA=1, and under
# CI=true (about 25 s of CPU: it fits CI's budget). `-m full_data` selects the rest alone.
FULL_DATA = os.environ.get("MOCODEC_FULL_DATA") == "1" or os.environ.get("CI") == "true"


def _sample(paths: list) -> set:
    out = set()
    for top in {p.relative_to(DATA).parts[0] for p in paths}:
        mine = sorted((p for p in paths if p.relative_to(DATA).parts[0] == top), key=lambda p: (p.stat().st_size, p))
        clips = [p for p in mine if p.suffix.lower() != ".asf"]
        out.update(clips[:2] + clips[-1:] + [p for p in mine if p.suffix.lower() == ".asf"][:1])
    return out


SAMPLE = _sample(SOURCES)


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def roundtrip(data: bytes, kind: str, chunk_frames: int = 256) -> lf.Stored:
    stored = lf.store(data, kind, chunk_frames)
    assert sha(lf.restore(stored)) == sha(data)
    return stored


# -- every real file ---------------------------------------------------------------------------


@pytest.mark.skipif(not SOURCES, reason=f"no dev data at {DATA}")
@pytest.mark.parametrize("path", [p if p in SAMPLE else pytest.param(p, marks=[pytest.mark.full_data, pytest.mark.skipif(
    not FULL_DATA, reason="the rest of the dev files: MOCODEC_FULL_DATA=1 (CI runs them)")]) for p in SOURCES],
    ids=[str(p.relative_to(DATA)) for p in SOURCES])
def test_every_dev_file_restores_byte_for_byte(path):
    data = path.read_bytes()
    stored = roundtrip(data, lt.kind_of(path.name))
    if path.suffix.lower() != ".asf":
        assert stored.columns is not None, "a real BVH or AMC file is modelled, not kept whole as text"
        assert stored.nbytes() < 0.3 * len(data)


@pytest.mark.skipif(not SOURCES, reason=f"no dev data at {DATA}")
def test_archive_restores_a_set_and_its_clips_decode_as_the_readers_read_them(tmp_path):
    folder = DATA / "cmu_asfamc" / "usc_csci520_starter"
    bvh = DATA / "cmu_bvh" / "131_01.bvh"
    out = tmp_path / "set.mch5"
    assert main(["encode", str(folder), str(bvh), str(out), "--lossless"]) == 0
    assert main(["restore", str(out), str(tmp_path / "back")]) == 0
    sources = sorted(folder.glob("*")) + [bvh]
    sources = [p for p in sources if p.suffix.lower() in (".amc", ".asf", ".bvh")]
    names = lf.relative_names(sources)
    for p, n in zip(sources, names):
        assert sha((tmp_path / "back" / n).read_bytes()) == sha(p.read_bytes()), n
    with Archive(out) as a:
        assert sorted(a.files) == sorted(names)
        for p in sources:
            if p.suffix.lower() == ".asf":
                continue
            name = p.stem
            clip, ref = a.decode(name), load_clip(p)
            np.testing.assert_array_equal(clip.rotations, ref.rotations)
            np.testing.assert_array_equal(clip.translations, ref.translations)
            assert clip.frame_time == ref.frame_time and clip.unit == ref.unit
            lo, hi = ref.frame_count // 3, ref.frame_count - 5
            part = a.decode(name, lo, hi)  # across chunk boundaries, from those chunks only
            np.testing.assert_array_equal(part.rotations * np.sign(part.rotations[:1, :, 3:] * ref.rotations[lo : lo + 1, :, 3:]),
                                          ref.rotations[lo:hi])
            rot, tr = a.pose(name, 1.0)
            assert rot.shape == (ref.joint_count, 4) and np.isfinite(tr).all()
        assert a.info("131_01")["kind"] == "lossless"
        # the skeleton of the AMCs sharing an ASF is stored once, and each ASF once
        assert sum(f.endswith(".asf") for f in a.files) == 4


@pytest.mark.skipif(not SOURCES, reason=f"no dev data at {DATA}")
def test_jobs_do_not_change_the_file(tmp_path):
    folder = DATA / "cmu_asfamc" / "usc_csci520_starter"
    one, two = tmp_path / "one.mch5", tmp_path / "two.mch5"
    assert main(["encode", str(folder), str(one), "--lossless", "--jobs", "1"]) == 0
    assert main(["encode", str(folder), str(two), "--lossless", "--jobs", "2"]) == 0
    assert one.read_bytes() == two.read_bytes()


@pytest.mark.skipif(not SOURCES, reason=f"no dev data at {DATA}")
def test_a_lossless_collection_grows_decodes_and_restores(tmp_path, capsys):
    amc = DATA / "cmu_asfamc" / "usc_csci520_starter"
    bvh = tmp_path / "bvh"
    bvh.mkdir()
    for name in ("131_01.bvh", "131_02.bvh"):
        (bvh / name).write_bytes((DATA / "cmu_bvh" / name).read_bytes())
    coll = tmp_path / "coll"
    assert main(["encode", str(amc), "--lossless", "--into", str(coll), "--shard-clips", "3"]) == 0
    assert main(["encode", str(bvh), "--lossless", "--into", str(coll)]) == 0
    with Archive(coll) as a:
        assert [s.file for s in a.shards] == [f"shard-{i:06d}.mch5" for i in range(3)]  # 4 AMCs by 3, then 2 BVHs
        assert [len(s.clips) for s in a.shards] == [3, 1, 2]
        assert len(a.files) == 10 and sum(f.endswith(".asf") for f in a.files) == 4
        ref = load_clip(bvh / "131_02.bvh")
        clip = a.decode("131_02")
        np.testing.assert_array_equal(clip.rotations, ref.rotations)
        assert a.info("09_06-run")["kind"] == "lossless"
        np.testing.assert_array_equal(a.keyframes("131_02"), np.arange(ref.frame_count))  # every frame kept exactly
    capsys.readouterr()
    assert main(["info", str(coll)]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    with Archive(coll) as a:
        assert a.text_bytes > 0 and f"{a.text_bytes:,} text files" in head and "10 source file(s) kept" in head
    back = tmp_path / "back"
    assert main(["restore", str(coll), str(back)]) == 0
    sources = [p for p in sorted(amc.glob("*")) if p.suffix in (".amc", ".asf")]
    for p, n in zip(sources, lf.relative_names(sources)):
        assert (back / n).read_bytes() == p.read_bytes(), n
    for name in ("131_01.bvh", "131_02.bvh"):
        assert (back / name).read_bytes() == (bvh / name).read_bytes()
    # a stored path or clip name is unique in a collection; the collection is left as it was
    index = (coll / "index.mcc").read_bytes()
    capsys.readouterr()
    assert main(["encode", str(bvh), "--lossless", "--into", str(coll)]) == 1
    assert "already stores a file '131_01.bvh'" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "sub").mkdir()
    (other / "sub" / "131_01.bvh").write_bytes((bvh / "131_01.bvh").read_bytes())  # stored as sub/131_01.bvh
    (other / "x.bvh").write_bytes(b"")
    assert main(["encode", str(other), "--lossless", "--into", str(coll)]) == 1
    assert "already holds a clip named '131_01'" in capsys.readouterr().err
    assert (coll / "index.mcc").read_bytes() == index and len(list(coll.glob("*.mch5"))) == 3
    assert main(["encode", str(bvh), str(tmp_path / "x.mch5"), "--lossless", "--resume"]) == 1
    assert "--resume does not apply to --lossless" in capsys.readouterr().err


def test_the_spec_decoder_restores_a_lossless_collection(tmp_path):
    vectors = Path(__file__).parent / "vectors" / "valid"
    sources = [vectors / n for n in ("lossless_run.amc", "lossless_run.asf", "lossless_walk.bvh")]
    coll = tmp_path / "coll"
    assert main(["encode", *map(str, sources), "--lossless", "--into", str(coll), "--shard-clips", "1"]) == 0
    theirs = spec_decoder.restore_files(coll)  # the decoder written from SPEC.md alone
    assert theirs == {p.name: p.read_bytes() for p in sources}
    assert len(list(coll.glob("shard-*.mch5"))) == 2  # the ASF joins its AMC's shard
    assert main(["encode", str(sources[1]), "--lossless", "--into", str(tmp_path / "asf_only")]) == 1
    assert not (tmp_path / "asf_only").exists()


@pytest.mark.skipif(not SOURCES, reason=f"no dev data at {DATA}")
@pytest.mark.parametrize("rel", ["bandai_namco/dataset-1_bow_angry_001.bvh", "hdm05/amc/HDM_bd_kickLFront1Reps_001_120.amc",
                                 "xia_style/dme_blender_example.bvh", "cmu_bvh/scaled_131_03.bvh"])
def test_lossless_clip_motion_is_the_readers(rel, tmp_path):
    path = DATA / rel
    enc = lf.encode_source(path, path.name)
    assert isinstance(enc, lf.LosslessClip)
    out = tmp_path / "one.mch5"
    write_archive(out, [enc])
    with Archive(out) as a:
        clip = a.decode(a.names[0])
        assert a.read_file(path.name) == path.read_bytes()
    ref = load_clip(path)
    np.testing.assert_array_equal(clip.rotations, ref.rotations)
    np.testing.assert_array_equal(clip.translations, ref.translations)


# -- odd files -----------------------------------------------------------------------------------

HEADER = GOOD_BVH[: GOOD_BVH.index("MOTION\n") + 7].encode()  # two joints, an end site


def bvh(frames: list, nl: bytes = b"\n", frame_time: bytes = b".0083333") -> bytes:
    body = nl.join(frames)
    return HEADER + b"Frames: " + str(len(frames)).encode() + nl + b"Frame Time: " + frame_time + nl + body + nl


def rows(n: int, fmt: str, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    v = np.cumsum(rng.normal(0, 3, (n, 9)), axis=0)
    return [" ".join(fmt % x for x in r).encode() for r in v]


ODD = {
    "fixed4": bvh(rows(40, "%.4f")),
    "general6": bvh(rows(40, "%g")),
    "general_exponents": bvh([b"1e-05 -2.5E+07 3.3e-300 0 -0 1 2 3 4", b"5.1072e-06 -5.51765e-07 1 2 3 4 5 6 7"] * 3),
    "msvc_exponents": bvh([b"3.97569e-015 1.51076e-014 1 2 3 4 5 6 7"] * 4),
    "mixed_precision": bvh([b"1.5 2.25 3.125 4.0625 5 6 7 8 9", b"1.50 2.2 3 4.00000001 5 6 7 8 9"] * 5),
    "minus_zero": bvh([b"-0.0000 0.0000 -0 0 -0.0 0.0 -0. .0 -.0"] * 3),
    "crlf": bvh(rows(20, "%.6f"), nl=b"\r\n"),
    "mixed_crlf": bvh(rows(10, "%.4f")).replace(b"\n", b"\r\n", 7),
    "tabs_and_spaces": bvh([r.replace(b" ", b"\t", 2).replace(b" ", b"  ", 1) for r in rows(12, "%.3f")]),
    "trailing_space": bvh([r + b" " for r in rows(12, "%.4f")]),
    "no_final_newline": bvh(rows(8, "%.4f"))[:-1],
    "blank_lines_and_comments": bvh(rows(6, "%.4f") + [b"", b"# a comment 1 2 3"] + rows(6, "%.4f", 1)),
    "trailing_garbage": bvh(rows(8, "%.4f")) + b"garbage after the frames \x00\xff\n1 2 3\n",
    "huge_numbers": bvh([b"123456789012345678901234567890 1e400 -1e-400 99999999999999999 0.000000000000000001 1 2 3 4"] * 2),
    "odd_tokens": bvh([b"+5 1.#QNAN nan inf -inf 0x1F 1,5 5. .5"] * 3),
    "leading_zeros": bvh([b"007 00.5 -01.25 0.50 1 2 3 4 5"] * 3),
    "wrong_count": bvh(rows(5, "%.4f") + [b"1 2 3"] + rows(5, "%.4f", 2)),
    "euler_wraps": bvh([(" ".join(["%.4f" % (((i * 37) % 360) - 180)] * 9)).encode() for i in range(60)]),
    "latin1_and_bom": b"\xef\xbb\xbf" + bvh(rows(5, "%.4f")).replace(b"Hips", b"H\xe9ps"),
    "header_only": HEADER,
    "empty": b"",
    "binary": bytes(range(256)) * 4,
    "numbers_only": b"1 2 3\n4 5 6\n",
    "long_lines": bvh([b" ".join([b"1.0"] * 5000)] * 3),
}


@pytest.mark.parametrize("name", sorted(ODD))
@pytest.mark.parametrize("kind", ["bvh", "amc", "text"])
def test_odd_files_restore_exactly(name, kind):
    roundtrip(ODD[name], kind, chunk_frames=8)


AMC = (b"#!OML:ASF F:\\VICON\\USERDATA\\INSTALL\\rory3\\rory3.ASF\r\n:FULLY-SPECIFIED\r\n:DEGREES\r\n"
       + b"".join(b"%d\nroot 1.5 2.25 -3 0.5 10.1234 -20\r\nlfemur %g %g %g\r\nltibia %g\r\n" % (i + 1, i * 0.1, -i * 1e-6, 3.25, i)
                  for i in range(30)))


@pytest.mark.parametrize("edit", ["none", "bone_order", "missing_bone", "comment", "blank", "cut_short"])
def test_odd_amc_restores_exactly(edit):
    data = AMC
    if edit == "bone_order":
        data = data.replace(b"lfemur 1", b"ltibia 9\r\nlfemur 1", 1)
    elif edit == "missing_bone":
        data = data.replace(b"ltibia 5\r\n", b"", 1)
    elif edit == "comment":
        data = data.replace(b"\n7\n", b"\n# half way\n7\n")
    elif edit == "blank":
        data = data.replace(b"\n9\n", b"\n\n\n9\n")
    elif edit == "cut_short":
        data = data[: len(data) - 17]
    stored = roundtrip(data, "amc", chunk_frames=4)
    assert stored.columns is not None


def test_mutated_real_files_restore_exactly():
    """A real BVH and AMC file with random bytes inserted, deleted and changed, 60 times."""
    rng = np.random.default_rng(14)
    seeds = [bvh(rows(30, "%.4f")), AMC]
    for i in range(60):
        data = bytearray(seeds[i % 2])
        for _ in range(int(rng.integers(1, 8))):
            at = int(rng.integers(0, len(data)))
            op = rng.integers(0, 3)
            if op == 0:
                data[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 4)), dtype=np.uint8))
            elif op == 1:
                del data[at : at + int(rng.integers(1, 6))]
            else:
                data[at] = int(rng.choice(list(b"0123456789.-+eE \t\r\n#x")))
        roundtrip(bytes(data), ["bvh", "amc"][i % 2], chunk_frames=int(rng.integers(1, 40)))


def test_numbers_are_kept_in_their_styles():
    fixed = [b"-33.8986", b"0.0000", b"-0.0000", b"12.5000", b"7.1250"]
    strip = [b"12.313", b"0.0", b"10.02", b"-7.125", b"3.5"]
    general = [b"5.1072e-06", b"127.659", b"-0", b"1.1514", b"0.00297714"]
    frames = [b" ".join([fixed[i], strip[i], general[i]] * 3) for i in range(5)] * 4
    model = lt.split(bvh(frames), "bvh")
    assert model.tok_idx.size == 0 and model.gap_idx.size == 0
    assert list(model.columns.style[:3]) == [FIXED, STRIP, GENERAL]
    assert list(model.columns.digits[:3]) == [4, 3, 6] and model.columns.least[1] == 1  # decimals 1 to 3; 6 significant


# -- the chunk coder -------------------------------------------------------------------------------


def columns(C: int, style=FIXED, digits=4, scale=4) -> Columns:
    return Columns.of(style=[style] * C, digits=[digits] * C, least=[digits if style == FIXED else 0] * C, scale=[scale] * C,
                      lead=[1] * C, expw=[2] * C, upper=[0] * C)


@pytest.mark.parametrize("seed", range(6))
def test_chunk_coder_roundtrips_integers(seed):
    rng = np.random.default_rng(seed)
    L, C = int(rng.integers(1, 300)), int(rng.integers(1, 12))
    t = np.arange(L)[:, None]
    main = (rng.normal(0, 10 ** rng.uniform(0, 6, C), (L, C)).cumsum(axis=0) * (rng.random(C) < 0.8)).astype(np.int64)
    main[:, 0] = 1_800_000 * np.sin(t[:, 0] / 7) // 1  # jumps by a turn: unwrapped, wrapped back
    main[:, -1] = 12345  # constant
    if C > 3:
        main[:, 2] = main[:, 1] * 3 // 2 + rng.integers(-3, 3, L)  # moves with column 1
    code = np.where(main == 0, rng.integers(0, 2, (L, C)), 0)
    chunk = coder.Chunk(main, code, np.zeros((L, C), np.int64), np.array([0, L * C - 1]) if L * C > 1 else np.array([0]),
                        [b"+5", b"1.#QNAN"][: 2 if L * C > 1 else 1], np.array([3]), [b"  \r\n"])
    cols = columns(C)
    back = coder.decode_chunk(coder.encode_chunk(chunk, cols), cols)
    for k in ("main", "code", "fine"):
        np.testing.assert_array_equal(getattr(back, k), getattr(chunk, k))
    assert back.tok_raw == chunk.tok_raw and back.gap_raw == chunk.gap_raw
    np.testing.assert_array_equal(back.tok_idx, chunk.tok_idx)


def test_chunk_coder_rejects_damage_with_corrupt_data_errors():
    rng = np.random.default_rng(3)
    model = lt.split(bvh(rows(64, "%g")), "bvh")
    blob = coder.encode_chunk(lt.chunk_of(model, 0, 64), model.columns)
    frame, low = coder.split_blob(blob)
    raw = zstandard.ZstdDecompressor().decompress(frame)
    seen = 0
    for cut in list(range(0, len(raw), 7)) + [len(raw) - 1]:
        with pytest.raises(CorruptDataError):
            coder.unpack_chunk(raw[:cut], model.columns, low)
        seen += 1
    for _ in range(200):  # a changed byte: an error or other numbers, never a crash
        bad = bytearray(raw)
        bad[int(rng.integers(0, len(bad)))] ^= int(rng.integers(1, 256))
        try:
            coder.unpack_chunk(bytes(bad), model.columns, low)
        except CorruptDataError:
            pass
    with pytest.raises(CorruptDataError):
        coder.decode_chunk(blob[:-1] if low else blob[:10], model.columns)
    assert seen > 10


# -- names and the restore command ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["../x.bvh", "/etc/passwd", "a/../../b", "C:x", "a\\b", "", "a//b", ".", "x/./y", "nul.bvh",
                                  "a\x00b", "trailing.", "con", "x/aux.txt"])
def test_unsafe_stored_names_are_refused(name):
    with pytest.raises(CorruptDataError):
        lf.check_relative(name)


def test_safe_names_and_relative_names(tmp_path):
    assert str(lf.check_relative("hdm05/amc/HDM_bd_kick_001_120.amc")) == "hdm05/amc/HDM_bd_kick_001_120.amc"
    (tmp_path / "a" / "b").mkdir(parents=True)
    paths = [tmp_path / "a" / "b" / "x.amc", tmp_path / "a" / "y.asf"]
    assert lf.relative_names(paths) == ["b/x.amc", "y.asf"]


def _archive_with_files(tmp_path, files_edit):
    """A one-file lossless archive whose catalog ``files`` is edited by ``files_edit``."""
    src = tmp_path / "x.bvh"
    src.write_bytes(ODD["fixed4"])
    out = tmp_path / "x.mch5"
    assert main(["encode", str(src), str(out), "--lossless"]) == 0
    with h5py.File(out, "r+") as f:
        raw = zstandard.ZstdDecompressor().decompress(f["frames"].attrs["catalog"].tobytes())
        n = int.from_bytes(raw[:4], "little")
        catalog = json.loads(raw[4 : 4 + n])
        files_edit(catalog["files"])
        text = json.dumps(catalog).encode()
        frame = zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text + raw[4 + n :])
        f["frames"].attrs["catalog"] = np.frombuffer(frame, dtype=np.uint8)
        f["frames"].attrs["catalog_crc32"] = np.uint64(zlib.crc32(frame))
    return out


def test_restore_refuses_a_hostile_name_and_writes_nothing(tmp_path, capsys):
    def evil(files):
        files[0]["path"] = "../../evil.bvh"

    out = _archive_with_files(tmp_path, evil)
    assert main(["restore", str(out), str(tmp_path / "back")]) == 1
    assert "not a safe relative path" in capsys.readouterr().err
    assert not (tmp_path / "back").exists() and not (tmp_path.parent / "evil.bvh").exists()


def test_restore_checks_the_sha256(tmp_path, capsys):
    def wrong(files):
        files[0]["sha256"] = "0" * 64

    out = _archive_with_files(tmp_path, wrong)
    assert main(["restore", str(out), str(tmp_path / "back")]) == 1
    assert "sha256 mismatch" in capsys.readouterr().err
    assert not (tmp_path / "back" / "x.bvh").exists()


def test_restore_never_overwrites_and_restores_one_file(tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    (src / "a.bvh").write_bytes(ODD["general6"])
    (src / "b.bvh").write_bytes(ODD["crlf"])
    out = tmp_path / "ab.mch5"
    assert main(["encode", str(src), str(out), "--lossless"]) == 0
    back = tmp_path / "back"
    assert main(["restore", str(out), str(back), "--only", "b.bvh"]) == 0
    assert (back / "b.bvh").read_bytes() == ODD["crlf"] and not (back / "a.bvh").exists()
    (back / "a.bvh").write_bytes(b"mine")
    assert main(["restore", str(out), str(back)]) == 1
    assert "already exists" in capsys.readouterr().err
    assert (back / "a.bvh").read_bytes() == b"mine"


def test_restore_of_a_lossy_archive_says_so(tmp_path, capsys):
    from mocodec.codec.encoder import encode

    out = tmp_path / "lossy.mch5"
    write_archive(out, [encode(load_clip(Path(__file__).parent / "vectors" / "valid" / "run30.bvh"))])
    assert main(["restore", str(out), str(tmp_path / "back")]) == 1
    assert "not written with encode --lossless" in capsys.readouterr().err


def test_lossy_options_do_not_apply_to_lossless(tmp_path, capsys):
    src = tmp_path / "a.bvh"
    src.write_bytes(ODD["fixed4"])
    assert main(["encode", str(src), str(tmp_path / "a.mch5"), "--lossless", "--max-error", "1mm"]) == 1
    assert "does not apply to --lossless" in capsys.readouterr().err


def test_a_file_that_is_not_a_clip_is_kept_as_text(tmp_path):
    src = tmp_path / "odd.bvh"
    src.write_bytes(ODD["wrong_count"])
    enc = lf.encode_source(src, "odd.bvh")
    assert isinstance(enc, lf.TextFile) and "kept as text" in enc.note
    out = tmp_path / "odd.mch5"
    write_archive(out, [], texts=[enc])
    with Archive(out) as a:
        assert a.names == [] and a.read_file("odd.bvh") == ODD["wrong_count"]


def test_lossy_only_files_keep_format_version_1(tmp_path):
    from mocodec.codec.encoder import encode

    out = tmp_path / "lossy.mch5"
    write_archive(out, [encode(load_clip(Path(__file__).parent / "vectors" / "valid" / "run30.bvh"))])
    with h5py.File(out, "r") as f:
        assert int(f.attrs["format_version"]) == 1
    src = tmp_path / "a.bvh"
    src.write_bytes(ODD["fixed4"])
    assert main(["encode", str(src), str(tmp_path / "a.mch5"), "--lossless"]) == 0
    with h5py.File(tmp_path / "a.mch5", "r") as f:
        assert int(f.attrs["format_version"]) == 2


def test_frame_rows_must_not_be_claimed_twice(tmp_path):
    def twice(files):
        files.append({"path": "y.bvh", "clip": files[0]["clip"]})
        files.append({"path": "z.bvh", "row": 0})

    out = _archive_with_files(tmp_path, twice)
    with pytest.raises(FormatError, match="row of no clip"):
        Archive(out)
