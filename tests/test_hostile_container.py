"""Hostile containers (issue 9): every reproducer is one clean error naming the file, nothing is
written outside the output asked for, memory stays bounded and nothing hangs; decode never
replaces a file unless asked, and never a clip's source; outputs survive a full disk, a killed
writer and a second writer."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from mocodec.codec import errors
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.formats import atomic
from mocodec.formats.bvh import read_bvh
from mocodec.formats.container import Archive, clip_name_problem, write_archive
from mocodec.formats.names import NAME_MAX_BYTES, clip_name
from mocodec.tools.cli import main

VECTORS = Path(__file__).parent / "vectors"
INVALID = VECTORS / "invalid"
MANIFEST = json.loads((INVALID / "manifest.json").read_text())
sys.path.insert(0, str(VECTORS))
import hostile  # noqa: E402

# memory a hostile file may make a decode allocate (Python and numpy allocations): the largest
# limit of SPEC 7.1 a tiny file can reach is a 64 MiB metadata frame without a stated size
MEMORY = 80 << 20
SECONDS = 5.0


@pytest.mark.parametrize("name", sorted(MANIFEST), ids=sorted(MANIFEST))
def test_hostile_file_is_one_clean_error_in_bounded_time_and_memory(name, tmp_path, capsys):
    path = INVALID / name
    want = MANIFEST[name]
    sentinel = Path(hostile.ABSOLUTE_NAME + ".bvh")
    before = sentinel.stat().st_mtime_ns if sentinel.exists() else None
    tracemalloc.start()
    t = time.perf_counter()
    try:
        with pytest.raises(getattr(errors, want["error"]), match=want["match"]):
            with Archive(path) as a:
                for n in a.names:
                    a.info(n)
                    a.decode(n)
                for f in a.files:  # a lossless file's stored source files (SPEC 11)
                    a.read_file(f)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t < SECONDS
    assert peak < MEMORY, f"{name}: {peak / 2**20:.0f} MiB"
    # the command line: one line naming the file, exit 1, and nothing written anywhere (info
    # reads the metadata, not the chunks: a damaged chunk is decode's to find)
    out = tmp_path / "out" / "clips"
    (tmp_path / "out").mkdir()
    for argv in (["info", str(path)], ["info", "--json", str(path)], ["decode", str(path), str(out)],
                 ["restore", str(path), str(tmp_path / "out" / "files")]):
        if argv[0] != "restore" and "sha256" in name:
            continue  # a source file's SHA-256 is restore's to check; its motion decodes
        status = main(argv)
        err = capsys.readouterr().err
        if status == 0 and argv[0] == "info" and ("chunk" in name or name.startswith("tier_")):  # a tier frame is a chunk
            continue
        if argv[0] == "restore" and not name.startswith("lossless_"):
            continue  # no source files: restore says so (another test)
        assert status == 1 and err.count("\n") == 1 and str(path) in err and "Traceback" not in err and "\x1b" not in err, err
    assert not any(tmp_path.rglob("*.bvh"))
    assert (sentinel.stat().st_mtime_ns if sentinel.exists() else None) == before


def test_every_hostile_case_is_a_vector():
    made = hostile.cases(VECTORS / "valid" / "run30_default.mch5", VECTORS / "valid" / "archive_shared_skeleton.mch5",
                         VECTORS / "valid" / "archive_dictionary.mch5")
    assert set(made) <= set(MANIFEST) and len(made) >= 60
    for name in made:
        assert (INVALID / name).exists()


def _child(code: str, *args, timeout: float = 120):
    """Run ``code`` in a fresh Python; (exit status, stderr, peak RSS in MiB)."""
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.kill()
            os.wait4(p.pid, 0)
            pytest.fail(f"timed out after {timeout} s")
        time.sleep(0.05)
    return os.waitstatus_to_exitcode(status), p.stderr.read().decode(), usage.ru_maxrss / 1024


def test_the_command_line_stays_small_on_every_hostile_file(tmp_path):
    """The whole process, libhdf5 and zstd included (tracemalloc sees only Python's and numpy's
    allocations): before, the 3 GiB /frames of a 773-byte file and the zstd bombs took 1-3 GB."""
    code = textwrap.dedent("""
        import io, sys, contextlib
        from mocodec.tools.cli import main
        out = sys.argv[1]
        for f in sys.argv[2:]:
            # a source file's SHA-256 is restore's to check (its motion decodes)
            for argv in [["restore", f, out]] if "sha256" in f else (["info", f], ["decode", f, out]):
                err = io.StringIO()
                with contextlib.redirect_stderr(err):
                    code = main(argv)
                if (code, err.getvalue()) == (0, "") and argv[0] == "info" and ("chunk" in f or "/tier_" in f):
                    continue  # info reads no chunk (a tier frame is a tiered clip's chunk)
                if code != 1 or err.getvalue().count("\\n") != 1:
                    print(f, argv[0], code, repr(err.getvalue()), file=sys.stderr)
                    sys.exit(3)
    """)
    files = [str(INVALID / n) for n in sorted(MANIFEST)]
    status, err, rss = _child(code, str(tmp_path / "decoded"), *files)
    assert status == 0, err
    assert rss < 400, f"peak RSS {rss:.0f} MiB"
    assert not (tmp_path / "decoded").exists()


def test_external_storage_in_a_fifo_does_not_block(tmp_path):
    """Before: `info` opened the FIFO and waited for a writer forever."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    path = tmp_path / "fifo.mch5"
    base = VECTORS / "valid" / "run30_default.mch5"
    hostile.save(path, hostile.load(base), frames_dataset=hostile.external_storage(str(fifo), 4096))
    t = time.monotonic()
    status, err, _ = _child("import sys; from mocodec.tools.cli import main; sys.exit(main(sys.argv[1:]))", "info",
                            str(path), timeout=60)
    assert status == 1 and "outside the file" in err and str(path) in err, err
    assert time.monotonic() - t < 60
    # and a FIFO named as the archive itself is refused before it is opened
    with pytest.raises(errors.InputNotFoundError, match="not a regular file"):
        Archive(fifo)


