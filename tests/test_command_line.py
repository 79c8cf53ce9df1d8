"""The command line as scripts use it (issue 9): options anywhere, --version, a wrong flag shows
its subcommand's usage, one JSON shape, exit statuses that say whether anything was done, and
ACL's column explained."""

import json
import shutil
from pathlib import Path

import pytest

from mocodec.tools.cli import main

VECTORS = Path(__file__).parent / "vectors"
WALK = VECTORS / "valid" / "walk20.bvh"
ACL = Path(__file__).resolve().parents[2] / "shared" / "tools" / "acl" / "acl_compressor"


def test_options_may_follow_the_paths(tmp_path, capsys):
    out = tmp_path / "walk.mch5"
    assert main(["encode", str(WALK), "--units", "inch", str(out)]) == 0  # was "unrecognized arguments: walk.mch5"
    capsys.readouterr()
    assert main(["info", "--json", str(out)]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert info["clips"][0]["unit"]["name"] == "inch"
    assert main(["decode", str(out), "--frames", "-5:", str(tmp_path / "end.bvh"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 5


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("mocodec ")


@pytest.mark.parametrize("argv", [["encode", "x", "y.mch5"], ["decode", "x.mch5", "y.bvh"], ["info", "x"], ["report", "x"],
                                  ["keyframes", "x", "--count", "3"], ["demo"]], ids=lambda a: a[0])
def test_a_wrong_flag_shows_the_subcommands_usage(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main([argv[0], "--no-such-flag", *argv[1:]])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"usage: mocodec {argv[0]}" in err and "unrecognized arguments: --no-such-flag" in err


def test_info_json_is_a_list_whatever_the_number_of_files(tmp_path, capsys):
    for files in ([WALK], [WALK, VECTORS / "valid" / "run30_default.mch5"]):
        assert main(["info", "--json", *map(str, files)]) == 0
        infos = json.loads(capsys.readouterr().out)
        assert isinstance(infos, list) and [i["path"] for i in infos] == [str(f) for f in files]


def test_demo_json(tmp_path, capsys):
    assert main(["demo", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert Path(out["archive"]).exists() and Path(out["decoded"]).exists()
    assert out["clip"]["frame_count"] == 141 and {r["max_error_mm"] for r in out["rows"]} == {0.01, 0.1, 1.0, 10.0}


def test_report_says_why_acl_has_no_figures_and_fails_when_nothing_is_measured(tmp_path, capsys):
    own = tmp_path / "mine.bvh"
    shutil.copy(WALK, own)
    assert main(["report", str(own), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "shell max mm" in out and "joint+end max mm" in out
    assert "ACL: no figures for 1 of 1 clips" in out and "--acl" in out
    (tmp_path / "bad.bvh").write_text("HIERARCHY\n")
    assert main(["report", str(tmp_path / "bad.bvh"), "--jobs", "1"]) == 1
    assert "nothing was measured" in capsys.readouterr().err


@pytest.mark.skipif(not ACL.exists(), reason="ACL's compressor is not in ../shared/tools/acl")
def test_report_runs_acl_on_a_users_clip(tmp_path, capsys):
    own = tmp_path / "mine.bvh"
    shutil.copy(WALK, own)
    assert main(["report", str(own), "--max-error", "0.1,1mm", "--acl", str(ACL), "--jobs", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = {r["max_error_mm"]: r for r in data["rows"]}
    assert all(r["acl_source"] == "measured" and r["acl_bytes"] > 0 for r in rows.values())
    # a looser bound: ACL's file is smaller and its own error larger
    assert rows[1.0]["acl_bytes"] < rows[0.1]["acl_bytes"] and rows[1.0]["acl_max_error_mm"] > rows[0.1]["acl_max_error_mm"]
    assert "ACL's own report" in data["acl"]
    assert main(["report", str(own), "--acl", str(ACL.parent), "--jobs", "1", "--json"]) == 0  # the folder holding it
    assert json.loads(capsys.readouterr().out)["rows"][0]["acl_bytes"] == rows[0.1]["acl_bytes"]
    assert main(["report", str(own), "--acl", str(tmp_path / "nope")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_info_names_the_asf_it_read_an_amc_with(data_dir, tmp_path, capsys):
    folder = data_dir / "cmu_asfamc" / "usc_csci520_starter"
    amc = tmp_path / "07_05-walk.amc"
    shutil.copy(folder / "07_05-walk.amc", amc)
    shutil.copy(folder / "07-walk.asf", tmp_path / "07-walk.asf")
    assert main(["info", str(amc)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("  skeleton: 07-walk.asf (") and "beside the AMC" in out[1]
    assert main(["info", "--json", "--asf", str(folder / "07-walk.asf"), str(amc)]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert info["asf"] == str(folder / "07-walk.asf") and info["asf_found"] == "given"
    # --units does not apply to an AMC (its ASF states the unit): a warning, and the clip is read
    assert main(["info", "--units", "inch", str(amc)]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"mocodec info: warning: {amc}: --units does not apply here") and err.count("\n") == 1
    # an ASF whose bones are not the AMC's: an error naming the bone and the line
    text = (tmp_path / "07-walk.asf").read_text(encoding="latin-1")
    (tmp_path / "07-walk.asf").write_text(text.replace("lfemur", "lthigh"), encoding="latin-1")
    assert main(["info", str(amc)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{amc}, line " in err and "bone 'lfemur' is not in the skeleton 07-walk.asf" in err
