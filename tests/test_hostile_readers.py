"""Large hostile inputs of issue 9, made from recipes (tests/crafted.py): time and memory bounds.

Time is CPU time (alarm-enforced, so a hang fails instead of blocking the run); memory is the
peak of Python and numpy allocations (tracemalloc) where it is cheap to trace, else an
address-space limit (benchmarks/fuzz.py's `run_limited`). The old readers took 20-38 s for
20,000 joints and asked for 4-7 GB on the AMC cases; the bounds below are several times what
the new ones need.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from mocodec.codec.errors import ParseError
from mocodec.formats.acclaim import read_amc, read_asf
from mocodec.formats.bvh import read_bvh
from mocodec.formats.load import load_clip

import crafted

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from fuzz import run_limited  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "tools" / "examples"
MB = 1 << 20


def bounded(fn, seconds: float, budget: int, trace: bool = False):
    failure = run_limited(fn, seconds, budget, trace)
    assert failure is None, failure


def test_wide_and_deep_hierarchies_parse_in_linear_time(tmp_path):
    wide = tmp_path / "wide.bvh"
    wide.write_bytes(crafted.bvh_wide(20_000))
    deep = tmp_path / "deep.bvh"
    deep.write_bytes(crafted.bvh_deep(5000))
    read_bvh(deep)  # warm the imports
    clips = {}
    bounded(lambda: clips.setdefault("wide", read_bvh(wide)), 4.0, 256 * MB)
    bounded(lambda: clips.setdefault("deep", read_bvh(deep)), 2.0, 64 * MB)
    assert clips["wide"].joint_count == 20_000 and clips["wide"].skeleton.end_site_parents.size == 19_999
    assert clips["deep"].joint_count == 5000 and int(clips["deep"].skeleton.depth.max()) == 4999


def test_big_bvh_peaks_at_a_small_multiple_of_its_size(data_dir, tmp_path):
    src = data_dir / "bandai_namco/dataset-1_walk_normal_001.bvh"
    big = tmp_path / "big.bvh"
    big.write_bytes(crafted.bvh_tiled(src.read_bytes(), 8_000_000))
    size = big.stat().st_size
    out = {}
    bounded(lambda: out.setdefault("clip", read_bvh(big)), 20.0, 5 * size, trace=True)  # measured 3.5x
    small = read_bvh(src)
    assert out["clip"].frame_count % small.frame_count == 0
    assert (out["clip"].rotations[: small.frame_count] == small.rotations).all()


def test_big_amc_peaks_at_a_small_multiple_of_its_size(data_dir, tmp_path):
    src = data_dir / "hdm05/amc/HDM_bk_lieDownFloor_006_120.amc"
    big = tmp_path / "HDM_bk_big.amc"
    big.write_bytes(crafted.amc_tiled(src.read_bytes(), 8_000_000))
    asf = read_asf(data_dir / "hdm05/asf/HDM_bk.asf")
    size = big.stat().st_size
    out = {}
    bounded(lambda: out.setdefault("clip", read_amc(big, asf=asf)), 20.0, 6.5 * size, trace=True)  # measured 4.9x
    small = read_amc(src, asf=asf)
    assert out["clip"].frame_count % small.frame_count == 0
    assert (out["clip"].translations[: small.frame_count] == small.translations).all()


def test_amc_of_frame_numbers_allocates_nothing_for_them(tmp_path):
    """6 MB of frame-number lines: 3 million frames claimed, none held (asked 7.4 GB before)."""
    amc = tmp_path / "numbers.amc"
    amc.write_bytes(crafted.amc_frame_numbers_only(6_000_000))
    size = amc.stat().st_size

    def read():
        with pytest.raises(ParseError, match=r"line 3: frame 0 has no line for bone 'root'"):
            read_amc(amc, asf=EXAMPLES / "09-run.asf")

    bounded(read, 10.0, 6 * size, trace=True)  # measured 4.2x


def test_small_amc_with_a_huge_asf(tmp_path):
    """A 49 KB AMC read with a 20,000-bone ASF (asked 4.5 GB and was killed before)."""
    amc = tmp_path / "small.amc"
    amc.write_bytes(crafted.amc_frame_numbers_only(49_000))
    asf = tmp_path / "star.asf"
    asf.write_bytes(crafted.asf_star(20_000))

    def read():
        with pytest.raises(ParseError, match="frame 0 has no line for bone 'root'"):
            read_amc(amc, asf=asf)

    bounded(read, 10.0, 256 * MB)


@pytest.mark.parametrize("suffix", [".bvh", ".amc", ".asf"])
def test_a_2gb_binary_file_is_refused_from_its_first_bytes(tmp_path, suffix):
    path = tmp_path / f"huge{suffix}"
    with open(path, "wb") as f:
        f.write(b"HIERARCHY\n\x00\x01\x02")
        f.truncate(2 << 30)  # sparse: costs no disk

    def read():
        with pytest.raises(ParseError, match="binary"):
            read_asf(path) if suffix == ".asf" else load_clip(path, asf=EXAMPLES / "09-run.asf" if suffix == ".amc" else None)

    bounded(read, 1.0, 64 * MB)


def test_c3d_parameter_loop_ends(tmp_path):
    """A record whose next-record offset points at itself looped forever, growing memory."""
    path = tmp_path / "loop.c3d"
    for offset in (-7, -100, 1):
        path.write_bytes(crafted.c3d_parameter_loop(offset))
        assert path.stat().st_size == 1536

        def read():
            from mocodec.formats.c3d import read_c3d

            with pytest.raises(ParseError, match="does not point forward"):
                read_c3d(path)

        bounded(read, 1.0, 64 * MB)