# -- names ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("raw", ["walk", "../../etc/x", "/abs/path", "a\x00b", "red\x1b[31m\nline", "", ".", "..",
                                 "x" * 500, "é" * 150, "tab\tand space", "\u202eevil", "a/b\\c.d e", "___"])
def test_the_writer_makes_only_names_the_reader_accepts(raw):
    name = clip_name(raw, set())
    assert clip_name_problem(name) is None, (raw, name)
    assert len(name.encode()) <= NAME_MAX_BYTES


def test_names_are_unique_and_kept_when_good():
    taken: set = set()
    assert [clip_name(n, taken) for n in ("walk", "walk", "walk.bvh", "walk")] == ["walk", "walk_2", "walk_bvh", "walk_3"]


def test_a_shown_name_is_escaped(tmp_path, capsys):
    """A name from a file never reaches the terminal raw: the reader refuses control characters,
    and an unknown --clip is echoed escaped."""
    src = VECTORS / "valid" / "run30_default.mch5"
    assert main(["decode", str(src), str(tmp_path / "x.bvh"), "--clip", "evil\x1b[2J"]) == 1
    err = capsys.readouterr().err
    assert "\x1b" not in err and "evil\\x1b[2J" in err


# -- decode never replaces what it should not ----------------------------------------------------

