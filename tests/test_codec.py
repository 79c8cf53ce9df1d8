"""The codec keeps its bound on every joint and frame of real clips; decoding, random access,
the command line, and bad input."""

import json
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocodec.codec.clip import Clip
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.errors import FormatError, InputNotFoundError, InvalidClipError, InvalidParameterError
from mocodec.codec.metrics import bound_errors, shell_errors
from mocodec.codec.skeleton import Skeleton
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip
from mocodec.tools.cli import main

from conftest import clip_params


def shell_mm(a, b, shell_mm=30.0):
    return shell_errors(a.skeleton, a.rotations, a.translations, b.rotations, b.translations, shell_mm / a.unit.mm) * a.unit.mm


def roundtrip(clip, settings, tmp_path, name="c.mch5"):
    path = tmp_path / name
    write_archive(path, [encode(clip, settings)])
    with Archive(path) as a:
        return a.decode(a.names[0]), path


@pytest.mark.parametrize("row", clip_params())
def test_default_bound_holds_on_every_joint_and_frame(row, tmp_path):
    clip = load_clip(row["file"])
    back, _ = roundtrip(clip, EncoderSettings(), tmp_path)
    err = bound_errors(clip, back)  # ACL's shell, and every joint's and end site's world position
    assert err.shell_mm.shape == (clip.frame_count, clip.joint_count)
    assert err.position_mm.shape == (clip.frame_count, clip.joint_count + clip.skeleton.end_site_parents.size)
    assert err.shell_mm.max() <= 0.1 and err.position_mm.max() <= 0.1, f"worst {err.worst()}"
    assert back.skeleton.names == clip.skeleton.names and back.frame_time == clip.frame_time


@pytest.mark.parametrize("bound", [0.01, 1.0, 10.0])
@pytest.mark.parametrize("path", ["hdm05/amc/HDM_bd_kickLFront1Reps_001_120.amc", "bandai_namco/dataset-1_run_happy_001.bvh"])
def test_other_bounds_hold_and_looser_is_smaller(data_dir, tmp_path, bound, path):
    clip = load_clip(data_dir / path)
    enc = encode(clip, EncoderSettings(max_error_mm=bound))
    write_archive(tmp_path / "a.mch5", [enc])
    with Archive(tmp_path / "a.mch5") as a:
        back = a.decode(a.names[0])
    assert shell_mm(clip, back).max() <= bound
    if bound > 0.01:
        tighter = encode(clip, EncoderSettings(max_error_mm=bound / 10))
        assert enc.size < tighter.size


@pytest.mark.parametrize("method", ["uniform", "greedy", "lri-greedy"])
def test_keyframes_only_meets_the_bound_by_placement(data_dir, tmp_path, method):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc")
    back, path = roundtrip(clip, EncoderSettings(max_error_mm=5.0, residuals=False, method=method), tmp_path)
    assert shell_mm(clip, back).max() <= 5.0
    with Archive(path) as a:
        info = a.info(a.names[0])
    assert not info["residuals"] and 2 <= info["keyframe_count"] < clip.frame_count


def test_keyframes_only_refines_where_the_selector_alone_fails(data_dir, tmp_path):
    """The encoder's placement: the selector's keys for 2 % of the frames, then keys inserted
    wherever the decoded motion breaks the bound. It holds the bound with fewer keys than the
    selector needs alone: on the walk below, 496 of 517 keys at 5 mm."""
    clip = load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")
    enc = encode(clip, EncoderSettings(max_error_mm=5.0, residuals=False))
    count = enc.meta["keyframe_count"]
    assert enc.meta["max_error_mm"] <= 5.0 and count < 0.8 * clip.frame_count
    with pytest.raises(InvalidParameterError, match="cannot meet the bound"):  # the selector's own keys, as many
        encode(clip, EncoderSettings(max_error_mm=5.0, residuals=False, keyframes=count))


