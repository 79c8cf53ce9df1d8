"""Archives at scale: every core, what is kept when encoding stops, collections that grow (and
survive kill -9 at every step), hostile indexes, and a Dask cluster (issue 13)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import default_sigint

from mocodec.codec.errors import CorruptDataError, FormatError, InvalidParameterError
from mocodec.formats.bvh import read_bvh, write_bvh
from mocodec.formats.collection import INDEX_NAME, Collection, read_index
from mocodec.formats.container import Archive
from mocodec.tools.batch import describe_plan
from mocodec.tools.cli import main

SHORT = 30  # frames per test clip: the encoder's fixed cost, not its speed, is what these tests spend


def short_clips(data_dir, folder: Path, count: int, first: int = 0) -> Path:
    """``count`` Bandai clips cut to SHORT frames, as BVH files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for src in sorted((data_dir / "bandai_namco").glob("*.bvh"))[first : first + count]:
        write_bvh(read_bvh(src).frames(0, SHORT), folder / src.name)
    return folder


def decoded(path) -> dict:
    with Archive(path) as a:
        return {n: a.decode(n) for n in a.names}


def same_motion(a: dict, b: dict):
    assert list(a) == list(b)
    for n in a:
        assert np.array_equal(a[n].rotations, b[n].rotations) and np.array_equal(a[n].translations, b[n].translations)


def collection_files(folder: Path) -> dict:
    """The index and the shards it names, as bytes: what a collection is (leftovers aside)."""
    out = {INDEX_NAME: (folder / INDEX_NAME).read_bytes()}
    for s in read_index(folder):
        out[s.file] = (folder / s.file).read_bytes()
    return out


@pytest.fixture(scope="module")
def clips(data_dir, tmp_path_factory):
    """Three folders of short clips: ``a`` (2), ``b`` (4, the growth), ``many`` (10)."""
    base = tmp_path_factory.mktemp("clips")
    return {"a": short_clips(data_dir, base / "a", 2), "b": short_clips(data_dir, base / "b", 4, first=2),
            "many": short_clips(data_dir, base / "many", 10, first=6)}


# -- every core, and what encode prints ------------------------------------------------------------

