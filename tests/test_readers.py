"""Every dev clip reads; BVH and ASF/AMC round trips; forward kinematics keeps bones rigid."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from mocodec.codec.errors import InvalidParameterError, ParseError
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


def test_loader_says_which_asf_it_chose(data_dir):
    from mocodec.formats.load import load_with_source

    clip, src = load_with_source(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")
    assert src.format == "amc" and src.skeleton == data_dir / "hdm05/asf/HDM_bd.asf"
    assert src.skeleton_found == "the one of 3 .asf files near the AMC whose name starts like the AMC's"
    assert src.describe() == [f"skeleton: HDM_bd.asf ({src.skeleton_found})"]
    example = Path(__file__).resolve().parents[1] / "tools" / "examples"
    _, src = load_with_source(example / "09_06-run.amc")
    assert src.describe() == ["skeleton: 09-run.asf (found beside the AMC)"]
    _, src = load_with_source(example / "09_06-run.amc", asf=example / "09-run.asf")
    assert src.describe() == ["skeleton: 09-run.asf (given with --asf)"] and src.ignored == ()
    _, src = load_with_source(data_dir / "cmu_bvh/131_01.bvh")
    assert src.format == "bvh" and src.skeleton is None and src.describe() == []


def test_the_amc_header_names_its_asf_by_file_name_only(tmp_path):
    from mocodec.formats.acclaim import choose_asf

    example = Path(__file__).resolve().parents[1] / "tools" / "examples"
    asf = (example / "09-run.asf").read_bytes()
    (tmp_path / "a.asf").write_bytes(asf)
    (tmp_path / "b.asf").write_bytes(asf)
    amc = tmp_path / "x.amc"
    amc.write_bytes(b"#!OML:ASF C:\\capture\\day1\\B.ASF\r\n" + (example / "09_06-run.amc").read_bytes())
    assert choose_asf(amc) == (tmp_path / "b.asf", "named in the AMC's header")
    # a path in the header is never followed: only a candidate's file name can match
    amc.write_bytes(b"#!OML:ASF /etc/passwd\n:DEGREES\n1\n")
    with pytest.raises(InvalidParameterError, match="several skeleton files"):
        choose_asf(amc)
    (tmp_path / "b.asf").unlink()
    (tmp_path / "asf").mkdir()
    (tmp_path / "a.asf").rename(tmp_path / "asf" / "a.asf")
    (tmp_path / "amc").mkdir()
    amc.rename(tmp_path / "amc" / "x.amc")
    assert choose_asf(tmp_path / "amc" / "x.amc") == (tmp_path / "asf" / "a.asf", "found in ../asf")


def test_options_that_do_not_apply_are_warnings(data_dir):
    from mocodec.formats.load import IgnoredOptionWarning, load_with_source

    bvh = data_dir / "cmu_bvh/131_01.bvh"
    with pytest.warns(IgnoredOptionWarning) as got:
        clip, src = load_with_source(bvh, asf="some.asf", fps=30)
    assert src.ignored == ("asf", "fps") and len(got) == 2
    assert "--asf does not apply here" in str(got[0].message) and str(bvh) in str(got[0].message)
    assert clip.fps == 120  # the file's Frame Time, not --fps
    amc = data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc"
    with pytest.warns(IgnoredOptionWarning, match="--units does not apply here .* the ASF skeleton states the unit"):
        clip = load_clip(amc, units="cm")
    assert clip.unit.name == "acclaim"
    with pytest.warns(IgnoredOptionWarning, match="POINT:UNITS"):
        load_with_source(data_dir / "c3d/Vicon.c3d", units="cm")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_clip(bvh, units="cm")  # options that apply: no warning
        load_clip(amc, fps=60)


@pytest.mark.parametrize("fps", [0, -120, 1e-320, float("nan"), float("inf"), 1e6, "fast"])
def test_amc_frame_rate_out_of_range(fps):
    example = Path(__file__).resolve().parents[1] / "tools" / "examples" / "09_06-run.amc"
    with pytest.raises(InvalidParameterError, match="fps"):
        load_clip(example, fps=fps)


def test_asf_that_does_not_match_the_amc_names_bone_files_and_line(tmp_path):
    example = Path(__file__).resolve().parents[1] / "tools" / "examples"
    (tmp_path / "run.asf").write_bytes((example / "09-run.asf").read_bytes())
    text = (example / "09_06-run.amc").read_text(encoding="latin-1")
    amc = tmp_path / "run.amc"
    amc.write_text(text.replace("rradius 81.0784", "rradius 81.0784 12", 1).replace("lowerneck", "neck", 1))
    with pytest.raises(ParseError) as e:
        load_clip(amc)
    msg = str(e.value)
    assert e.value.line == 9 and e.value.path == str(amc)  # "neck" comes first
    assert "bone 'neck' is not in the skeleton run.asf (found beside the AMC; pass --asf" in msg
    amc.write_text(text.replace("rradius 81.0784", "rradius 81.0784 12", 1))
    with pytest.raises(ParseError, match=r"line 14: bone 'rradius' has 2 values, too many for its 1 dofs in the skeleton run.asf"):
        load_clip(amc)
