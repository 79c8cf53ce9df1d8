"""C3D marker files: the dev files read (or are reported truncated); a synthetic integer file."""

import json

import numpy as np
import pytest

from mocodec.codec.errors import ParseError
from mocodec.formats.c3d import read_c3d
from mocodec.tools.cli import main

from conftest import clip_params
from crafted import c3d_tiny


@pytest.mark.parametrize("row", clip_params(("C3D",)))
def test_dev_c3d_files(row):
    if "truncated" in row["frames"]:
        claimed, held = [int(x) for x in row["frames"].replace(" in header,", "").replace(" in data (truncated)", "").split()]
        with pytest.raises(ParseError, match=f"claims {claimed} frames but the file holds {held}"):
            read_c3d(row["file"])
        return
    m = read_c3d(row["file"])
    assert m.frame_count == int(row["frames"]) and m.marker_count == int(row["joints"].split()[0])
    assert m.fps == float(row["fps"]) and m.unit.name == "mm"
    assert 0 <= m.missing_fraction < 0.5 and np.isfinite(m.positions[~np.isnan(m.positions)]).all()


def test_integer_c3d_with_a_missing_sample(tmp_path):
    path = tmp_path / "tiny.c3d"
    path.write_bytes(c3d_tiny())
    m = read_c3d(path)
    assert m.labels == ("A", "B") and m.fps == 50 and m.unit.name == "mm"
    np.testing.assert_allclose(m.positions[2, 1], [10.5, 1.0, -2.0])  # int16 times the 0.5 scale
    assert np.isnan(m.positions[1, 1]).all() and not np.isnan(m.positions[1, 0]).any()


def test_bad_c3d(tmp_path, capsys):
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"\x02\x51" + bytes(600))
    with pytest.raises(ParseError, match="not a C3D file"):
        read_c3d(bad)
    bad.write_bytes(b"short")
    with pytest.raises(ParseError, match="shorter than one"):
        read_c3d(bad)
    bad.write_bytes(c3d_tiny(truncate=True))
    with pytest.raises(ParseError, match="claims 3 frames but the file holds 2"):
        read_c3d(bad)
    assert main(["info", str(bad)]) == 1
    assert "truncated" in capsys.readouterr().err


def test_info_and_encode_on_c3d(tmp_path, capsys):
    path = tmp_path / "tiny.c3d"
    path.write_bytes(c3d_tiny())
    assert main(["info", str(path), "--json"]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert info["kind"] == "markers" and info["marker_count"] == 2 and info["frame_count"] == 3
    assert main(["encode", str(path), str(tmp_path / "x.mch5")]) == 1
    assert "need a skeletal clip" in capsys.readouterr().err