def test_jobs_give_the_same_file_and_the_bytes_add_up(clips, tmp_path, capsys):
    one, two = tmp_path / "one.mch5", tmp_path / "two.mch5"
    assert main(["encode", str(clips["b"]), str(one), "--jobs", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert main(["encode", str(clips["b"]), str(two), "--jobs", "2"]) == 0
    text = capsys.readouterr().out
    assert one.read_bytes() == two.read_bytes()
    # each clip's cost in the file and the shared bytes, once, are the file
    shared = report["shared"]
    assert sum(c["bytes"] for c in report["clips"]) + sum(shared.values()) == report["file_bytes"] == one.stat().st_size
    assert all(c["bytes"] < c["encoded_bytes"] for c in report["clips"])  # shared skeletons and the dictionary taken out
    with Archive(one) as a:
        assert [a.info(n)["bytes"] for n in a.names] == [c["bytes"] for c in report["clips"]]
    lines = text.splitlines()
    assert sum(line.startswith("[") for line in lines) == 4  # one line per clip as it finishes
    assert lines[-1].split() == ["=", "file", f"{one.stat().st_size:,}"]
    assert "every frame a key" in text and "keyframes" not in text


def test_the_plan_is_printed_as_the_file_stores_it(clips, tmp_path, capsys):
    meta = {"keyframe_count": 30, "frame_count": 30, "residuals": True}
    assert describe_plan(meta, "lri-greedy") == "every frame a key"
    assert describe_plan(meta | {"keyframe_count": 7}, "lri-greedy") == "7 keys by lri-greedy plus residuals"
    assert describe_plan(meta | {"keyframe_count": 7, "residuals": False}, "uniform") == "7 keys by uniform, keys only"
    src = next(clips["a"].glob("*.bvh"))
    assert main(["encode", str(src), str(tmp_path / "k.mch5"), "--keyframes", "6", "--method", "uniform", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["clips"][0]
    assert row["keyframes"] < row["frames"] and row["plan"] == f"{row['keyframes']} keys by uniform plus residuals"
    assert main(["encode", str(src), str(tmp_path / "o.mch5"), "--no-residuals", "--max-error", "5mm", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["clips"][0]
    assert row["plan"].endswith(", keys only") or row["plan"] == "every frame a key"


def test_progress_lines_in_a_log(clips, tmp_path, capsys):
    """Not a terminal: plain progress lines on stderr with --json (stdout stays JSON)."""
    assert main(["encode", str(clips["a"]), str(tmp_path / "x.mch5"), "--json", "--jobs", "2"]) == 0
    out, err = capsys.readouterr()
    assert [line.split()[:2] for line in err.splitlines()] == [["encode:", "1/2"], ["encode:", "2/2"]]
    assert len(json.loads(out)["clips"]) == 2


# -- stopping halfway --------------------------------------------------------------------------------

def test_ctrl_c_keeps_finished_clips_and_resume_writes_the_uninterrupted_file(clips, tmp_path, capsys):
    out = tmp_path / "many.mch5"
    proc = subprocess.Popen([sys.executable, "-m", "mocodec.tools.cli", "encode", str(clips["many"]), str(out), "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    seen = [proc.stdout.readline() for _ in range(3)]
    proc.send_signal(signal.SIGINT)
    rest, err = proc.communicate(timeout=120)
    assert all(line.startswith("[") for line in seen) and proc.returncode == 130, err
    partial = tmp_path / "many.partial.mch5"
    assert not out.exists() and partial.exists()
    assert "--resume" in err and str(partial) in err and "Traceback" not in err
    with Archive(partial) as a:
        kept = len(a.names)
        assert 3 <= kept < 10
    capsys.readouterr()
    assert main(["encode", str(clips["many"]), str(out)]) == 1  # a leftover is never dropped unasked
    assert "--resume" in capsys.readouterr().err and partial.exists()
    assert main(["encode", str(clips["many"]), str(out), "--resume", "--jobs", "2"]) == 0
    assert capsys.readouterr().out.count("resumed") == kept and not partial.exists()
    ref = tmp_path / "ref.mch5"
    assert main(["encode", str(clips["many"]), str(ref), "--jobs", "1"]) == 0
    assert out.read_bytes() == ref.read_bytes()


def test_a_failed_input_keeps_the_others_and_resume_goes_on(clips, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    for p in sorted(clips["b"].glob("*.bvh"))[:3]:
        (src / p.name).write_bytes(p.read_bytes())
    (src / "zz_bad.bvh").write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0\n}\n")
    out = tmp_path / "x.mch5"
    assert main(["encode", str(src), str(out), "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert "zz_bad.bvh, line 4" in err and "x.partial.mch5" in err and "--resume" in err and not out.exists()
    # resumed clips must be what this command makes
    assert main(["encode", str(src), str(out), "--resume", "--max-error", "1mm"]) == 1
    assert "max_error_mm 0.1 there, 1.0 here" in capsys.readouterr().err
    (src / "zz_bad.bvh").unlink()
    assert main(["encode", str(src), str(out), "--resume"]) == 0
    ref = tmp_path / "ref.mch5"
    assert main(["encode", str(src), str(ref), "--jobs", "2"]) == 0
    assert out.read_bytes() == ref.read_bytes()


# -- collections -------------------------------------------------------------------------------------

def test_a_collection_grows_and_reads_like_one_file(clips, tmp_path, capsys):
    coll = tmp_path / "coll"
    assert main(["encode", str(clips["a"]), "--into", str(coll)]) == 0
    capsys.readouterr()
    assert main(["encode", str(clips["b"]), "--into", str(coll), "--shard-clips", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [s["clips"] for s in report["shards"]] == [3, 1]
    assert sorted(p.name for p in coll.iterdir()) == [".lock", INDEX_NAME] + [f"shard-00000{i}.mch5" for i in range(3)]
    for s in report["shards"]:  # each shard adds up: its clips' frames and what they share
        rows = [c for c in report["clips"] if c["output"].endswith(s["file"])]
        assert sum(c["bytes"] for c in rows) + sum(s["shared"].values()) == s["file_bytes"] == (coll / s["file"]).stat().st_size
    one = tmp_path / "one.mch5"
    assert main(["encode", str(clips["a"]), str(clips["b"]), str(one)]) == 0
    with Archive(coll) as a, Archive(one) as b:
        assert isinstance(a, Collection) and a.names == b.names and len(a.names) == 6
        same_motion({n: a.decode(n) for n in a.names}, {n: b.decode(n) for n in b.names})
        name = a.names[3]
        assert a.frames_of(name) == SHORT and a.shard_of(name).file == "shard-000001.mch5"
        for x, y in zip(a.pose(name, 0.31), b.pose(name, 0.31)):
            assert np.array_equal(x, y)
        assert a.decode(name, 5, 12).frame_count == 7
    capsys.readouterr()
    assert main(["info", str(coll), "--json"]) == 0
    [info] = json.loads(capsys.readouterr().out)  # a list, one object per file
    assert len(info["clips"]) == 6 and info["file_bytes"] == sum(p.stat().st_size for p in coll.iterdir())
    assert main(["decode", str(coll), str(tmp_path / "bvh")]) == 0
    assert len(list((tmp_path / "bvh").glob("*.bvh"))) == 6
    # a name already in the collection is refused, unless --resume finds it is the same file and settings
    before = collection_files(coll)
    capsys.readouterr()
    assert main(["encode", str(clips["a"]), "--into", str(coll)]) == 1
    assert "unique in a collection" in capsys.readouterr().err
    assert main(["encode", str(clips["a"]), "--into", str(coll), "--resume"]) == 0
    assert "nothing to add" in capsys.readouterr().out and collection_files(coll) == before
    assert main(["encode", str(clips["a"]), "--into", str(coll), "--resume", "--max-error", "1mm"]) == 1
    assert "max_error_mm 0.1 there, 1.0 here" in capsys.readouterr().err and collection_files(coll) == before


KILLER = textwrap.dedent("""
    import contextlib, os, signal, sys
    from mocodec.formats import atomic, collection, container
    from mocodec.tools import batch, cli, cluster

    def die(*a, **k):
        os.kill(os.getpid(), signal.SIGKILL)

    point, argv = sys.argv[1], sys.argv[2:]
    if point == "mid-shard":  # inside the first shard's file: half its bytes written (write_archive
        real = container.atomic_writer  # builds the file in memory, then writes it in one go)

        @contextlib.contextmanager
        def half(path, mode="w"):
            with real(path, mode) as f:
                class Half:
                    def write(self, data):
                        f.write(data[: len(data) // 2])
                        f.flush()
                        die()
                yield Half()

        container.atomic_writer = half
    elif point == "after-a-shard":  # one shard complete, the next not begun
        write = batch.write_archive
        batch.write_archive = lambda *a, **k: (write(*a, **k), die())
    elif point == "before-index":  # every shard complete, no index written
        cluster.write_index = die
    elif point == "index-rename":  # the new index written and synced, not yet renamed
        rename = os.replace
        os.replace = lambda a, b: die() if str(b).endswith("index.mcc") else rename(a, b)
    elif point == "after-index":  # renamed: the collection has grown
        write = cluster.write_index
        cluster.write_index = lambda *a, **k: (write(*a, **k), die())
    sys.exit(cli.main(argv))
""")


@pytest.fixture(scope="module")
def grown(clips, tmp_path_factory):
    """A collection of ``a`` (the one before), and the same grown by ``b`` in two shards, uninterrupted."""
    base = tmp_path_factory.mktemp("grown")
    before = base / "before"
    assert main(["encode", str(clips["a"]), "--into", str(before)]) == 0
    after = base / "after"
    assert main(["encode", str(clips["a"]), "--into", str(after)]) == 0
    assert main(["encode", str(clips["b"]), "--into", str(after), "--shard-clips", "2"]) == 0
    return collection_files(before), collection_files(after), decoded(before)


@pytest.mark.parametrize("point", ["mid-shard", "after-a-shard", "before-index", "index-rename", "after-index", "external"])
def test_kill_9_at_any_point_leaves_the_collection_whole(point, clips, grown, tmp_path, capsys):
    before, after, before_motion = grown
    coll = tmp_path / "coll"
    coll.mkdir()
    for name, data in before.items():
        (coll / name).write_bytes(data)
    args = ["encode", str(clips["b"]), "--into", str(coll), "--shard-clips", "2", "--jobs", "1"]
    if point == "external":  # SIGKILL from outside, to the command and its workers, once a clip is done
        proc = subprocess.Popen([sys.executable, "-m", "mocodec.tools.cli", *args[:-1], "2"], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True, start_new_session=True)
        assert proc.stdout.readline().startswith("[")
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    else:
        r = subprocess.run([sys.executable, "-c", KILLER, point, *args], capture_output=True, text=True)
        assert r.returncode == -signal.SIGKILL, r.stderr
        left = {"mid-shard": ".shard-000001.mch5.*.tmp", "after-a-shard": "shard-000001.mch5",
                "before-index": "shard-000002.mch5", "index-rename": f".{INDEX_NAME}.*.tmp"}.get(point)
        assert left is None or list(coll.glob(left))  # killed where it was meant to be
    if point == "after-index" or (point == "external" and collection_files(coll) == after):
        assert collection_files(coll) == after  # grown whole (from outside, the kill may come after the last step)
    else:
        assert collection_files(coll) == before  # as it was: the same index and shards
        same_motion(decoded(coll), before_motion)
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    assert collection_files(coll) == after  # the result of an uninterrupted run, byte for byte
    if point in ("after-a-shard", "before-index", "index-rename"):
        assert "(resumed)" in capsys.readouterr().out  # shards written before the kill were kept, not encoded again


def test_one_writer_at_a_time(clips, tmp_path):
    import fcntl

    from mocodec.tools.cluster import encode_collection

    coll = tmp_path / "coll"
    coll.mkdir()
    with open(coll / ".lock", "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        with pytest.raises(InvalidParameterError, match="another mocodec is adding"):
            encode_collection([clips["a"]], coll)
    assert not (coll / INDEX_NAME).exists()


def test_a_hostile_index_is_refused_before_anything_is_read(grown, tmp_path):
    before, _, _ = grown

    def make(index: bytes | None = None, shards=None) -> Path:
        coll = tmp_path / f"c{len(list(tmp_path.iterdir()))}"
        coll.mkdir()
        for name, data in before.items():
            (coll / name).write_bytes(data)
        if index is not None:
            (coll / INDEX_NAME).write_bytes(index)
        return coll

    def index(doc) -> bytes:
        return raw(json.dumps(doc).encode())

    def raw(body: bytes) -> bytes:
        return f"mocodec-collection 1 {zlib.crc32(body):08x}\n".encode() + body

    good = json.loads(before[INDEX_NAME].partition(b"\n")[2])
    entry = good["shards"][0]
    cases = {
        "absolute path": [entry | {"file": "/etc/passwd"}],
        "a separator": [entry | {"file": "sub/shard-000000.mch5"}],
        "dot dot": [entry | {"file": "..shard.mch5"}],
        "not .mch5": [entry | {"file": "index.mcc"}],
        "clip name with a separator": [entry | {"clips": ["../x"] + entry["clips"][1:]}],
        "clip name with a control character": [entry | {"clips": ["a\x1b[2J"] + entry["clips"][1:]}],
        "bytes not an integer": [entry | {"bytes": "12"}],
        "frames missing": [{k: v for k, v in entry.items() if k != "frames"}],
        "a shard twice": [entry, entry],
    }
    for why, shards in cases.items():
        with pytest.raises(FormatError):
            Archive(make(index({"shards": shards})))
    with pytest.raises(FormatError, match="does not parse"):
        Archive(make(raw(b"[" * 100_000 + json.dumps({"shards": [entry]}).encode() + b"]" * 100_000)))
    coll = make()  # a shard that is a FIFO: refused, never opened (opening one would block)
    (coll / entry["file"]).unlink()
    os.mkfifo(coll / entry["file"])
    with Archive(coll) as a, pytest.raises(FormatError, match="not a regular file"):
        a.decode(a.names[0])
    coll = make()  # a shard grown by a byte: its size is not the index's
    with open(coll / entry["file"], "ab") as f:
        f.write(b"\0")
    with Archive(coll) as a, pytest.raises(CorruptDataError, match="truncated or replaced"):
        a.decode(a.names[0])


def test_every_flipped_byte_of_an_index_is_reported(grown, tmp_path):
    before, _, motion = grown
    data = before[INDEX_NAME]
    coll = tmp_path / "c"
    coll.mkdir()
    for name, content in before.items():
        (coll / name).write_bytes(content)
    rejected = 0
    for pos in range(len(data)):
        bad = bytearray(data)
        bad[pos] ^= 0x04
        (coll / INDEX_NAME).write_bytes(bytes(bad))
        try:
            same_motion(decoded(coll), motion)  # decodes only as the very same motion
        except FormatError:
            rejected += 1
    assert rejected == len(data)  # the index's CRC-32 covers every byte after its first line, which is checked whole


# -- a Dask cluster ----------------------------------------------------------------------------------

def test_a_local_dask_cluster_writes_the_shards_a_local_run_writes(clips, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from mocodec.tools.cluster import encode_collection

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = encode_collection([clips["b"]], tmp_path / "dask", client=client, shard_clips=2)
        assert len(res["shards"]) == 2 and len(res["rows"]) == 4
    local = encode_collection([clips["b"]], tmp_path / "local", jobs=1, shard_clips=2)
    assert [w["shard"] for w in local["shards"]] == [w["shard"] for w in res["shards"]]
    assert collection_files(tmp_path / "dask") == collection_files(tmp_path / "local")
    same_motion(decoded(tmp_path / "dask"), decoded(tmp_path / "local"))