def test_at_loose_bounds_the_encoder_keeps_keyframes_only_when_smaller(data_dir, tmp_path):
    squat = load_clip(data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc")  # keyframes only win here
    auto = encode(squat, EncoderSettings(max_error_mm=10.0))
    keys_only = encode(squat, EncoderSettings(max_error_mm=10.0, residuals=False))
    assert auto.meta["residuals"] is False and auto.size == keys_only.size
    clip = load_clip(data_dir / "bandai_namco/dataset-1_walk_normal_001.bvh")  # residuals win here
    auto = encode(clip, EncoderSettings(max_error_mm=10.0))
    keys_only = encode(clip, EncoderSettings(max_error_mm=10.0, residuals=False))
    assert auto.meta["residuals"] is True and auto.size < keys_only.size
    back, _ = roundtrip(clip, EncoderSettings(max_error_mm=10.0), tmp_path)
    assert shell_mm(clip, back).max() <= 10.0
    assert encode(clip, EncoderSettings()).meta["residuals"] is True  # 0.1 mm: not even tried


def test_high_effort_is_no_larger_and_keeps_the_bound(data_dir, tmp_path):
    clip = load_clip(data_dir / "bandai_namco/dataset-1_walk_normal_001.bvh")
    base = encode(clip, EncoderSettings())
    back, _ = roundtrip(clip, EncoderSettings(effort="high"), tmp_path)
    assert shell_mm(clip, back).max() <= 0.1
    assert encode(clip, EncoderSettings(effort="high")).size <= base.size * 1.01
    with pytest.raises(InvalidParameterError, match="effort"):
        EncoderSettings(effort="max")


def test_frame_range_and_pose(data_dir, tmp_path):
    clip = load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")
    back, path = roundtrip(clip, EncoderSettings(chunk_frames=64), tmp_path)
    with Archive(path) as a:
        name = a.names[0]
        assert a.info(name)["chunk_count"] >= 7
        part = a.decode(name, 100, 230)  # spans chunks
        np.testing.assert_array_equal(part.rotations, back.rotations[100:230])
        np.testing.assert_array_equal(part.translations, back.translations[100:230])
        r, t = a.pose(name, 150 / 120)
        assert np.abs(np.abs(np.einsum("jk,jk->j", r, back.rotations[150])) - 1).max() < 1e-12
        np.testing.assert_allclose(t, back.translations[150], atol=1e-12)
        r, t = a.pose(name, 191.5 / 120)  # between chunks' frames: halfway
        np.testing.assert_allclose(t, 0.5 * (back.translations[191] + back.translations[192]), atol=1e-9)
        with pytest.raises(InvalidParameterError, match="outside the clip"):
            a.pose(name, 1000.0)
        with pytest.raises(InvalidParameterError, match="empty"):
            a.decode(name, 300, 300)


@pytest.mark.parametrize("settings", [EncoderSettings(chunk_frames=64), EncoderSettings(residuals=False, max_error_mm=1.0)])
def test_a_first_pose_decodes_only_its_frames_and_matches_the_whole_chunk(data_dir, tmp_path, settings):
    clip = load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")
    back, path = roundtrip(clip, settings, tmp_path)
    times = np.concatenate([np.random.default_rng(1).uniform(0, (clip.frame_count - 1) / clip.fps, 40),
                            np.array([0, 63, 63.5, 64, 127.25, clip.frame_count - 1.5, clip.frame_count - 1]) / clip.fps])
    with Archive(path) as a:
        name = a.names[0]
        cold = [a.pose(name, x) for x in times]  # first touches: partial decodes
        assert not a._cache or settings.residuals is False or len(a._cache) < len(times)
        for x in times:
            a.pose(name, x)  # second touches decode whole chunks and keep them
        for x, (r, t) in zip(times, cold):
            r2, t2 = a.pose(name, x)
            np.testing.assert_allclose(np.abs(np.einsum("jk,jk->j", r, r2)), 1.0, atol=1e-12)
            np.testing.assert_allclose(t, t2, atol=1e-9)
            r2[:] = 0.0  # a pose is the caller's own array: writing it leaves the kept chunk alone
            t2[:] = 0.0
            np.testing.assert_allclose(a.pose(name, x)[1], t, atol=1e-9)
        i = 100  # a whole frame: the decoded frame itself
        r, t = Archive(path).pose(name, i / clip.fps)
        np.testing.assert_allclose(np.abs(np.einsum("jk,jk->j", r, back.rotations[i])), 1.0, atol=1e-12)
        np.testing.assert_allclose(t, back.translations[i], atol=1e-12)


def test_constant_tracks_are_stored_once(data_dir):
    clip = load_clip(data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh")
    enc = encode(clip)
    meta = enc.meta
    # Bandai has position channels on all 22 joints, nearly all constant
    assert len(meta["translation_joints"]) <= 2
    rot_const, _ = clip.constant_tracks(tol=1e-12)
    assert not set(np.nonzero(rot_const)[0]) & set(meta["rotation_joints"])


def _tiny(frames):
    sk = Skeleton(names=("a", "b"), parents=np.array([-1, 0]), offsets=np.array([[0, 0, 0], [0, 10.0, 0]]),
                  channels=(("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"), ("Zrotation", "Xrotation", "Yrotation")))
    rot = Rotation.from_euler("z", np.linspace(0, 40, frames * 2).reshape(-1, 1), degrees=True).as_quat().reshape(frames, 2, 4)
    tr = np.broadcast_to(sk.offsets, (frames, 2, 3)).copy()
    tr[:, 0, 0] = np.linspace(0, 5, frames)
    return Clip(sk, rot, tr, 1 / 30, unit=load_unit("cm"))


def load_unit(name):
    from mocodec.codec.units import parse_unit

    return parse_unit(name)


@pytest.mark.parametrize("frames", [1, 2, 3])
def test_tiny_clips(tmp_path, frames):
    clip = _tiny(frames)
    back, _ = roundtrip(clip, EncoderSettings(), tmp_path)
    assert back.frame_count == frames and shell_mm(clip, back).max() <= 0.1


@pytest.mark.parametrize("settings", [EncoderSettings(), EncoderSettings(residuals=False),
                                      EncoderSettings(keyframes=3), EncoderSettings(keyframe_ratio=0.5)])
def test_a_still_clip_codes_no_tracks(data_dir, tmp_path, settings):
    clip = load_clip(data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh")
    still = clip.with_motion(np.repeat(clip.rotations[:1], 50, 0), np.repeat(clip.translations[:1], 50, 0))
    back, path = roundtrip(still, settings, tmp_path)
    # rotations exactly; position channels within 1 % of the bound of their offsets snap to them
    np.testing.assert_array_equal(back.rotations, still.rotations)
    off = clip.skeleton.offsets
    snapped = np.abs(still.translations[0] - off).max(axis=1) <= 0.01 * settings.max_error_mm / clip.unit.mm
    np.testing.assert_array_equal(back.translations[:, snapped], np.broadcast_to(off[snapped], (50, snapped.sum(), 3)))
    np.testing.assert_array_equal(back.translations[:, ~snapped], still.translations[:, ~snapped])
    assert snapped.sum() > 10 and shell_mm(still, back).max() <= 0.05 * settings.max_error_mm  # summed down chains
    with Archive(path) as a:
        meta = a.info(a.names[0])
    assert meta["rotation_joints"] == [] and meta["translation_joints"] == []


def test_bad_settings_and_clips():
    for bad in (0, -1, float("nan"), float("inf")):
        with pytest.raises(InvalidParameterError):
            EncoderSettings(max_error_mm=bad)
    with pytest.raises(InvalidParameterError, match="unknown keyframe method"):
        EncoderSettings(method="best")
    with pytest.raises(InvalidParameterError):
        EncoderSettings(keyframes=1)
    with pytest.raises(InvalidParameterError):
        encode("not a clip")
    clip = _tiny(5)
    rot = clip.rotations.copy()
    rot[2, 1, 0] = np.nan
    with pytest.raises(InvalidClipError, match="NaN"):
        Clip(clip.skeleton, rot, clip.translations, clip.frame_time)
    with pytest.raises(InvalidClipError, match="at least one frame"):
        Clip(clip.skeleton, rot[:0], clip.translations[:0], clip.frame_time)


def test_container_overhead_is_small(data_dir, tmp_path):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")  # 301 frames
    enc = encode(clip)
    write_archive(tmp_path / "a.mch5", [enc])
    size = os.path.getsize(tmp_path / "a.mch5")
    assert (size - enc.size) / size <= 0.10


def test_an_archive_has_the_same_hdf5_objects_for_any_number_of_clips(data_dir, tmp_path):
    import h5py

    files = sorted((data_dir / "hdm05/amc").glob("*.amc"))[:6]
    encoded = [encode(load_clip(f).frames(0, 40)) for f in files]

    def objects(path):
        with h5py.File(path, "r") as f:
            seen = []
            f.visit(seen.append)
            return sorted(seen)

    write_archive(tmp_path / "two.mch5", encoded[:2], dictionary=False)
    write_archive(tmp_path / "six.mch5", encoded, dictionary=False)
    assert objects(tmp_path / "two.mch5") == objects(tmp_path / "six.mch5") == ["frames", "skeletons", "skeletons/0"]
    with Archive(tmp_path / "six.mch5") as a:
        assert a.names == [e.name for e in encoded]  # the catalog keeps the order they were given


def test_the_hdf5_layout_of_frames_does_not_change_what_decodes(data_dir, tmp_path, monkeypatch):
    import h5py

    from mocodec.formats import container

    enc = encode(load_clip(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc"))
    write_archive(tmp_path / "compact.mch5", [enc])
    monkeypatch.setattr(container, "COMPACT_MAX", 0)
    write_archive(tmp_path / "contiguous.mch5", [enc])
    layouts, decoded = [], []
    for name in ("compact", "contiguous"):
        with h5py.File(tmp_path / f"{name}.mch5", "r") as f:
            layouts.append(f["frames"].id.get_create_plist().get_layout())
        with Archive(tmp_path / f"{name}.mch5") as a:
            decoded.append(a.decode(a.names[0]))
    assert layouts == [h5py.h5d.COMPACT, h5py.h5d.CONTIGUOUS]
    np.testing.assert_array_equal(decoded[0].rotations, decoded[1].rotations)
    np.testing.assert_array_equal(decoded[0].translations, decoded[1].translations)


def test_a_bound_too_fine_to_store_is_a_clear_error(data_dir):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc")
    with pytest.raises(InvalidParameterError, match="too fine for this clip.*use a bound at least"):
        encode(clip, EncoderSettings(max_error_mm=1e-6))


@pytest.mark.parametrize("chunk_frames", [256, 10**9])
def test_a_spinning_root_codes_and_decodes_continuously(data_dir, tmp_path, chunk_frames):
    """Two turns a second (a pirouette): several full turns within a chunk, where an MRP that
    followed the sign-continuous quaternion would run off to infinity."""
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc")
    turns = 2.0 * 2 * np.pi * np.arange(clip.frame_count) / clip.fps
    spin = Rotation.from_rotvec(np.outer(turns, [0.0, 1.0, 0.0])).as_quat()
    rot = clip.rotations.copy()
    rot[:, 0] = (Rotation.from_quat(spin) * Rotation.from_quat(rot[0, 0])).as_quat()  # full turns on frames 60, 120, ...
    spun = clip.with_motion(rot, clip.translations)
    back, _ = roundtrip(spun, EncoderSettings(chunk_frames=chunk_frames), tmp_path)
    assert shell_mm(spun, back).max() <= 0.1
    dots = np.einsum("tjk,tjk->tj", back.rotations[1:], back.rotations[:-1])
    assert dots.min() > 0  # signs continuous, as every Clip's
    with Archive(tmp_path / "c.mch5") as a:  # a pose between frames interpolates the short way
        r, _ = a.pose(a.names[0], 100.5 / clip.fps)
    half = back.rotations[100, 0] + back.rotations[101, 0]
    np.testing.assert_allclose(r[0], half / np.linalg.norm(half), atol=1e-12)


def test_an_archive_stores_a_shared_skeleton_once(data_dir, tmp_path):
    names = ("HDM_bd_depositFloorR_001_120.amc", "HDM_bd_squat1Reps_001_120.amc")
    clips = [load_clip(data_dir / "hdm05/amc" / n) for n in names]
    other = load_clip(data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh")
    encoded = [encode(c) for c in (*clips, other)]
    write_archive(tmp_path / "shared.mch5", encoded)
    for i, enc in enumerate(encoded):
        write_archive(tmp_path / f"alone{i}.mch5", [enc])
    alone = [Archive(tmp_path / f"alone{i}.mch5") for i in range(3)]
    with Archive(tmp_path / "shared.mch5") as a:
        assert list(a._file["skeletons"]) == ["0"]  # the HDM05 skeleton; Bandai's is stored with its clip
        stored = [a.info(n)["bytes"] for n in a.names]
        for name, solo in zip(a.names, alone):
            want, got = solo.decode(solo.names[0]), a.decode(name)
            assert got.skeleton.names == want.skeleton.names
            np.testing.assert_array_equal(got.skeleton.offsets, want.skeleton.offsets)
            np.testing.assert_array_equal(got.rotations, want.rotations)
            np.testing.assert_array_equal(got.translations, want.translations)
    sizes = [solo.info(solo.names[0])["bytes"] for solo in alone]
    assert stored[0] < sizes[0] and stored[1] < sizes[1] and stored[2] == sizes[2]
    for solo in alone:
        solo.close()


def test_many_clips_share_a_zstd_dictionary(data_dir, tmp_path):
    files = sorted((data_dir / "bandai_namco").glob("*.bvh"))[:8]
    encoded = [encode(load_clip(f)) for f in files]
    write_archive(tmp_path / "auto.mch5", encoded)  # 8 clips: a dictionary, when it pays
    write_archive(tmp_path / "plain.mch5", encoded, dictionary=False)
    assert os.path.getsize(tmp_path / "auto.mch5") < 0.99 * os.path.getsize(tmp_path / "plain.mch5")
    with Archive(tmp_path / "auto.mch5") as a, Archive(tmp_path / "plain.mch5") as b:
        assert "dictionary" in a._file and "dictionary" not in b._file
        for name in a.names:
            x, y = a.decode(name, 3), b.decode(name, 3)
            np.testing.assert_array_equal(x.rotations, y.rotations)
            np.testing.assert_array_equal(x.translations, y.translations)
    write_archive(tmp_path / "few.mch5", encoded[:3])
    with Archive(tmp_path / "few.mch5") as a:
        assert "dictionary" not in a._file  # too few clips to train on by default


def test_cli_encode_decode_info(data_dir, tmp_path, capsys):
    src = data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh"
    amc = data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc"
    out = tmp_path / "two.mch5"
    assert main(["encode", str(src), str(amc), str(out), "--max-error", "0.05cm", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["clips"]
    assert len(rows) == 2 and all(r["max_error_mm"] <= 0.5 for r in rows) and all(r["ratio"] > 1 for r in rows)
    assert main(["info", str(out), "--json"]) == 0
    (info,) = json.loads(capsys.readouterr().out)  # always a list, one object per file
    assert len(info["clips"]) == 2 and info["clips"][0]["config"]["settings"]["max_error_mm"] == 0.5
    assert 0 < info["catalog_bytes"] and info["payload_bytes"] + info["catalog_bytes"] < info["file_bytes"]
    bvh = tmp_path / "part.bvh"
    assert main(["decode", str(out), str(bvh), "--clip", "dataset-1_bow_angry_001", "--frames", "5:25"]) == 0
    capsys.readouterr()
    assert main(["info", str(bvh), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["frame_count"] == 20


def test_cli_folders_in_and_out(data_dir, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    for name in ("dataset-1_bow_angry_001.bvh", "dataset-1_run_normal_001.bvh"):
        (src / name).write_bytes((data_dir / "bandai_namco" / name).read_bytes())
    (src / "markers.c3d").write_bytes((data_dir / "c3d/Vicon.c3d").read_bytes())  # skipped: no skeleton
    out = tmp_path / "all.mch5"
    assert main(["encode", str(src), str(out), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["clips"]) == 2
    folder = tmp_path / "out"
    folder.mkdir()
    assert main(["decode", str(out), str(folder)]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["dataset-1_bow_angry_001.bvh", "dataset-1_run_normal_001.bvh"]
    assert main(["decode", str(out), str(tmp_path / "new" / "made")]) == 0  # no suffix, not there: a new folder
    assert len(list((tmp_path / "new" / "made").iterdir())) == 2
    assert main(["decode", str(tmp_path / "missing.mch5"), str(tmp_path / "not_made")]) == 1
    assert not (tmp_path / "not_made").exists()


def test_cli_skip_bad_encodes_the_rest_and_names_what_it_skipped(data_dir, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    (src / "good.bvh").write_bytes((data_dir / "bandai_namco" / "dataset-1_bow_angry_001.bvh").read_bytes())
    (src / "bad.bvh").write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0\n}\n")
    out = tmp_path / "a.mch5"
    assert main(["encode", str(src), str(out)]) == 1  # by default the first bad file stops it, nothing written
    err = capsys.readouterr().err
    assert "bad.bvh, line 4" in err and "--skip-bad" in err and not out.exists()
    assert main(["encode", str(src), str(out), "--skip-bad", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["clip"] for c in report["clips"]] == ["good"]
    assert len(report["skipped"]) == 1 and "bad.bvh, line 4: OFFSET needs 3 numbers" in report["skipped"][0]["error"]
    with Archive(out) as a:
        assert a.names == ["good"]
    (src / "good.bvh").unlink()
    assert main(["encode", str(src), str(tmp_path / "b.mch5"), "--skip-bad"]) == 1
    assert "no input could be encoded" in capsys.readouterr().err and not (tmp_path / "b.mch5").exists()


def test_cli_never_overwrites_inputs_or_leaves_half_files(data_dir, tmp_path, capsys):
    src = data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh"
    out = tmp_path / "a.mch5"
    assert main(["encode", str(src), str(out)]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["encode", str(out), str(out)]) == 1  # the output is also an input
    assert "refusing to overwrite" in capsys.readouterr().err and out.read_bytes() == before
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT x\n{\n")
    target = tmp_path / "b.mch5"
    assert main(["encode", str(src), str(bad), str(target)]) == 1  # one bad input: nothing written
    err = capsys.readouterr().err
    assert str(bad) in err and "Traceback" not in err
    assert not target.exists() and not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert main(["encode", str(src), str(tmp_path / "nofolder" / "c.mch5")]) == 1
    assert "does not exist" in capsys.readouterr().err
    assert main(["encode", str(src), str(tmp_path / "c.txt")]) == 1
    assert main(["encode", str(src), str(out), "--max-error", "-1"]) == 1
    assert "positive" in capsys.readouterr().err
    assert main(["decode", str(src), str(tmp_path / "x.bvh")]) == 1  # a BVH is not a container
    assert "not a mocodec file" in capsys.readouterr().err
    with pytest.raises(InputNotFoundError):
        Archive(tmp_path / "missing.mch5")
    with pytest.raises(FormatError):
        Archive(src)
