"""The committed test vectors: valid files decode to their expected frames, with the library and
with the independent decoder written from SPEC.md; invalid files fail with their documented error."""

import json
from pathlib import Path

import numpy as np
import pytest
import zstandard

from mocodec.codec import errors
from mocodec.formats.bvh import read_bvh
from mocodec.formats.container import FORMAT_VERSION, Archive
from mocodec.codec.metrics import shell_errors

import spec_decoder

VECTORS = Path(__file__).parent / "vectors"
VALID = sorted((VECTORS / "valid").glob("*.mch5")) + sorted(p for p in (VECTORS / "valid").iterdir() if p.is_dir())  # files, collections
MANIFEST = json.loads((VECTORS / "invalid" / "manifest.json").read_text())


def expected(path):
    return np.load(path.with_suffix("").with_suffix(".expected.npz"))


def test_vectors_exist():
    assert len(VALID) >= 4 and len(MANIFEST) >= 6
    assert any(p.is_dir() for p in VALID) and sum(n.startswith("collection_") for n in MANIFEST) >= 8  # SPEC 9


@pytest.mark.parametrize("path", VALID, ids=[p.name for p in VALID])
def test_valid_vector_decodes_to_expected_frames(path):
    exp = expected(path)
    with Archive(path) as a:
        assert a.names
        for name in a.names:
            clip = a.decode(name)
            np.testing.assert_allclose(clip.rotations * np.sign(clip.rotations[..., 3:4] + 1e-300),
                                       exp[f"{name}/rotations"] * np.sign(exp[f"{name}/rotations"][..., 3:4] + 1e-300), atol=1e-12)
            np.testing.assert_allclose(clip.translations, exp[f"{name}/translations"], atol=1e-12)


@pytest.mark.parametrize("path", VALID, ids=[p.name for p in VALID])
def test_independent_spec_decoder_agrees(path):
    ours = spec_decoder.decode_file(path)
    exp = expected(path)
    for name, (rot, tr) in ours.items():
        ref = exp[f"{name}/rotations"]
        dots = np.abs(np.einsum("tjk,tjk->tj", rot, ref))
        assert np.abs(dots - 1).max() < 1e-12
        np.testing.assert_allclose(tr, exp[f"{name}/translations"], atol=1e-12)


@pytest.mark.parametrize("path", VALID, ids=[p.name for p in VALID])
def test_valid_vector_meets_its_bound_against_its_source(path):
    with Archive(path) as a:
        for name in a.names:
            info = a.info(name)
            if info.get("kind") == "lossless":  # exact: test_lossless_vector_restores_its_sources
                continue
            src = read_bvh(VECTORS / "valid" / f"{'run30' if 'run' in name else 'walk20'}.bvh", units=info["unit"]["name"])
            if info["frame_count"] == 15:  # the shared-skeleton vector splits run30 in two halves
                src = src.frames(15, 30) if "second" in name else src.frames(0, 15)
            clip = a.decode(name)
            settings = info["config"]["settings"]
            bound = settings["max_error_mm"] if "max_error_mm" in settings else min(settings["tiers_mm"])  # tiered: the finest
            err = shell_errors(src.skeleton, src.rotations, src.translations, clip.rotations, clip.translations,
                               30.0 / src.unit.mm).max() * src.unit.mm
            assert err <= bound


@pytest.mark.parametrize("name", sorted(MANIFEST), ids=sorted(MANIFEST))
def test_invalid_vector_is_rejected(name):
    want = MANIFEST[name]
    cls = getattr(errors, want["error"])
    with pytest.raises(cls, match=want["match"]):
        with Archive(VECTORS / "invalid" / name) as a:
            for n in a.names:
                a.decode(n)
            for f in a.files:
                a.read_file(f)
    with pytest.raises(spec_decoder.SpecError if name != "truncated.mch5" and name != "not_hdf5.mch5" else OSError):
        try:
            spec_decoder.decode_file(VECTORS / "invalid" / name)
        except (KeyError, ValueError, TypeError, IndexError, AttributeError, zstandard.ZstdError) as e:
            raise spec_decoder.SpecError(str(e)) from None  # the minimal decoder's own ways of refusing


LOSSLESS = sorted((VECTORS / "valid").glob("lossless_*.mch5"))