@pytest.fixture
def originals(tmp_path):
    """A folder of three BVH sources and their archive (its metadata names each source)."""
    folder = tmp_path / "originals"
    folder.mkdir()
    clip = read_bvh(VECTORS / "valid" / "run30.bvh")
    for i in range(3):
        (folder / f"take{i}.bvh").write_bytes((VECTORS / "valid" / "run30.bvh").read_bytes() + b"\n" * i)
    archive = tmp_path / "takes.mch5"
    assert main(["encode", str(folder), str(archive)]) == 0
    return folder, archive, clip


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_a_collection_clip_name_is_checked_like_a_file_s_and_shown_escaped(tmp_path, capsys):
    import shutil
    import zlib

    coll = tmp_path / "coll"
    shutil.copytree(VECTORS / "valid" / "collection", coll)
    _, _, body = (coll / "index.mcc").read_bytes().partition(b"\n")
    doc = json.loads(body)
    for bad, why in (("x\x1b[2J\nmore", "control character"), ("../../etc/x", "path separator"), ("..", "'..'")):
        doc["shards"][0]["clips"][0] = bad
        text = json.dumps(doc).encode()
        (coll / "index.mcc").write_bytes(f"mocodec-collection 1 {zlib.crc32(text):08x}\n".encode() + text)
        with pytest.raises(errors.FormatError, match=why):
            Archive(coll)
        assert main(["decode", str(coll), str(tmp_path / "out")]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "\x1b" not in err and why in err, err
    assert not (tmp_path / "out").exists() and not list(tmp_path.rglob("*.bvh"))


def test_decode_into_the_folder_of_originals_replaces_nothing(originals, capsys):
    folder, archive, _ = originals
    before = _snapshot(folder)
    capsys.readouterr()
    for force in ([], ["--force"]):
        assert main(["decode", str(archive), str(folder), *force]) == 1
        err = capsys.readouterr().err
        assert "is the source file" in err and "even with --force" in err
        assert _snapshot(folder) == before


def test_decode_onto_one_original_is_refused_even_with_force(originals, capsys):
    folder, archive, _ = originals
    target = folder / "take1.bvh"
    before = target.read_bytes()
    assert main(["decode", str(archive), str(target), "--clip", "take0", "--force"]) == 1
    assert "is the source file" in capsys.readouterr().err
    assert target.read_bytes() == before


def test_an_existing_file_needs_force_and_every_output_is_checked_first(originals, tmp_path, capsys):
    _, archive, _ = originals
    out = tmp_path / "decoded"
    out.mkdir()
    (out / "take2.bvh").write_text("mine")  # the last output exists: the first two must not be written either
    assert main(["decode", str(archive), str(out)]) == 1
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["take2.bvh"]
    assert main(["decode", str(archive), str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["take0.bvh", "take1.bvh", "take2.bvh"]
    assert (out / "take2.bvh").read_text() != "mine"


def test_a_file_with_the_source_name_but_other_bytes_is_not_the_source(originals, tmp_path, capsys):
    """Name and size identify a source; a hash, where the metadata has one, decides."""
    folder, _, clip = originals
    src = folder / "take0.bvh"
    record = atomic.source_record(src)
    enc = encode(clip, EncoderSettings(), source=record)
    archive = tmp_path / "hashed.mch5"
    write_archive(archive, [enc])
    other = tmp_path / "other"
    other.mkdir()
    twin = other / "take0.bvh"
    data = bytearray(src.read_bytes())
    data[-2] ^= 1  # same name and size, other bytes
    twin.write_bytes(bytes(data))
    assert atomic.is_source(src, record) and not atomic.is_source(twin, record)
    assert main(["decode", str(archive), str(twin), "--force"]) == 0
    assert main(["decode", str(archive), str(src), "--force"]) == 1
    assert "same SHA-256" in capsys.readouterr().err


def test_frames_out_of_range_are_errors_and_negative_counts_from_the_end(tmp_path, capsys):
    src = VECTORS / "valid" / "run30_default.mch5"
    out = tmp_path / "x.bvh"
    assert main(["decode", str(src), str(out), "--frames", "-10:"]) == 0
    assert read_bvh(out).frame_count == 10
    with Archive(src) as a:
        np.testing.assert_allclose(read_bvh(out).translations[:, 0], a.decode("run30", 20, 30).translations[:, 0], atol=1e-6)
    for bad in ("0:31", "25:20", "-31:", "5:5", "x"):
        assert main(["decode", str(src), str(tmp_path / "y.bvh"), "--frames", bad]) == 1
        assert "--frames" in capsys.readouterr().err
    assert not (tmp_path / "y.bvh").exists()


# -- outputs: a full disk, a killed writer, two writers, a read-only folder ---------------------

@pytest.fixture
def encoded():
    return [encode(read_bvh(VECTORS / "valid" / "walk20.bvh"))]


def test_a_full_disk_is_one_error_naming_the_output_and_the_old_file_stays(tmp_path, encoded, monkeypatch, capsys):
    out = tmp_path / "walk.mch5"
    out.write_bytes(b"the old file")

    class Full:
        def __init__(self, *a, **k):
            pass

        def write(self, data):
            raise OSError(28, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(atomic, "open", Full, raising=False)
    with pytest.raises(errors.OutputError, match="walk.mch5: could not be written .No space left on device.") as e:
        write_archive(out, encoded)
    assert e.value.path == str(out) and isinstance(e.value, OSError)
    assert out.read_bytes() == b"the old file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mch5"]  # no temporary, no lock left


def _mount_tiny(folder: Path) -> bool:
    if os.geteuid() != 0 or sys.platform != "linux":
        return False
    folder.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(folder)], capture_output=True).returncode == 0


def test_a_really_full_disk(tmp_path):
    """On a 64 KiB tmpfs when this machine lets the tests mount one (root on Linux): before, a
    two-line internal error, then a segfault (exit 139)."""
    disk = tmp_path / "tiny"
    if not _mount_tiny(disk):
        pytest.skip("cannot mount a tiny file system here")
    try:
        st = os.statvfs(disk)
        (disk / "filler").write_bytes(os.urandom(st.f_bavail * st.f_frsize - 8192))  # 8 KiB left
        out = disk / "out.mch5"
        src = Path(__file__).parent.parent / "tools" / "examples" / "09_06-run.amc"
        status, err, _ = _child("import sys; from mocodec.tools.cli import main; sys.exit(main(sys.argv[1:]))",
                                "encode", str(src), str(out))
        assert status == 1 and err.count("\n") == 1 and str(out) in err and "No space left" in err, err
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


HOLD = textwrap.dedent("""
    import sys, time
    from mocodec.formats.atomic import atomic_path, check_output
    check_output(sys.argv[1])
    if sys.argv[2] == "write":
        with atomic_path(sys.argv[1]) as tmp:
            tmp.write_bytes(b"partial")
            print("writing", flush=True)
            time.sleep(60)
    print("holding", flush=True)
    time.sleep(60)
""")


def _holder(target, mode):
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(target), mode], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() in ("writing", "holding")
    return p


