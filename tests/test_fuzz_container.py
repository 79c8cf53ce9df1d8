"""Fuzz the container decoder with hypothesis (about a minute): mutated valid vectors, bytes and
structured (catalog and metadata fields, index rows, HDF5 attributes, with valid checksums),
through `Archive` and the `mocodec` command; every input is a clean error or the seed's motion,
within time and memory (benchmarks/fuzz_container.py says exactly what is checked). The long run
is ``python benchmarks/fuzz_container.py --hours N`` (and ``--bits``: every bit of a vector);
every failure it saves to tests/fuzz/found/ is replayed here."""

import random
import sys
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import fuzz_container  # noqa: E402

FOUND = sorted(fuzz_container.FOUND.glob("mch5-*.mch5")) if fuzz_container.FOUND.exists() else []
SEEDS = fuzz_container.seeds()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz_container")
    fuzz_container.check(SEEDS[0][1], tmp, time_limit=600, memory_mib=1e6)  # imports and caches first
    return tmp


@settings(max_examples=120, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(seed=st.sampled_from(range(len(SEEDS))), salt=st.integers(0, 2**32 - 1))
def test_mutated_containers_are_refused_or_decode_to_the_seed(work, seed, salt):
    data, ops = fuzz_container.mutate(random.Random(salt), SEEDS[seed][1])
    failure = fuzz_container.check(data, work)
    assert failure is None, f"{SEEDS[seed][0]} with {ops!r:.300}: {failure}"


@pytest.mark.parametrize("path", FOUND, ids=[p.name for p in FOUND])
def test_every_saved_failure_is_fixed(work, path):
    assert fuzz_container.check(path.read_bytes(), work) is None


def test_every_seed_passes_unchanged(work):
    for name, data in SEEDS:
        assert fuzz_container.check(data, work) is None, name
