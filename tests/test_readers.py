"""Every dev clip reads; BVH and ASF/AMC round trips; forward kinematics keeps bones rigid."""

import re

import numpy as np
import pytest

from mocodec.codec.kinematics import bone_lengths, skeleton_height, world_positions
from mocodec.formats.acclaim import find_asf
from mocodec.formats.bvh import motion_to_channels, read_bvh, write_bvh
from mocodec.formats.load import load_clip

from conftest import clip_params, data_clips


@pytest.mark.parametrize("row", clip_params())
def test_clip_reads_as_listed(row):
    clip = load_clip(row["file"])
    assert clip.frame_count == int(row["frames"])
    assert clip.joint_count == int(row["joints"].split()[0])
    assert clip.fps == float(re.match(r"[\d.]+", row["fps"]).group()) or clip.fps == 120.0
    assert clip.rotations.flags.c_contiguous and clip.rotations.shape == (clip.frame_count, clip.joint_count, 4)
    np.testing.assert_allclose(np.linalg.norm(clip.rotations, axis=-1), 1.0, atol=1e-12)
    # signs continuous over time
    assert (np.einsum("tjk,tjk->tj", clip.rotations[1:], clip.rotations[:-1]) >= 0).all()
    # a person: 1.2-2.2 m tall once the unit is known or guessed
    assert 1.2 <= skeleton_height(clip.skeleton) * clip.unit.metres <= 2.2


@pytest.mark.parametrize("row", clip_params())
def test_forward_kinematics_keeps_bones_rigid(row):
    clip = load_clip(row["file"])
    pos = world_positions(clip, end_sites=True)
    assert pos.shape == (clip.frame_count, clip.joint_count + clip.skeleton.end_site_parents.size, 3)
    lengths = bone_lengths(clip.skeleton, pos)
    _, tr_const = clip.constant_tracks(tol=0.0)
    rigid = tr_const & (clip.skeleton.parents >= 0)  # joints whose translation never changes
    assert rigid.sum() >= clip.joint_count // 2
    spread = lengths[:, rigid].max(axis=0) - lengths[:, rigid].min(axis=0)
    assert spread.max() <= 1e-9 * skeleton_height(clip.skeleton)
    # rest offsets are the bone lengths of those joints
    np.testing.assert_allclose(lengths[0, rigid], np.linalg.norm(clip.skeleton.offsets[rigid], axis=1), rtol=1e-9, atol=1e-12)


def _token_precision(token: str) -> float:
    """Half a unit of the last printed digit of a number as the file wrote it."""
    mant, _, exp = token.lower().partition("e")
    decimals = len(mant.split(".", 1)[1]) if "." in mant else 0
    return 0.5 * 10.0 ** (-decimals + (int(exp) if exp else 0))


@pytest.mark.parametrize("row", clip_params(("BVH",)))
def test_bvh_round_trip_reproduces_hierarchy_and_values(row, tmp_path):
    src = row["file"]
    clip = read_bvh(src)
    out = write_bvh(clip, tmp_path / "out.bvh")
    back = read_bvh(out, units=clip.unit.name)
    a, b = clip.skeleton, back.skeleton
    assert a.names == b.names and a.channels == b.channels
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.end_site_offsets, b.end_site_offsets)
    assert back.frame_time == clip.frame_time
    # every channel value to the precision printed in the source file
    text = src.read_text(encoding="latin-1").splitlines()
    start = next(i for i, l in enumerate(text) if l.strip().lower().startswith("frame time")) + 1
    tokens = [t for line in text[start:] for t in line.split()]
    original = np.array(tokens, dtype=float).reshape(clip.frame_count, -1)
    tol = np.array([_token_precision(t) for t in tokens]).reshape(original.shape)
    written = motion_to_channels(back)
    err = np.abs(written - original) - tol
    assert err.max() <= 1e-9, f"channel values differ by up to {err.max():.3g} beyond the printed precision"


@pytest.mark.parametrize("row", clip_params(("AMC",)))
def test_amc_as_bvh_gives_same_world_positions(row, tmp_path):
    clip = load_clip(row["file"])
    back = read_bvh(write_bvh(clip, tmp_path / "out.bvh"), units="acclaim")
    p0 = world_positions(clip, end_sites=True)
    p1 = world_positions(back, end_sites=True)
    assert np.abs(p0 - p1).max() <= 1e-4 * skeleton_height(clip.skeleton)


def test_find_asf_pairs_every_dev_amc():
    rows = data_clips(("AMC",))
    if not rows:
        pytest.skip("no dev clips")
    for r in rows:
        asf = find_asf(r["file"])
        assert asf.suffix.lower() == ".asf"
        if "hdm05" in r["path"]:
            assert r["file"].name.startswith(asf.stem + "_")


def test_acclaim_units_and_rate(data_dir):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc", fps=60)
    assert clip.unit.name == "acclaim" and clip.unit.metres == pytest.approx(0.0254 / 0.45)
    assert clip.fps == 60
    assert clip.skeleton.joint_count == 31 and clip.skeleton.end_site_parents.size > 0


def test_frame_time_strings(data_dir):
    a = read_bvh(data_dir / "cmu_bvh/131_01.bvh")  # ".0083333"
    b = read_bvh(data_dir / "cmu_bvh/scaled_131_03.bvh")  # "0.008333" = 120.005 Hz
    assert a.frame_time == 0.0083333 and b.frame_time == 0.008333
    assert a.fps == 120 and b.fps == 120 and b.exact_fps == pytest.approx(120.0048, abs=1e-4)
    assert b.unit.name == "m" and a.unit.name == "acclaim" and a.unit_guessed
    assert read_bvh(data_dir / "cmu_bvh/131_01.bvh", units="cm").unit.name == "cm"


def test_clip_slicing(data_dir):
    clip = read_bvh(data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh")
    part = clip.frames(10, 20)
    assert part.frame_count == 10
    np.testing.assert_array_equal(part.rotations, clip.rotations[10:20])
    np.testing.assert_array_equal(part.euler_hint, clip.euler_hint[10:20])