def test_a_second_writer_of_one_output_fails_clearly(tmp_path, encoded, capsys, monkeypatch):
    from mocodec.tools import batch

    out = tmp_path / "walk.mch5"
    p = _holder(out, "hold")
    try:
        with pytest.raises(errors.OutputError, match="another mocodec process is writing it"):
            write_archive(out, encoded)
        src = tmp_path / "walk.bvh"
        src.write_bytes((VECTORS / "valid" / "walk20.bvh").read_bytes())
        encodes = []
        monkeypatch.setattr(batch, "encode", lambda *a, **k: encodes.append(1) or encode(*a, **k))
        assert main(["encode", "--jobs", "1", str(src), str(out)]) == 1
        assert "another mocodec process is writing it" in capsys.readouterr().err
        assert encodes == []  # said before the work, not after it
    finally:
        p.kill()
        p.wait()
    write_archive(out, encoded)  # the lock went with its process
    assert Archive(out).names == ["walk20"]


def test_a_killed_writer_leaves_nothing_the_next_write_does_not_clean(tmp_path, encoded):
    out = tmp_path / "walk.mch5"
    p = _holder(out, "write")
    p.send_signal(signal.SIGKILL)
    p.wait()
    left = sorted(q.name for q in tmp_path.iterdir())
    assert any(n.startswith(".walk.mch5.") and n.endswith(".tmp") for n in left) and ".walk.mch5.lock" in left
    unrelated = tmp_path / ".walk.mch5.notours.tmp"
    unrelated.write_text("someone else's")
    write_archive(out, encoded)
    assert sorted(q.name for q in tmp_path.iterdir()) == [".walk.mch5.notours.tmp", "walk.mch5"]


def test_a_folder_that_cannot_be_written_is_said_up_front_naming_the_target(tmp_path, encoded, monkeypatch):
    folder = tmp_path / "readonly"
    folder.mkdir()
    out = folder / "walk.mch5"
    if os.geteuid() == 0:  # root writes through permissions: the kernel's answer, simulated
        real = os.open

        def refuse(path, *a, **k):
            if str(path).startswith(str(folder)):
                raise PermissionError(13, "Permission denied")
            return real(path, *a, **k)

        monkeypatch.setattr(atomic.os, "open", refuse)
    else:
        folder.chmod(0o500)
    try:
        with pytest.raises(errors.OutputError) as e:
            atomic.check_output(out)
        assert str(out) in str(e.value) and ".tmp" not in str(e.value) and "Permission denied" in str(e.value)
        with pytest.raises(errors.OutputError, match="cannot write in the folder"):
            write_archive(out, encoded)
    finally:
        folder.chmod(0o700)


# -- spec-valid files without the optional fields ------------------------------------------------

def test_info_reads_a_file_without_the_informative_fields(capsys):
    path = VECTORS / "valid" / "run30_no_informative.mch5"
    assert main(["info", str(path)]) == 0
    assert "run30: 30 frames" in capsys.readouterr().out
    assert main(["info", "--json", str(path)]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert "keyframe_count" not in info["clips"][0] and info["clips"][0]["frame_count"] == 30
