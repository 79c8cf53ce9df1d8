"""Reading archives from afar (a local HTTP server with range requests, fsspec's memory file
system, file objects): the same motion as a local read, and only the bytes asked for fetched."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mocodec.codec import errors
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.formats import sources
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

from rangeserver import serve

fsspec = pytest.importorskip("fsspec")

VECTORS = Path(__file__).parent / "vectors"
MANIFEST = json.loads((VECTORS / "invalid" / "manifest.json").read_text())
CLIPS = ("hdm05/amc/HDM_bd_hopBothLegs1hops_001_120.amc", "hdm05/amc/HDM_dg_grabHighR_011_120.amc",
         "bandai_namco/dataset-1_walk_normal_001.bvh", "bandai_namco/dataset-1_bow_angry_001.bvh")


@pytest.fixture(scope="module")
def archives(tmp_path_factory, data_dir):
    """A folder with a 100-clip archive (four real clips, each stored 25 times under its own
    name) and a 2,400-frame clip in 64-frame chunks, with the local decodes to compare with."""
    folder = tmp_path_factory.mktemp("served")
    encs = [encode(load_clip(data_dir / c)) for c in CLIPS]
    write_archive(folder / "many.mch5", [encs[i % len(encs)] for i in range(100)])
    walk = load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")
    long = walk.with_motion(np.tile(walk.rotations, (6, 1, 1))[:2400], np.tile(walk.translations, (6, 1, 1))[:2400])
    write_archive(folder / "long.mch5", [encode(long, EncoderSettings(chunk_frames=64))])
    return folder


def _stored(a: Archive, name: str) -> tuple[int, int]:
    """(bytes of the clip's metadata frame, bytes of all its frames)."""
    _, index, _ = a._dataset(name)
    return int(index[0, 1]), int(index[:, 1].sum())


def _structure_end(path) -> int:
    """Where /frames' bytes start: everything before is HDF5 structure, the catalog, the
    dictionary and the shared skeletons (the writer puts them first)."""
    import h5py

    with h5py.File(path, "r", locking=False) as f:  # as Archive opens it (libhdf5 wants one setting a file)
        return f["frames"].id.get_offset()


def test_one_clip_of_a_100_clip_archive_fetches_its_own_bytes_over_http(archives):
    path = archives / "many.mch5"
    with serve(archives) as (url, counter), Archive(path) as local:
        with Archive(f"{url}/many.mch5") as a:
            opened = counter.bytes
            # opening reads the structure at the start of the file: whole cache blocks of it
            block = sources.STRUCTURE_BLOCK
            assert opened <= -(-_structure_end(path) // block) * block
            assert len(a.names) == 100
            for name in (a.names[0], a.names[37], a.names[-1]):
                counter.reset()
                clip = a.decode(name)
                meta, stored = _stored(a, name)
                assert counter.bytes <= 1.2 * stored
                assert counter.requests <= 2  # the metadata frame, then the chunks in one range
                want = local.decode(name)
                np.testing.assert_array_equal(clip.rotations, want.rotations)
                np.testing.assert_array_equal(clip.translations, want.translations)


def test_a_frame_range_and_a_pose_fetch_only_their_chunks(archives):
    path = archives / "long.mch5"
    with serve(archives) as (url, counter), Archive(path) as local, Archive(f"{url}/long.mch5") as a:
        name = a.names[0]
        _, index, _ = a._dataset(name)
        dec = a.decoder(name)  # the metadata frame: read once
        chunk_bytes = index[1:, 1]
        assert dec.chunk_count >= 30
        for a_, b_ in ((640, 700), (1000, 1300)):
            counter.reset()
            part = a.decode(name, a_, b_)
            chunks = dec.chunks_of(a_, b_)
            assert len(chunks) <= 6 and counter.bytes == chunk_bytes[chunks[0] : chunks[-1] + 1].sum()
            assert counter.requests == 1
            np.testing.assert_array_equal(part.rotations, local.decode(name, a_, b_).rotations)
        c = dec.chunks_of(1500, 1501)[0]
        counter.reset()
        r, t = a.pose(name, 1500.5 / dec.rate)  # its chunk only
        assert counter.bytes == chunk_bytes[c] and counter.requests == 1
        r2, t2 = local.pose(name, 1500.5 / dec.rate)
        np.testing.assert_allclose(r, r2, atol=1e-15)
        np.testing.assert_allclose(t, t2, atol=1e-12)
        counter.reset()
        a.pose(name, 1500.25 / dec.rate)  # the same chunk again: decoded from the frame kept, no fetch
        a.pose(name, 1500.75 / dec.rate)
        assert counter.bytes == 0
        end = int(dec.starts[c + 1])
        counter.reset()
        a.pose(name, (end - 0.5) / dec.rate)  # across the boundary with the next chunk: that one more
        assert counter.bytes == chunk_bytes[c + 1] and counter.requests == 1


def test_memory_file_system_and_file_objects_read_like_local_files(archives):
    path = archives / "many.mch5"
    data = path.read_bytes()
    memory = fsspec.filesystem("memory")
    memory.pipe_file("/served/many.mch5", data)
    with Archive(path) as local:
        name = local.names[41]
        want = local.decode(name)
        for source in ("memory://served/many.mch5", io.BytesIO(data), memory.open("/served/many.mch5"),
                       open(path, "rb")):
            with Archive(source) as a:
                assert a.names == local.names
                got = a.decode(name)
                np.testing.assert_array_equal(got.rotations, want.rotations)
                np.testing.assert_allclose(a.pose(name, 0.25)[0], local.pose(name, 0.25)[0], atol=1e-15)
            if hasattr(source, "close"):
                assert not getattr(source, "closed", False)  # the caller's to close
                source.close()
    memory.rm("/served", recursive=True)


def test_a_server_without_range_requests_is_read_once_whole_with_a_warning(archives):
    path = archives / "many.mch5"
    with serve(archives, ranges=False) as (url, counter), Archive(path) as local:
        with pytest.warns(RuntimeWarning, match="ignores range requests"):
            a = Archive(f"{url}/many.mch5")
        with a:
            for name in (a.names[3], a.names[-1]):
                np.testing.assert_array_equal(a.decode(name).rotations, local.decode(name).rotations)
        assert counter.requests == 1 and counter.bytes == path.stat().st_size


def test_storage_options_reach_fsspec(archives, monkeypatch):
    seen = {}
    real = fsspec.core.url_to_fs

    def spy(url, **kwargs):
        seen.update(kwargs)
        return real(url, **kwargs)

    monkeypatch.setattr(fsspec.core, "url_to_fs", spy)
    with serve(archives) as (url, _):
        with Archive(f"{url}/many.mch5", storage_options={"headers": {"X-Test": "1"}}) as a:
            assert len(a.names) == 100
    assert seen == {"headers": {"X-Test": "1"}}


def test_bad_sources_are_one_clear_error(archives, tmp_path):
    with serve(archives) as (url, _):
        with pytest.raises(errors.InputNotFoundError, match="no such file"):
            Archive(f"{url}/absent.mch5")
    with pytest.raises(errors.InputNotFoundError, match="no such file"):
        Archive("memory://nothing/here.mch5")
    with pytest.raises(errors.InvalidParameterError, match="fsspec cannot open"):
        Archive("nosuchprotocol://host/a.mch5")
    with pytest.raises(errors.InvalidParameterError, match="URLs only"):
        Archive(archives / "many.mch5", storage_options={"anon": True})
    with pytest.raises(errors.InvalidParameterError, match="binary file object"):
        Archive(42)
    with pytest.raises(errors.InvalidParameterError, match="binary mode"):
        with open(archives / "many.mch5") as text:
            Archive(text)
    with pytest.raises(errors.FormatError, match="not a mocodec file"):
        Archive(io.BytesIO(b"\x89HDF\r\n\x1a\n" + bytes(100)))


REMOTE_INVALID = sorted(n for n in MANIFEST if n != "collection_shard_link_outside")  # a URL has no links


@pytest.mark.parametrize("name", REMOTE_INVALID, ids=REMOTE_INVALID)
def test_invalid_vectors_are_rejected_when_read_from_afar(name, tmp_path):
    """Every hostile or damaged file and collection fails with its documented error over HTTP too."""
    want = MANIFEST[name]
    src = VECTORS / "invalid" / name
    if src.is_dir():
        shutil.copytree(src, tmp_path / name)
    else:
        shutil.copy(src, tmp_path / name)
    size = sum(p.stat().st_size for p in tmp_path.rglob("*") if p.is_file())
    with serve(tmp_path) as (url, counter):
        with pytest.raises(getattr(errors, want["error"]), match=want["match"]):
            with Archive(f"{url}/{name}" + ("/" if src.is_dir() else "")) as a:
                for n in a.names:
                    a.decode(n)
                for f in a.files:  # a lossless file's stored source files (SPEC 11)
                    a.read_file(f)
        # the structure's cache blocks, then each frame asked for once (a small file's frames lie
        # in its first block too): bounded by the files' size
        assert counter.bytes <= 2 * size


def test_a_collection_reads_from_afar_like_one_local_file(tmp_path):
    valid = VECTORS / "valid"
    with serve(valid) as (url, counter), Archive(valid / "collection") as local:
        for where in (f"{url}/collection/", f"{url}/collection", f"{url}/collection/index.mcc",
                      "memory://vectors/collection"):
            if where.startswith("memory://"):
                memory = fsspec.filesystem("memory")
                for p in (valid / "collection").iterdir():
                    memory.pipe_file(f"/vectors/collection/{p.name}", p.read_bytes())
            counter.reset()
            with Archive(where) as a:
                assert a.names == local.names
                name = a.names[-1]  # in the last shard: the other is never fetched
                got, want = a.decode(name), local.decode(name)
                np.testing.assert_array_equal(got.rotations, want.rotations)
                np.testing.assert_array_equal(got.translations, want.translations)
                if not where.startswith("memory://"):
                    shards = sorted((valid / "collection").glob("*.mch5"))
                    assert counter.bytes <= (valid / "collection" / "index.mcc").stat().st_size + shards[-1].stat().st_size
    fsspec.filesystem("memory").rm("/vectors", recursive=True)


def test_a_file_truncated_after_opening_is_reported_not_decoded(archives, tmp_path):
    data = (archives / "many.mch5").read_bytes()
    with Archive(archives / "many.mch5") as local:
        last = local.names[-1]
    cut = io.BytesIO(data)
    with Archive(cut) as a:
        cut.truncate(len(data) - 100)  # the last clip's last bytes are gone
        with pytest.raises(errors.CorruptDataError, match="truncated"):
            a.decode(last)
        a.decode(a.names[0])  # the others still decode


def test_a_pose_reads_only_its_chunk(data_dir, tmp_path):
    clip = load_clip(data_dir / "cmu_asfamc/usc_csci520_starter/07_05-walk.amc")
    path = tmp_path / "walk.mch5"
    write_archive(path, [encode(clip, EncoderSettings(chunk_frames=64))])
    with Archive(path) as local:
        back = local.decode(local.names[0])
    with Archive(path) as a:
        name = a.names[0]
        _, index, _ = a._dataset(name)
        a.decoder(name)
        reads = []
        real = a._bytes_of
        a._bytes_of = lambda lo, hi: reads.append(hi - lo) or real(lo, hi)
        for i in (10, 150, 300):
            r, t = a.pose(name, i / clip.fps)
            np.testing.assert_allclose(np.abs(np.einsum("jk,jk->j", r, back.rotations[i])), 1.0, atol=1e-12)
            np.testing.assert_allclose(t, back.translations[i], atol=1e-12)
        assert reads == [int(index[1 + a.decoder(name).chunks_of(i, i + 1)[0], 1]) for i in (10, 150, 300)]
        a.pose(name, 11 / clip.fps)  # a second touch decodes the frame kept from the first
        assert len(reads) == 3


def test_info_and_decode_take_a_url(archives, tmp_path, capsys):
    from mocodec.formats.bvh import read_bvh
    from mocodec.tools.cli import main

    with serve(archives) as (url, counter), Archive(archives / "many.mch5") as local:
        assert main(["info", f"{url}/many.mch5", "--json"]) == 0
        info = json.loads(capsys.readouterr().out)
        info = info[0] if isinstance(info, list) else info  # one object per input
        assert len(info["clips"]) == 100 and info["file_bytes"] == (archives / "many.mch5").stat().st_size
        name = local.names[7]
        counter.reset()
        assert main(["decode", f"{url}/many.mch5", str(tmp_path / "one.bvh"), "--clip", name]) == 0
        # the clip, and every clip's metadata frame (decode checks that no output is a clip's source)
        metadata = sum(_stored(local, n)[0] for n in local.names)
        assert counter.bytes <= 1.2 * _stored(local, name)[1] + metadata + sources.STRUCTURE_BLOCK * 2
        back = read_bvh(tmp_path / "one.bvh")
        assert back.frame_count == local.decode(name).frame_count
        assert main(["info", f"{url}/absent.mch5"]) != 0
        assert "absent.mch5: no such file" in capsys.readouterr().err
