"""formats.dataset.Windows: windows of frames decoded on the fly, as a DataLoader takes them."""

from __future__ import annotations

import multiprocessing
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.errors import InvalidParameterError
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.dataset import Windows
from mocodec.formats.load import load_clip

COLLECTION = Path(__file__).parent / "vectors" / "valid" / "collection"


@pytest.fixture(scope="module")
def archive(tmp_path_factory, data_dir):
    """Three real clips, one in 64-frame chunks (windows cross chunk boundaries)."""
    path = tmp_path_factory.mktemp("windows") / "three.mch5"
    clips = [load_clip(data_dir / "hdm05/amc/HDM_bd_hopBothLegs1hops_001_120.amc"),
             load_clip(data_dir / "bandai_namco/dataset-1_walk_normal_001.bvh"),
             load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")]
    write_archive(path, [encode(clips[0]), encode(clips[1]), encode(clips[2], EncoderSettings(chunk_frames=64))])
    return path


def _expected(path, name, a, b):
    with Archive(path) as arc:
        clip = arc.decode(name, a, b)
    return clip.rotations, clip.translations


def test_every_window_at_a_stride_is_the_decoded_frames(archive):
    ds = Windows(archive, length=50, stride=40, dtype=np.float64)
    with Archive(archive) as a:
        frames = [a.decoder(n).frame_count for n in a.names]
    assert len(ds) == sum((f - 50) // 40 + 1 for f in frames)
    seen = set()
    for i in range(len(ds)):
        item = ds[i]
        c, start = item["clip"], item["start"]
        assert start % 40 == 0 and start + 50 <= frames[c]
        seen.add((c, start))
        r, t = _expected(archive, ds.names[c], start, start + 50)
        assert item["rotations"].shape == r.shape and item["translations"].shape == t.shape
        np.testing.assert_array_equal(item["rotations"], r)  # sign-continuous across chunks too
        np.testing.assert_array_equal(item["translations"], t)
    assert len(seen) == len(ds)
    assert ds[-1]["start"] == ds[len(ds) - 1]["start"]
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_random_windows_are_fixed_by_the_seed_and_lie_inside_their_clips(archive):
    a, b = Windows(archive, length=64, count=200, seed=3), Windows(archive, length=64, count=200, seed=3)
    other = Windows(archive, length=64, count=200, seed=4)
    assert [a.window(i) for i in range(200)] == [b.window(i) for i in range(200)]
    assert [a.window(i) for i in range(200)] != [other.window(i) for i in range(200)]
    assert (a.start >= 0).all() and (a.start + 64 <= a.frames[a.clip]).all()
    assert len(set(a.clip.tolist())) == 3  # every clip drawn
    item = a[17]
    assert item["rotations"].dtype == np.float32 and item["rotations"].shape[0] == 64
    r, _ = _expected(archive, a.names[item["clip"]], item["start"], item["start"] + 64)
    np.testing.assert_allclose(item["rotations"], r, atol=1e-7)


def _items(ds, idx):
    """Windows ``idx`` in a worker, and the process that opened the file they came from."""
    return [(ds[i]["rotations"], ds._pid) for i in idx]


def test_worker_processes_open_their_own_file(archive):
    ds = Windows(archive, length=32, count=40, seed=1)
    want = [ds[i]["rotations"] for i in range(10)]  # the parent's archive is open now
    parent = id(ds._archive)
    assert ds._pid == os.getpid()
    copy = pickle.loads(pickle.dumps(ds))  # spawn-style workers get the dataset pickled: no open file in it
    assert copy._archive is None
    np.testing.assert_array_equal(copy[3]["rotations"], want[3])
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as pool:  # fork-style workers inherit the parent's open file: they must not use it
        got = pool.starmap(_items, [(ds, range(0, 5)), (ds, range(5, 10))])
    for (r, opener), w in zip([x for part in got for x in part], want):
        np.testing.assert_array_equal(r, w)
        assert opener != os.getpid()  # each worker opened the file itself
    assert ds._pid is not None and id(ds._archive) == parent


def test_a_collection_reads_like_a_file():
    ds = Windows(COLLECTION, length=8, stride=4, dtype=np.float64)
    with Archive(COLLECTION) as coll:
        assert len(ds) == sum(max(0, (coll.frames_of(n) - 8) // 4 + 1) for n in coll.names)
        for i in (0, len(ds) // 2, len(ds) - 1):
            c, a = ds.window(i)
            np.testing.assert_array_equal(ds[i]["rotations"], coll.decode(ds.names[c], a, a + 8).rotations)


def test_bad_parameters_are_one_clear_error(archive):
    with pytest.raises(InvalidParameterError, match="no clip has 100000 frames"):
        Windows(archive, length=100_000)
    with pytest.raises(InvalidParameterError, match="length must be"):
        Windows(archive, length=0)
    with pytest.raises(InvalidParameterError, match="stride must be"):
        Windows(archive, length=10, stride=0)
    with pytest.raises(InvalidParameterError, match="no clip named"):
        Windows(archive, length=10, clips=["nope"])


def test_windows_read_a_url_fetching_only_their_chunks(archive):
    pytest.importorskip("fsspec")
    from rangeserver import serve

    with serve(archive.parent) as (url, counter):
        ds = Windows(f"{url}/{archive.name}", length=32, count=20, seed=2, dtype=np.float64)
        local = Windows(archive, length=32, count=20, seed=2, dtype=np.float64)
        for i in range(len(ds)):
            np.testing.assert_array_equal(ds[i]["rotations"], local[i]["rotations"])
        assert counter.bytes <= archive.stat().st_size  # each chunk fetched at most once
