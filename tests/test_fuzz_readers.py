"""Fuzzing the readers (issue 9): mutants of real small files parse or give a clean error.

Hypothesis drives the targets and mutations of benchmarks/fuzz.py (the long run is that
script): every mutant of a BVH, an AMC, an ASF or a C3D must read, or raise a MocodecError with
a message, within a CPU-time limit and a memory budget. Every committed reproducer
(tests/fuzz/regressions, made by tests/fuzz/make_regressions.py) must give its recorded error
and line, and every input a long run saved (tests/fuzz/found) must now pass. Examples per
target: 500 by default (the file takes about a minute), MOCODEC_FUZZ_EXAMPLES to change it;
derandomized with no example database, so every run tries the same inputs.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocodec.codec.errors import MocodecError

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "benchmarks"))
import fuzz  # noqa: E402

REGRESSIONS = HERE / "fuzz" / "regressions"
MANIFEST = json.loads((REGRESSIONS / "manifest.json").read_text())
FOUND = sorted(p for p in (HERE / "fuzz" / "found").glob("*") if p.suffix != ".txt" and p.name != ".gitkeep")
EXAMPLES = int(os.environ.get("MOCODEC_FUZZ_EXAMPLES", "500"))
TIME_LIMIT = 5.0  # CPU seconds per input: a seed reads in 1-15 ms, a hang never ends
SIDE = 8192  # the ASF or AMC a target writes beside the input


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    fuzz.warm_up(fuzz.TARGETS, d)  # first reads import what they need, outside the limits
    for name, target in fuzz.TARGETS.items():
        for _, seed in target.seeds():
            assert fuzz.check(name, seed, d, time_limit=600, side_bytes=SIDE) is None
    return d


@pytest.mark.parametrize("rel", sorted(MANIFEST))
def test_regression_file_gives_its_clean_error(rel, tmp_dir):
    expected = MANIFEST[rel]
    name = rel.split("/")[0]
    data = (REGRESSIONS / rel).read_bytes()
    assert fuzz.check(name, data, tmp_dir, TIME_LIMIT, side_bytes=SIDE) is None
    with pytest.raises(MocodecError) as e:
        fuzz.TARGETS[name].run(data, tmp_dir)
    assert expected["error"] in str(e.value)
    assert getattr(e.value, "line", None) == expected["line"]
    assert str(tmp_dir) in str(e.value)  # names the file
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("path", FOUND or [pytest.param(None, marks=pytest.mark.skip(reason="no saved fuzz finds"))],
                         ids=[p.name for p in FOUND] or ["none"])
def test_saved_fuzz_find_now_passes(path, tmp_dir):
    name = path.name.split("-")[0]
    assert fuzz.check(name, path.read_bytes(), tmp_dir, TIME_LIMIT, side_bytes=SIDE) is None


def test_mutations_are_deterministic_and_do_change_the_input():
    seed = fuzz.TARGETS["bvh"].seeds()[0][1]
    ops = [("number", 5, b"nan"), ("swap", 3, 40), ("repeat", 7, 3), ("flip", 100, 2)]
    once = fuzz.apply(seed, ops)
    assert once == fuzz.apply(seed, ops) and once != seed
    assert b"nan" in once and len(once) > len(seed)
    assert fuzz.apply(seed, [("truncate", 10)]) == seed[:10]
    assert fuzz.apply(b"a 1.5 b", [("number", 0, b"\xc2\xb2")]) == b"a \xc2\xb2 b"


POS = st.integers(0, 1 << 20)
INDEX = st.integers(0, 1 << 16)
TEXT_OPS = st.one_of(
    st.tuples(st.just("flip"), POS, st.integers(0, 7)),
    st.tuples(st.just("insert"), POS, st.sampled_from(fuzz.NASTY) | st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("delete"), POS, st.sampled_from([1, 2, 8, 64, 512])),
    st.tuples(st.just("truncate"), POS),
    st.tuples(st.just("swap"), INDEX, INDEX),
    st.tuples(st.just("number"), INDEX, st.sampled_from(fuzz.NASTY)),
    st.tuples(st.just("repeat"), INDEX, st.sampled_from([2, 3, 10, 1000])),
)


def _ops(name: str):
    if fuzz.TARGETS[name].binary:
        head = st.integers(0, 1023) | POS  # headers and parameters sit in the first KiB
        one = st.one_of(
            st.tuples(st.just("flip"), head, st.integers(0, 7)),
            st.tuples(st.just("word16"), head, st.sampled_from(fuzz.WORDS16)),
            st.tuples(st.just("word32"), head, st.sampled_from(fuzz.WORDS32)),
            st.tuples(st.just("insert"), head, st.binary(min_size=1, max_size=8)),
            st.tuples(st.just("delete"), head, st.sampled_from([1, 2, 8, 64, 512])),
            st.tuples(st.just("truncate"), head),
        )
    else:
        one = TEXT_OPS | st.tuples(st.just("token"), INDEX, st.sampled_from(fuzz.WORDS[name] + fuzz.NASTY))
    return st.lists(one, min_size=1, max_size=4)


def _fuzz(name: str):
    seeds = fuzz.TARGETS[name].seeds()

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None, print_blob=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])
    @given(seed=st.sampled_from(seeds), ops=_ops(name))
    def run(tmp_dir, seed, ops):
        data = fuzz.apply(seed[1], ops)
        failure = fuzz.check(name, data, tmp_dir, TIME_LIMIT, side_bytes=SIDE)
        assert failure is None, f"{name} mutant of {seed[0]} by {ops!r}:\n{failure}"

    return run


test_fuzz_bvh = _fuzz("bvh")
test_fuzz_amc = _fuzz("amc")
test_fuzz_asf = _fuzz("asf")
test_fuzz_c3d = _fuzz("c3d")
