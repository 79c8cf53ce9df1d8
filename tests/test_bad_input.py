"""Malformed input gives one clear error naming the file and line; the command prints no traceback."""

import numpy as np
import pytest

from mocodec.codec.errors import InputNotFoundError, InvalidClipError, MocodecError, ParseError
from mocodec.formats.acclaim import read_amc
from mocodec.formats.bvh import read_bvh
from mocodec.tools.cli import main

from crafted import GOOD_BVH as GOOD



def write(tmp_path, text, name="clip.bvh"):
    p = tmp_path / name
    p.write_bytes(text.encode("latin-1") if isinstance(text, str) else text)
    return p


def test_good_file_reads_with_crlf_and_tabs(tmp_path):
    clip = read_bvh(write(tmp_path, GOOD.replace("\n", "\r\n")))
    assert clip.frame_count == 2 and clip.skeleton.names == ("Hips", "Spine")
    mixed = "".join(l + ("\r\n" if i % 2 else "\n") for i, l in enumerate(GOOD.splitlines()))
    assert read_bvh(write(tmp_path, mixed, "m.bvh")).frame_count == 2


def test_byte_order_mark_and_joint_names_with_spaces(tmp_path):
    from mocodec.formats.bvh import write_bvh

    text = GOOD.replace("JOINT Spine", "JOINT Lower Spine")
    clip = read_bvh(write(tmp_path, b"\xef\xbb\xbf" + text.encode()))
    assert clip.skeleton.names == ("Hips", "Lower Spine")
    back = read_bvh(write_bvh(clip, tmp_path / "out.bvh"))
    assert back.skeleton.names == clip.skeleton.names
    np.testing.assert_allclose(back.translations, clip.translations)


BAD_BVH = [
    ("empty", "", "empty", None),
    ("blank", "  \n\n", "empty", None),
    ("no hierarchy", "ROOT x\n", "HIERARCHY", 1),
    ("truncated in hierarchy", GOOD.split("MOTION")[0][:120], "truncated", 6),
    ("truncated data", GOOD.rsplit("\n", 2)[0] + "\n", "claims 2 frames but the file holds 1", 17),
    ("claims a huge count", GOOD.replace("Frames: 2", "Frames: 999999999999"), "claims 999999999999 frames", 17),
    ("too few values", GOOD.replace("1 90 0 5 0 0 11 21 31", "1 90 0 5 0 0 11 21"), "too few", 20),
    ("too many values", GOOD.replace("1 90 0 5 0 0 11 21 31", "1 90 0 5 0 0 11 21 31 4"), "too many", 20),
    ("non-numeric", GOOD.replace("11 21 31", "11 abc 31"), "'abc' is not a number", 20),
    ("nan", GOOD.replace("11 21 31", "11 nan 31"), "NaN", 20),
    ("inf", GOOD.replace("0 90 0 0", "0 90 inf 0"), "NaN or infinity", 19),
    ("unknown keyword", GOOD.replace("\tOFFSET 0 10 0\n\t\tCHANNELS", "\tOFFSET 0 10 0\n\t\tWEIGHT 3\n\t\tCHANNELS"), "unknown keyword 'WEIGHT'", 9),
    ("unknown channel", GOOD.replace("Zrotation Xrotation Yrotation\n\t\tEnd", "Zrotation Xrotation Wrotation\n\t\tEnd"), "unknown channel", 9),
    ("joint named twice", GOOD.replace("JOINT Spine", "JOINT Hips"), "used twice", 6),
    ("bad offset", GOOD.replace("OFFSET 0 10 0\n\t\tCHANNELS", "OFFSET 0 x 0\n\t\tCHANNELS"), "not a number", 8),
    ("short offset", GOOD.replace("OFFSET 0 10 0\n\t\tCHANNELS", "OFFSET 0 10\n\t\tCHANNELS"), "needs 3 numbers", 8),
    ("channel count", GOOD.replace("CHANNELS 3 Z", "CHANNELS 4 Z"), "says 4 channels", 9),
    ("unclosed", GOOD.replace("\t}\n}\nMOTION", "\t}\nMOTION"), "closed", 15),
    ("bad frame time", GOOD.replace(".0333333", "fast"), "Frame Time", 18),
    ("zero frame time", GOOD.replace(".0333333", "0"), "positive", 18),
    ("zero frames", GOOD.replace("Frames: 2", "Frames: 0"), "holds no motion", 17),
    ("binary", b"\x00\x01\x02HIERARCHY", "binary", None),
]


@pytest.mark.parametrize("name,text,message,line", BAD_BVH, ids=[b[0] for b in BAD_BVH])
def test_bad_bvh_is_reported_with_file_and_line(tmp_path, name, text, message, line, capsys):
    p = write(tmp_path, text)
    with pytest.raises(ParseError) as e:
        read_bvh(p)
    assert message in str(e.value)
    assert e.value.path == str(p) and str(p) in str(e.value)
    assert e.value.line == line
    # the command says the same in one line, without a traceback
    assert main(["info", str(p)]) == 1
    err = capsys.readouterr().err
    assert message in err and str(p) in err and "Traceback" not in err and err.count("\n") == 1


def test_missing_file_and_folder(tmp_path, capsys):
    with pytest.raises(InputNotFoundError) as e:
        read_bvh(tmp_path / "nope.bvh")
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, ValueError)
    with pytest.raises(InputNotFoundError, match="is a folder"):
        read_bvh(tmp_path)
    assert main(["info", str(tmp_path / "nope.bvh")]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "x.txt")]) == 1


