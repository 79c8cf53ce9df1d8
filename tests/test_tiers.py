"""Tiered clips (SPEC 10): each tier's bound on its own, the file round trip, reading only the
tiers asked for, key records as bytes (every predictor), and the errors of bad tier requests."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from conftest import DATA
from mocodec.codec.encoder import encode
from mocodec.codec.engine import engine_error
from mocodec.codec.errors import FormatError, InvalidParameterError
from mocodec.codec.keystream import (FLOAT32, NORMALIZED_INT16, ROTATION, TRANSLATION, KeyRecord, KeySet,
                                     pack_records, unpack_records)
from mocodec.codec.tiers import build_tiers, encode_tiers, parse_tiers
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

import spec_decoder

BANDAI = DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
needs_data = pytest.mark.skipif(not BANDAI.exists(), reason=f"no dev clips at {DATA}")
BOUNDS = (10.0, 1.0, 0.1)


@pytest.fixture(scope="module")
def walk():
    return load_clip(BANDAI).frames(0, 120)


@pytest.fixture(scope="module")
def tiered(walk, tmp_path_factory):
    enc = encode_tiers(walk, BOUNDS)
    path = tmp_path_factory.mktemp("tiers") / "walk.mch5"
    write_archive(path, [enc])
    return enc, path


@needs_data
def test_each_tier_holds_its_own_bound_at_every_frame(walk, tiered):
    enc, _ = tiered
    tiers = enc.tiers
    assert [t.max_error_mm for t in tiers.tiers] == list(BOUNDS)
    counts = [t.key_count for t in tiers.tiers]
    assert counts == sorted(counts) and counts[0] < counts[-1]  # refinements add keys
    for k, t in enumerate(tiers.tiers):
        rot, tr = tiers.keyset(k).poses(np.arange(walk.frame_count) / walk.fps)
        err = engine_error(walk, rot, tr)
        assert err.max() <= t.max_error_mm
        assert err.max() == pytest.approx(t.reached_mm, rel=1e-9)
        if k:  # a coarser tier alone does not hold the finer bound: the refinement is needed
            rot0, tr0 = tiers.keyset(k - 1).poses(np.arange(walk.frame_count) / walk.fps)
            assert engine_error(walk, rot0, tr0).max() > t.max_error_mm


@needs_data
def test_a_tier_never_sends_a_key_twice(tiered):
    enc, _ = tiered
    seen = {}
    for t in enc.tiers.tiers:
        for r in t.records:
            for f in r.frames.tolist():
                # a key comes back only to replace a normalized short by a float32 value
                if (r.joint, r.channel, f) in seen:
                    assert seen[(r.joint, r.channel, f)] == NORMALIZED_INT16 and r.encoding == FLOAT32
                seen[(r.joint, r.channel, f)] = r.encoding


@needs_data
def test_the_file_decodes_each_tier_within_its_bound_reading_only_its_frames(walk, tiered, monkeypatch):
    enc, path = tiered
    with h5py.File(path) as f:
        assert int(f.attrs["format_version"]) == 3
    rows = []
    real = Archive._frame

    def spy(self, name, row, block=None):
        rows.append(row)
        return real(self, name, row, block)

    monkeypatch.setattr(Archive, "_frame", spy)
    with Archive(path) as a:
        name = a.names[0]
        assert a.tiers(name) == list(BOUNDS)
        info = a.info(name)
        assert info["chunk_count"] == 3 and info["max_error_mm"] <= 0.1
        for k, bound in enumerate(BOUNDS):
            rows.clear()
            clip = a.decode(name, tier=k)
            assert sorted(set(rows)) == list(range(1, k + 2))  # tiers 0..k (the metadata was read by info)
            err = engine_error(walk, clip.rotations, clip.translations * clip.unit.metres)
            assert err.max() <= bound * (1 + 1e-6)  # rotations renormalised: rounding only
            rot, tr = a.pose(name, 0.5, tier=k)
            want = enc.tiers.keyset(k).pose(0.5)
            np.testing.assert_array_equal(rot, want[0])
            np.testing.assert_allclose(tr * walk.unit.metres, want[1], rtol=1e-12)
        part = a.decode(name, 10, 20, tier=1)
        np.testing.assert_array_equal(part.rotations, a.decode(name, tier=1).rotations[10:20])
    monkeypatch.undo()
    for k in range(3):  # the independent decoder, from SPEC.md
        rot, tr = spec_decoder.decode_file(path, tier=k)[name]
        with Archive(path) as a:
            clip = a.decode(name, tier=k)
        assert np.abs(np.abs(np.einsum("tjk,tjk->tj", rot, clip.rotations)) - 1).max() < 1e-9
        np.testing.assert_allclose(tr, clip.translations, atol=1e-9)


@needs_data
def test_tier_requests_that_do_not_fit_are_refused(walk, tiered, tmp_path):
    _, path = tiered
    with Archive(path) as a:
        name = a.names[0]
        with pytest.raises(InvalidParameterError, match="no tier 3; it has tiers 0: 10 mm, 1: 1 mm, 2: 0.1 mm"):
            a.decode(name, tier=3)
    plain = tmp_path / "plain.mch5"
    write_archive(plain, [encode(walk.frames(0, 20))])
    with h5py.File(plain) as f:
        assert int(f.attrs["format_version"]) == 1  # no tiered clip: readable by version-1 decoders
    with Archive(plain) as a:
        assert a.tiers(a.names[0]) is None
        with pytest.raises(InvalidParameterError, match="has no tiers"):
            a.decode(a.names[0], tier=0)


@pytest.mark.parametrize("bounds, match", [([], "give 1 to 16"), (["x"], "must be numbers"), ([1, 1], "must differ"),
                                           ([0], "positive"), ([float("nan")], "positive"), (list(range(1, 18)), "1 to 16")])
def test_parse_tiers_refuses(bounds, match):
    with pytest.raises(InvalidParameterError, match=match):
        parse_tiers(bounds)


def test_parse_tiers_orders_coarse_first():
    assert parse_tiers([0.1, 10, 1]) == (10.0, 1.0, 0.1)


# -- key records as bytes ---------------------------------------------------------------------------

def _header(J=3):
    from mocodec.codec.keystream import KeyHeader
    return KeyHeader(tuple(f"j{i}" for i in range(J)), np.arange(-1, J - 1), np.tile([0.0, 0, 0, 1], (J, 1)),
                     np.zeros((J, 3)), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), 30.0, 30.0, 200)


def _unit(rng, n):
    q = rng.normal(size=(n, 4))
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32)


def test_records_round_trip_with_every_predictor():
    rng = np.random.default_rng(1)
    h = _header()
    base = [KeyRecord(0, ROTATION, FLOAT32, np.array([0, 10, 20, 199]), _unit(rng, 4)),
            KeyRecord(1, TRANSLATION, FLOAT32, np.array([0, 5, 50]), rng.normal(size=(3, 3)).astype(np.float32)),
            KeyRecord(2, ROTATION, NORMALIZED_INT16, np.array([3, 4]),
                      np.rint(_unit(rng, 2).astype(np.float64) * 32767).astype(np.int16))]
    block = pack_records(base)
    held = KeySet(h)
    back = unpack_records(block, 3, 200, "block 0", held)
    for a, b in zip(base, back):
        assert (a.joint, a.channel, a.encoding) == (b.joint, b.channel, b.encoding)
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_array_equal(a.values, b.values)
    held.apply(back)
    # refinements: keys between held keys (predictor 1 wins), after them (predictor 2 can), a replaced key
    frames = np.array([1, 2, 11, 15, 21, 100])
    q = held.poses(frames / 30.0)[0][:, 0].astype(np.float32)
    refine = [KeyRecord(0, ROTATION, FLOAT32, frames, q),
              KeyRecord(1, TRANSLATION, FLOAT32, np.array([51, 52, 53]), np.full((3, 3), 0.25, np.float32)),
              KeyRecord(2, ROTATION, FLOAT32, np.array([4]), _unit(rng, 1))]
    block2 = pack_records(refine, held)
    predictors = [block2[4 + 4]]  # the first record's predictor byte
    assert predictors[0] in (1, 2)
    back2 = unpack_records(block2, 3, 200, "block 1", held)
    for a, b in zip(refine, back2):
        np.testing.assert_array_equal(a.values, b.values)
    held.apply(back2)
    f, v = held.channel(2, ROTATION)
    np.testing.assert_array_equal(f, [3, 4])
    np.testing.assert_array_equal(v[1], refine[2].values[0])  # the float32 key replaced the short
    # a refining block cannot be read without the keys it was predicted from
    with pytest.raises(FormatError, match="holds no keys"):
        unpack_records(block2, 3, 200, "block 1", KeySet(h))


@pytest.mark.parametrize("cut, match", [(2, "shorter than"), (10, "ends inside the record"), (-1, "malformed planes")])
def test_truncated_records_are_refused(cut, match):
    rng = np.random.default_rng(2)
    block = pack_records([KeyRecord(0, ROTATION, FLOAT32, np.array([0, 7]), _unit(rng, 2))])
    with pytest.raises(FormatError, match=match):
        unpack_records(block[:cut], 3, 200)
    with pytest.raises(FormatError, match="bytes past its last record"):
        unpack_records(block + b"\0", 3, 200)
    with pytest.raises(FormatError, match="past the last frame"):
        unpack_records(block, 3, 7)


# -- the commands: encode --tiers, decode --tier, export --tier -------------------------------------

@needs_data
def test_encode_tiers_then_decode_and_export_a_tier(walk, tmp_path, capsys):
    import json

    from mocodec.formats.bvh import read_bvh
    from mocodec.formats.gltf import read_gltf
    from mocodec.tools.cli import main

    src = tmp_path / "walk.bvh"
    from mocodec.formats.bvh import write_bvh
    write_bvh(walk.frames(0, 60), src)
    source = read_bvh(src, units=walk.unit.name)
    out = tmp_path / "t.mch5"
    assert main(["encode", "--tiers", "10mm,1cm,1mm", str(src), str(out)]) == 1  # 10mm and 1cm are one bound
    assert "must differ" in capsys.readouterr().err
    assert main(["encode", "--tiers", "0.1mm,10mm,1mm", "--jobs", "1", "--units", walk.unit.name, str(src), str(out), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["clips"][0]
    assert [t["max_error_mm"] for t in row["tiers"]] == [10.0, 1.0, 0.1] and row["max_error_mm"] <= 0.1
    assert main(["info", str(out)]) == 0
    assert "engine keyframes in 3 tiers (0: 10 mm" in capsys.readouterr().out
    for k, bound in enumerate((10.0, 1.0, 0.1)):
        bvh = tmp_path / f"tier{k}.bvh"
        assert main(["decode", str(out), str(bvh), "--tier", str(k)]) == 0
        back = read_bvh(bvh, units=walk.unit.name)
        # BVH text rounds angles to 1e-6 degrees: a few nanometres on top of the tier's bound
        rot, tr = back.rotations, back.translations * back.unit.metres
        assert engine_error(source, rot, tr).max() <= bound + 1e-3
    capsys.readouterr()
    glb = tmp_path / "tier1.glb"
    assert main(["export", str(out), str(glb), "--tier", "1", "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    with Archive(out) as a:
        keys = a.keyset(a.names[0], 1)
    assert exported["keys"] == keys.key_count and exported["reached_mm"] <= 1.0
    doc, _ = read_gltf(glb)
    assert doc["animations"][0]["samplers"][0]["interpolation"] == "LINEAR"
    assert main(["decode", str(out), str(tmp_path / "x.bvh"), "--tier", "3"]) == 1
    assert "no tier 3" in capsys.readouterr().err
    assert main(["export", str(src), str(tmp_path / "x.glb"), "--tier", "0"]) == 1
    assert "--tier applies to .mch5 files" in capsys.readouterr().err
    assert main(["encode", "--tiers", "1mm", "--no-residuals", str(src), str(tmp_path / "y.mch5")]) == 1
    assert "--no-residuals applies to the lattice encoding" in capsys.readouterr().err
