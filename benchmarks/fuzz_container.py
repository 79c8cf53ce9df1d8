"""Fuzz the container decoder: mutated valid vectors through `Archive` and the `mocodec` command.

    python benchmarks/fuzz_container.py --minutes 10          # byte and structured mutations
    python benchmarks/fuzz_container.py --bits                # every bit of the smallest vector, flipped

A run is a failure when an input makes the decoder raise anything but a `MocodecError`, decode
motion other than the seed's from frames whose checksums are the seed's (a flip the CRCs should
have caught), print more than one line or a traceback from the command line, exit with another
status than 0 or 1, write outside its output folder, take more than ``--time-limit`` seconds of
CPU time, or allocate more than ``--memory`` MiB (tracemalloc: Python's and numpy's allocations).

Mutations: bytes (flips, 16/32/64-bit words, truncation, insertion), and structured ones that an
attacker makes with valid checksums: a field of the catalog's JSON, of a clip's metadata or of a
shared skeleton replaced by a hostile value (huge, negative, NaN, the wrong type, a path), an
index row changed, an HDF5 attribute replaced. Every failure is saved to ``--out`` (default
tests/fuzz/found/) as a regression file with a ``.txt`` saying what failed; the default test run
reads every file there. tests/test_fuzz_container.py drives the same mutations with hypothesis.

The long-run harness of the readers (benchmarks/fuzz.py) registers this decoder as its "mch5"
target: `seeds`, `run` and `mutate` are what it needs.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import random
import signal
import struct
import sys
import tempfile
import time
import tracemalloc
import traceback
import zlib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
VECTORS = REPO / "tests" / "vectors"
sys.path.insert(0, str(VECTORS))
FOUND = REPO / "tests" / "fuzz" / "found"
SEED_NAMES = ("run30_default", "walk20_1mm_chunks", "archive_shared_skeleton", "archive_dictionary", "run30_keys_only")

# values that broke decoders before, for any field
HOSTILE = [0, -1, 1, 2**31, 2**63, 10**30, -(10**30), 1e-320, 1e308, float("nan"), float("inf"), -0.0, "", "abc",
           "../../x", "/etc/passwd", "a\x00b", "\x1b[2J", None, True, [], {}, [1, 2], [[0.0] * 3] * 2, {"a": 1},
           "x" * 300]


def seeds() -> list[tuple[str, bytes]]:
    return [(n, (VECTORS / "valid" / f"{n}.mch5").read_bytes()) for n in SEED_NAMES]


_expected_cache: dict = {}


def expected_motion() -> dict:
    """{(clip name, CRCs of its rows, the dictionary's CRC or None, its shared skeleton's CRC or
    None): (rotations, translations)} of every seed: decoded motion whose stored bytes are a
    seed's must be that seed's motion, bit for bit."""
    if not _expected_cache:
        import h5py

        for name, _ in seeds():
            path = VECTORS / "valid" / f"{name}.mch5"
            exp = np.load(VECTORS / "valid" / f"{name}.expected.npz")
            for key, (rot, tr) in _fingerprints(path, h5py).items():
                _expected_cache[key] = (exp[f"{key[0]}/rotations"], exp[f"{key[0]}/translations"])
    return _expected_cache


def _fingerprints(path, h5py) -> dict:
    """{(clip, row CRCs, dictionary CRC, skeleton CRC): None} of a valid file."""
    import hostile

    p = hostile.load(path)
    dic = None if p.dictionary is None else zlib.crc32(p.dictionary)
    sk = tuple(sorted(zlib.crc32(v) for v in p.skeletons.values())) or None
    out = {}
    for e in p.catalog["clips"]:
        a, b = e["rows"]
        out[(e["name"], tuple(zlib.crc32(f) for f in p.frames[a:b]), dic, sk)] = (None, None)
    return out


def _fingerprint_of(archive, name):
    """The fingerprint of a clip of an open `Archive` (what its checks verified)."""
    _, index, _ = archive._dataset(name)
    dic = sk = None
    h5 = archive._h5
    ds = h5.child(archive._file, "dictionary", "dataset", "/dictionary")
    if ds is not None:
        dic = h5.integer(ds, "crc32", "/dictionary")
    group = h5.child(archive._file, "skeletons", "group", "/skeletons")
    if group is not None:
        sk = tuple(sorted(h5.integer(h5.child(group, r, "dataset", r), "crc32", r) for r in group.keys())) or None
    return (name, tuple(int(c) for c in index[:, 2]), dic, sk)


def run(data: bytes, tmp: Path) -> None:
    """Decode ``data`` through `Archive` (every clip, a range, a pose, info) and the command line
    (``info``, ``info --json``, ``decode`` into a new folder); AssertionError on anything the
    module docstring calls a failure. MocodecError from `Archive` is a clean refusal."""
    from mocodec.codec.errors import MocodecError
    from mocodec.formats.container import Archive
    from mocodec.tools.cli import main

    tmp = tmp / "mch5"  # a folder of its own: nothing else may appear in it
    if tmp.exists():
        for p in sorted(tmp.rglob("*"), reverse=True):
            p.unlink() if p.is_file() or p.is_symlink() else p.rmdir()
    tmp.mkdir(exist_ok=True)
    path = tmp / "fuzz.mch5"
    path.write_bytes(data)
    expected = expected_motion()
    try:
        with Archive(path) as a:
            for name in a.names:
                a.info(name)
                clip = a.decode(name)
                want = expected.get(_fingerprint_of(a, name))
                if want is not None:
                    assert np.array_equal(clip.rotations, want[0]) and np.array_equal(clip.translations, want[1]), \
                        f"clip {name!r} decoded to other motion from the seed's checked bytes"
                assert np.isfinite(clip.rotations).all() and np.isfinite(clip.translations).all(), "non-finite motion"
                a.decode(name, clip.frame_count // 2, clip.frame_count)
                a.pose(name, 0.5 * (clip.frame_count - 1) / a.decoder(name).rate)
    except MocodecError as e:
        assert str(e).strip() and "\n" not in str(e), f"error message {str(e)!r}"
    out = tmp / "out"
    for argv in (["info", str(path)], ["info", "--json", str(path)], ["decode", str(path), str(out / "clips")]):
        out.mkdir(exist_ok=True)
        err, sink = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(sink):
            status = main(argv)
        text = err.getvalue()
        assert status in (0, 1), f"mocodec {argv[0]} exited {status}: {text[:300]}"
        assert "Traceback" not in text and "\x1b" not in text and text.count("\n") <= 1, f"stderr {text[:300]!r}"
        assert status == 0 or str(path) in text, f"the error does not name the file: {text[:300]!r}"
        written = {p.relative_to(tmp) for p in tmp.rglob("*")} - {Path("fuzz.mch5"), Path("out")}
        assert all(p.parts[:2] == ("out", "clips") for p in written), f"wrote outside its folder: {sorted(written)}"
        for p in sorted(out.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()


# -- mutations --------------------------------------------------------------------------------

def mutate(rnd: random.Random, data: bytes) -> tuple[bytes, list]:
    """One to three mutations, bytes or structured: ``(mutant, what was done)``."""
    ops = []
    for _ in range(rnd.choice((1, 1, 2, 3))):
        kind = rnd.choice(["flip", "flip", "word", "truncate", "insert", "catalog", "meta", "meta", "skeleton", "row",
                           "attr"])
        try:
            data, op = _MUTATIONS[kind](rnd, data)
        except Exception:  # noqa: BLE001 - an earlier mutation left no structure to change
            continue
        ops.append(op)
    return data, ops


class _NotApplicable(Exception):
    pass


def _flip(rnd, data):
    i = rnd.randrange(len(data))
    bit = rnd.randrange(8)
    return data[:i] + bytes([data[i] ^ (1 << bit)]) + data[i + 1:], ("flip", i, bit)


def _word(rnd, data):
    width = rnd.choice((2, 4, 8))
    i = rnd.randrange(max(1, len(data) - width))
    value = rnd.choice((0, 1, 2**(8 * width) - 1, 2**(8 * width - 1), rnd.randrange(2**(8 * width))))
    return data[:i] + value.to_bytes(width, "little") + data[i + width:], ("word", i, width, value)


def _truncate(rnd, data):
    n = rnd.randrange(len(data))
    return data[:n], ("truncate", n)


def _insert(rnd, data):
    i = rnd.randrange(len(data) + 1)
    blob = bytes(rnd.randrange(256) for _ in range(rnd.choice((1, 4, 8, 64))))
    return data[:i] + blob + data[i:], ("insert", i, blob)


def _parts(data):
    import hostile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "in.mch5"
        p.write_bytes(data)
        try:
            return hostile.load(p)
        except Exception as e:  # noqa: BLE001 - an earlier byte mutation broke it: no structure to change
            raise _NotApplicable() from e


def _saved(parts, **kw) -> bytes:
    import hostile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "out.mch5"
        hostile.save(p, parts, **kw)
        return p.read_bytes()


def _set_somewhere(rnd, obj, value, path=()):
    """Replace one value somewhere inside the JSON ``obj`` by ``value``: ``(obj, path)``."""
    if isinstance(obj, dict) and obj and rnd.random() < 0.8:
        key = rnd.choice(sorted(obj))
        obj[key], sub = _set_somewhere(rnd, obj[key], value, path + (key,))
        return obj, sub
    if isinstance(obj, list) and obj and rnd.random() < 0.7:
        i = rnd.randrange(len(obj))
        obj[i], sub = _set_somewhere(rnd, obj[i], value, path + (i,))
        return obj, sub
    return value, path


def _catalog(rnd, data):
    p = _parts(data)
    value = rnd.choice(HOSTILE)
    p.catalog, where = _set_somewhere(rnd, p.catalog, value)
    return _saved(p), ("catalog", where, value)


def _meta(rnd, data):
    import hostile

    p = _parts(data)
    starts = [a for a, _ in (e["rows"] for e in p.catalog["clips"])]
    row = rnd.choice(starts)
    try:
        meta = hostile.read_meta(p.frames[row] if p.dictionary is None else b"")
    except Exception as e:  # noqa: BLE001 - a dictionary-compressed frame: leave it
        raise _NotApplicable() from e
    value = rnd.choice(HOSTILE)
    meta, where = _set_somewhere(rnd, meta, value)
    p.frames[row] = hostile.meta_frame(meta if isinstance(meta, dict) else {"x": meta})
    return _saved(p), ("meta", row, where, value)


def _skeleton(rnd, data):
    import hostile
    import zstandard

    p = _parts(data)
    if not p.skeletons:
        raise _NotApplicable()
    ref = rnd.choice(sorted(p.skeletons))
    meta = hostile.read_meta(p.skeletons[ref])
    value = rnd.choice(HOSTILE)
    meta, where = _set_somewhere(rnd, meta, value)
    text = json.dumps(meta, allow_nan=True).encode()
    p.skeletons[ref] = zstandard.ZstdCompressor().compress(len(text).to_bytes(4, "little") + text)
    return _saved(p), ("skeleton", ref, where, value)


def _row(rnd, data):
    p = _parts(data)
    rows, off = [], 0
    for fr, first in zip(p.frames, p.firsts):
        rows.append([off, len(fr), zlib.crc32(fr), first])
        off += len(fr)
    r, col = rnd.randrange(len(rows)), rnd.randrange(4)
    value = rnd.choice((0, 1, 8, 9, off, off + 1, 2**32, 2**62, 2**64 - 1, rows[r][col] + 1, rows[r][col] - 1))
    rows[r][col] = max(0, min(2**64 - 1, value))
    return _saved(p, rows=rows), ("row", r, col, value)


def _attr(rnd, data):
    p = _parts(data)
    key = rnd.choice(["format", "format_version", "writer", "extra"])
    value = rnd.choice([np.int64(0), np.int64(2), np.int64(-1), np.float64(1.0), np.array([1, 1]), np.bytes_(b"mocodec"),
                        np.bytes_(b"x" * 2000), np.uint64(2**64 - 1)])
    p.attrs[key] = value
    return _saved(p), ("attr", key, repr(value))


_MUTATIONS = {"flip": _flip, "word": _word, "truncate": _truncate, "insert": _insert, "catalog": _catalog,
              "meta": _meta, "skeleton": _skeleton, "row": _row, "attr": _attr}


# -- a checked run ----------------------------------------------------------------------------

class Overtime(Exception):
    pass


def _alarm(signum, frame):
    raise Overtime()


def check(data: bytes, tmp: Path, time_limit: float = 10.0, memory_mib: float = 160.0) -> str | None:
    """`run` within a CPU-time and an allocation limit: None, or what went wrong."""
    old = signal.signal(signal.SIGPROF, _alarm)
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    tracemalloc.reset_peak()
    failure = None
    t0 = time.process_time()
    try:
        signal.setitimer(signal.ITIMER_PROF, time_limit)
        try:
            run(data, tmp)
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
    except Overtime:
        failure = f"took more than {time_limit:g} s of CPU time"
    except Exception as e:  # noqa: BLE001 - anything else is what we look for
        failure = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        if not tracing:
            tracemalloc.stop()
        signal.signal(signal.SIGPROF, old)
    if failure is None and peak > memory_mib * 2**20:
        failure = f"peak allocation {peak / 2**20:.0f} MiB (limit {memory_mib:g})"
    if failure is None and time.process_time() - t0 > time_limit:
        failure = f"took {time.process_time() - t0:.1f} s of CPU time"
    return failure


def save(data: bytes, failure: str, ops, out: Path = FOUND) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"mch5-{hashlib.sha1(data).hexdigest()[:12]}.mch5"
    path.write_bytes(data)
    path.with_suffix(".mch5.txt").write_text(f"target: mch5\nmutations: {ops!r}\n\n{failure}\n")
    return path


def every_bit(name: str = "walk20_1mm_chunks", tmp: Path | None = None, progress=print) -> dict:
    """Flip every bit of a valid vector, one at a time: each must be refused or decode to the
    seed's motion exactly (`run`). Returns the counts and the failures."""
    from mocodec.codec.errors import MocodecError
    from mocodec.formats.container import Archive

    data = (VECTORS / "valid" / f"{name}.mch5").read_bytes()
    exp = np.load(VECTORS / "valid" / f"{name}.expected.npz")
    counts = {"rejected": 0, "same motion": 0, "failures": []}
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "flipped.mch5"
        start = time.perf_counter()
        for i in range(len(data) * 8):
            bad = bytearray(data)
            bad[i // 8] ^= 1 << (i % 8)
            path.write_bytes(bytes(bad))
            try:
                with Archive(path) as a:
                    got = {n: a.decode(n) for n in a.names}
                same = sorted(got) == sorted({k.split("/")[0] for k in exp.files}) and all(
                    np.array_equal(c.rotations, exp[f"{n}/rotations"]) and np.array_equal(c.translations, exp[f"{n}/translations"])
                    for n, c in got.items())
                if not same:
                    counts["failures"].append((i, "decoded to other motion"))
                else:
                    counts["same motion"] += 1
            except MocodecError:
                counts["rejected"] += 1
            except Exception as e:  # noqa: BLE001
                counts["failures"].append((i, f"{type(e).__name__}: {e}"))
            if progress and i and i % 4096 == 0:
                progress(f"  {i:,} of {len(data) * 8:,} bits, {time.perf_counter() - start:.0f} s")
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="how long to mutate, minutes (default 1)")
    ap.add_argument("--hours", type=float, default=0.0, help="how long to mutate, hours (default: --minutes)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument("--time-limit", type=float, default=10.0, help="CPU seconds one input may take (default 10)")
    ap.add_argument("--memory", type=float, default=160.0, help="MiB one input may allocate (default 160)")
    ap.add_argument("--bits", metavar="VECTOR", nargs="?", const="walk20_1mm_chunks",
                    help="instead: flip every bit of this valid vector (default walk20_1mm_chunks, 2,868 bytes)")
    ap.add_argument("--out", type=Path, default=FOUND, help=f"where failing inputs go (default {FOUND})")
    args = ap.parse_args(argv)
    if args.bits:
        t = time.perf_counter()
        counts = every_bit(args.bits)
        print(f"{args.bits}: {counts['rejected']:,} flips rejected, {counts['same motion']:,} decoded to the same motion, "
              f"{len(counts['failures'])} failures, in {time.perf_counter() - t:.0f} s")
        for i, why in counts["failures"][:20]:
            print(f"  bit {i} (byte {i // 8}): {why}")
        return 1 if counts["failures"] else 0
    rnd = random.Random(args.seed)
    pool = seeds()
    seconds = args.hours * 3600 or args.minutes * 60
    count, found, start = 0, 0, time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        check(pool[0][1], tmp, time_limit=600, memory_mib=1e6)  # imports, caches: not part of a run
        while time.perf_counter() - start < seconds:
            label, seed = rnd.choice(pool)
            data, ops = mutate(rnd, seed)
            failure = check(data, tmp, args.time_limit, args.memory)
            count += 1
            if failure:
                found += 1
                path = save(data, failure, ops, args.out)
                print(f"  FOUND ({label}, {ops!r:.120}): {failure.strip().splitlines()[-1][:160]}\n    -> {path}", flush=True)
    elapsed = time.perf_counter() - start
    print(f"mch5: {count:,} inputs in {elapsed:.0f} s ({count / elapsed * 60:,.0f} a minute), {found} failures")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