ASF = """:version 1.10
:name t
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name femur
     direction 0 -1 0
     length 5
     axis 0 0 20 XYZ
    dof rx ry rz
  end
  begin
     id 2
     name tibia
     direction 0 -1 0
     length 5
     axis 0 0 20 XYZ
    dof rx
  end
:hierarchy
  begin
    root femur
    femur tibia
  end
"""

AMC = """#!OML:ASF t.asf
:FULLY-SPECIFIED
:DEGREES
1
root 0 10 0 0 0 0
femur 10 0 0
tibia 30
2
root 0 10 1 0 0 0
femur 12 0 0
tibia 35
"""


def test_good_asf_amc_with_latin1(tmp_path):
    write(tmp_path, ASF, "t.asf")
    clip = read_amc(write(tmp_path, ("#!OML:ASF für\n" + AMC).encode("latin-1"), "t.amc"))
    assert clip.frame_count == 2 and clip.skeleton.names == ("root", "femur", "tibia")


BAD_AMC = [
    ("bone not in asf", AMC.replace("tibia 35", "fibula 35"), "'fibula' is not in the skeleton", 11),
    ("too many values", AMC.replace("tibia 35", "tibia 35 1"), "too many", 11),
    ("too few values", AMC.replace("femur 12 0 0", "femur 12 0"), "too few", 10),
    ("non-numeric", AMC.replace("femur 12 0 0", "femur 12 x 0"), "'x' is not a number", 10),
    ("nan", AMC.replace("femur 12 0 0", "femur 12 nan 0"), "NaN", 10),
    ("missing bone in a frame", AMC.replace("tibia 35\n", ""), "no line for bone 'tibia'", 8),
    ("no frames", "#!OML\n:DEGREES\n", "no frames", None),
    ("values before a frame number", ":DEGREES\nroot 0 0 0 0 0 0\n", "frame number", 2),
]


@pytest.mark.parametrize("name,text,message,line", BAD_AMC, ids=[b[0] for b in BAD_AMC])
def test_bad_amc_is_reported(tmp_path, name, text, message, line, capsys):
    write(tmp_path, ASF, "t.asf")
    p = write(tmp_path, text, "t.amc")
    with pytest.raises(ParseError) as e:
        read_amc(p)
    assert message in str(e.value) and e.value.line == line and str(p) in str(e.value)
    assert main(["info", str(p)]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


BAD_ASF = [
    ("bone twice", ASF.replace("name tibia", "name femur"), "used twice"),
    ("hierarchy names unknown bone", ASF.replace("femur tibia", "femur fibula"), "does not define"),
    ("unknown section", ASF.replace(":hierarchy", ":wiring"), "unknown ASF section"),
    ("unknown dof", ASF.replace("dof rx\n", "dof rq\n"), "unknown dof"),
    ("truncated", ASF.split("  end\n  begin")[0], "no 'end'"),
]


@pytest.mark.parametrize("name,text,message", BAD_ASF, ids=[b[0] for b in BAD_ASF])
def test_bad_asf_is_reported(tmp_path, name, text, message):
    asf = write(tmp_path, text, "t.asf")
    with pytest.raises(ParseError, match=message) as e:
        read_amc(write(tmp_path, AMC, "t.amc"), asf=asf)
    assert str(asf) in str(e.value)


def test_asf_search_needs_a_choice_when_ambiguous(tmp_path, capsys):
    write(tmp_path, ASF, "a.asf")
    write(tmp_path, ASF, "b.asf")
    p = write(tmp_path, AMC, "t.amc")
    with pytest.raises(MocodecError, match="--asf"):
        read_amc(p)
    assert main(["info", str(p), "--asf", str(tmp_path / "a.asf")]) == 0


def test_clip_model_rejects_bad_arrays():
    from mocodec.codec.clip import Clip
    from mocodec.codec.skeleton import Skeleton

    sk = Skeleton(names=("a", "b"), parents=np.array([-1, 0]), offsets=np.zeros((2, 3)))
    rot = np.zeros((3, 2, 4)); rot[..., 3] = 1
    tr = np.zeros((3, 2, 3))
    Clip(sk, rot, tr, 1 / 30)
    with pytest.raises(InvalidClipError, match=r"shape \(T, 2, 4\)"):
        Clip(sk, rot[:, :1], tr, 1 / 30)
    bad = rot.copy(); bad[1, 1, 0] = np.nan
    with pytest.raises(InvalidClipError, match="frame 1, joint 'b'"):
        Clip(sk, bad, tr, 1 / 30)
    with pytest.raises(InvalidClipError, match="unit quaternions"):
        Clip(sk, rot * 2, tr, 1 / 30)
    with pytest.raises(InvalidClipError, match="at least one frame"):
        Clip(sk, rot[:0], tr[:0], 1 / 30)
    with pytest.raises(InvalidClipError, match="frame_time"):
        Clip(sk, rot, tr, 0)
    with pytest.raises(InvalidClipError, match="parents must come before"):
        Skeleton(names=("a", "b"), parents=np.array([1, -1]), offsets=np.zeros((2, 3)))
    with pytest.raises(InvalidClipError, match="used twice"):
        Skeleton(names=("a", "a"), parents=np.array([-1, 0]), offsets=np.zeros((2, 3)))


def test_an_option_that_does_not_apply_is_a_one_line_warning(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    assert main(["info", str(p), "--asf", str(tmp_path / "x.asf"), "--fps", "30"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(line.startswith("mocodec info: warning: " + str(p)) for line in err)
    assert "--asf does not apply here" in err[0] and "--fps does not apply here" in err[1]