@pytest.mark.parametrize("path", LOSSLESS, ids=[p.name for p in LOSSLESS])
def test_lossless_vector_restores_its_sources(path):
    """Byte for byte, with the library and with the decoder written from SPEC.md; its clips'
    motion is what the readers give for the source files."""
    from mocodec.formats.load import load_clip

    assert LOSSLESS
    with Archive(path) as a:
        assert a.files
        ours = {f: a.read_file(f) for f in a.files}
        clips = {n: a.decode(n) for n in a.names}
    theirs = spec_decoder.restore_files(path)
    for f, data in ours.items():
        assert data == (VECTORS / "valid" / f).read_bytes() == theirs[f]
    for name, clip in clips.items():
        ref = load_clip(VECTORS / "valid" / f"{name}{'.bvh' if (VECTORS / 'valid' / f'{name}.bvh').exists() else '.amc'}")
        np.testing.assert_array_equal(clip.rotations, ref.rotations)
        np.testing.assert_array_equal(clip.translations, ref.translations)


def test_format_version_is_what_the_spec_says():
    text = (Path(__file__).parents[1] / "SPEC.md").read_text()
    assert f"**Format version {FORMAT_VERSION}.**" in text
    assert f"| {FORMAT_VERSION} |" in text


@pytest.mark.parametrize("name", ["run30_default.mch5", "archive_dictionary.mch5", "lossless_bvh.mch5"])
def test_a_flipped_byte_is_reported_never_decoded_into_other_motion(name, tmp_path):
    src = VECTORS / "valid" / name
    data, exp = src.read_bytes(), expected(src)
    outcomes = {"rejected": 0, "same motion": 0}
    for pos in range(0, len(data), 5):
        bad = bytearray(data)
        bad[pos] ^= 0x10
        path = tmp_path / "flipped.mch5"
        path.write_bytes(bytes(bad))
        try:
            with Archive(path) as a:
                decoded = {n: a.decode(n) for n in a.names}
                files = {f: a.read_file(f) for f in a.files}
        except errors.FormatError:  # CorruptDataError among them: a clear error, nothing decoded
            outcomes["rejected"] += 1
            continue
        for f, got in files.items():
            assert got == (VECTORS / "valid" / f).read_bytes()
        assert sorted(decoded) == sorted({k.split("/")[0] for k in exp.files})
        for n, clip in decoded.items():
            np.testing.assert_array_equal(clip.rotations, exp[f"{n}/rotations"])
            np.testing.assert_array_equal(clip.translations, exp[f"{n}/translations"])
        outcomes["same motion"] += 1
    assert outcomes["rejected"] > 0.9 * len(data) / 5


def test_files_use_only_hdf5_1_10_structures(tmp_path):
    """SPEC.md promises readers with libhdf5 1.10: the writer pins its format bounds to 1.10, so
    a newer libhdf5 cannot slip in a superblock (or object) version that 1.10 does not read."""
    from mocodec.formats.bvh import read_bvh as load
    from mocodec.codec.encoder import encode
    from mocodec.formats.container import write_archive

    out = tmp_path / "fresh.mch5"
    write_archive(out, [encode(load(VECTORS / "valid" / "run30.bvh"))])
    for path in [out, *(p for v in VALID for p in (sorted(v.glob("*.mch5")) if v.is_dir() else [v]))]:
        head = path.read_bytes()[:9]
        assert head[:8] == b"\x89HDF\r\n\x1a\n" and head[8] <= 3  # superblock version 3 is 1.10's


def test_tiered_vector_decodes_each_tier():
    """SPEC 10: every tier of the tiered vector, by the library and by the independent decoder,
    is its expected frames and holds its own bound against the source."""
    path = VECTORS / "valid" / "tiers_run30.mch5"
    exp = expected(path)
    with Archive(path) as a:
        (name,) = a.names
        bounds = a.tiers(name)
        unit = a.info(name)["unit"]["name"]
        clips = [a.decode(name, tier=k) for k in range(len(bounds))]
    assert bounds == [10.0, 1.0, 0.1]
    src = read_bvh(VECTORS / "valid" / "run30.bvh", units=unit)
    for k, (bound, clip) in enumerate(zip(bounds, clips)):
        np.testing.assert_allclose(clip.rotations, exp[f"{name}/tier{k}/rotations"], atol=1e-12)
        np.testing.assert_allclose(clip.translations, exp[f"{name}/tier{k}/translations"], atol=1e-12)
        rot, tr = spec_decoder.decode_file(path, tier=k)[name]
        assert np.abs(np.abs(np.einsum("tjk,tjk->tj", rot, clip.rotations)) - 1).max() < 1e-12
        np.testing.assert_allclose(tr, clip.translations, atol=1e-12)
        err = shell_errors(src.skeleton, src.rotations, src.translations, clip.rotations, clip.translations,
                           30.0 / src.unit.mm).max() * src.unit.mm
        assert err <= bound * (1 + 1e-6)
