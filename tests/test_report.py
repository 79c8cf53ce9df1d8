"""The report: rows measured on real clips, baselines, bad files skipped, interruption keeps rows."""

import json
import sys

import pytest

from mocodec.codec.errors import MocodecError
from mocodec.tools import parallel, report
from mocodec.tools.cli import main


def test_rows_on_a_real_clip(data_dir):
    path = data_dir / "hdm05/amc/HDM_bd_squat1Reps_001_120.amc"
    grid = report.settings_grid([0.1, 1.0], [None], ["lri-greedy"])
    res = report.measure_clip((path, {}, grid, report.acl_table(data_dir.parent / "anchors")))
    rows = res["rows"]
    assert len(rows) == 2
    for r in rows:
        assert set(report.COLUMNS) <= set(r)
        assert r["shell_max_mm"] <= r["max_error_mm"] and r["shell_over_fraction"] == 0.0
        assert r["max_mm"] <= r["max_error_mm"]  # every joint's and end site's position too
        assert r["ratio"] == pytest.approx(r["raw7_bytes"] / r["bytes"])
        assert r["raw7_bytes"] == r["frames"] * r["joints"] * 28 and r["raw10_bytes"] == r["frames"] * r["joints"] * 40
        assert 0 < r["xz_bytes"] < r["source_bytes"] and 0 < r["gzip_bytes"] < r["source_bytes"]
        assert r["acl_bytes"] > 0 and r["acl_max_error_mm"] > 0  # HDM05 is in ACL's table at 0.1 and 1 mm
        assert r["max_velocity_mm_s"] >= 0 and r["rms_mm"] <= r["max_mm"]
    assert rows[1]["bytes"] < rows[0]["bytes"]  # a looser bound is smaller


def test_folder_with_bad_files_skips_them(data_dir, tmp_path, capsys):
    good = tmp_path / "good.bvh"
    good.write_bytes((data_dir / "bandai_namco/dataset-1_run_normal_001.bvh").read_bytes())
    (tmp_path / "empty.bvh").write_text("")
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT a\n{\n  OFFSET 0 0\n")
    (tmp_path / "notes.txt").write_text("ignored: not a mocap suffix")
    csv_out = tmp_path / "r.csv"
    assert main(["report", str(tmp_path), "--csv", str(csv_out), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "1 clips measured, 2 skipped" in out
    assert f"skipped {tmp_path / 'empty.bvh'}:" in out and "empty" in out
    assert csv_out.read_text().count("\n") == 2  # header + one row


def test_a_setting_a_clip_cannot_meet_is_reported_and_the_rest_measured(data_dir, capsys):
    path = data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh"
    # 5 % of the frames as keys without residuals cannot hold 0.1 mm; the default placement can
    assert main(["report", str(path), "--no-residuals", "--keyframe-ratio", "0.05", "--jobs", "1"]) == 1  # nothing measured
    captured = capsys.readouterr()
    out = captured.out
    assert "cannot meet the bound" in out and "0 clips measured, 0 skipped, 1 clip settings failed" in out
    assert "nothing was measured" in captured.err
    assert main(["report", str(path), "--no-residuals", "--jobs", "1"]) == 0
    assert "1 clips measured, 0 skipped" in capsys.readouterr().out


def test_json_and_plot(data_dir, tmp_path, capsys):
    path = data_dir / "bandai_namco/dataset-1_bow_angry_001.bvh"
    png = tmp_path / "rd.svg"
    assert main(["report", str(path), "--max-error", "0.1,1cm", "--json", "--plot", str(png), "--jobs", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["rows"]) == 2 and not data["skipped"] and not data["interrupted"]
    assert [t["max_error_mm"] for t in data["totals"]] == [0.1, 10.0]
    assert png.exists() and png.read_text().startswith("<?xml")


def test_missing_matplotlib_is_a_clear_error(monkeypatch):
    from mocodec.tools import plots

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MocodecError, match=r"pip install 'mocodec\[plot\]'"):
        plots.require_matplotlib()


def _stop_on_second(x):
    if x == 2:
        raise KeyboardInterrupt
    return x * 10


def test_interrupt_keeps_finished_rows():
    results, interrupted = parallel.run_tasks(_stop_on_second, [1, 2, 3], jobs=1, progress=False)
    assert interrupted and results == [10, None, None]


def test_bad_report_options(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 1
    assert "no BVH or AMC files" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--max-error", "abc"]) == 1
    assert main(["report", str(tmp_path), "--keyframe-ratio", "2"]) == 1
    assert main(["report", str(tmp_path), "--method", "nope"]) == 1
