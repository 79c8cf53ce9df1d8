"""Fuzz the mocap readers: mutate real small files; every mutant must parse or be a clean error.

    python benchmarks/fuzz.py --minutes 10                 # every target, 10 minutes
    python benchmarks/fuzz.py --hours 8 --target bvh       # one target, overnight

Each input is a real small file (`Target.seeds`) changed by one to four mutations (`apply`):
byte flips, insertions, deletions, truncations, token swaps, numbers replaced by hostile ones
(huge, tiny, negative, NaN, superscripts, empty), lines repeated, keywords put in the wrong
place, and for binary formats 16- and 32-bit words overwritten. A run is a failure when the
reader raises anything but a `MocodecError`, takes more than ``--time-limit`` seconds of CPU
time, or asks for more memory than ``--memory-factor`` times the input's size plus 256 MiB
(an address-space limit; ``--trace-memory`` measures the peak allocation instead, see `check`).
Every failure is saved to ``--out`` (default ``tests/fuzz/found/``) as a regression file, with
the exception and the mutations that made it in a ``.txt`` beside it; the default test run
reads every file there (tests/test_fuzz_readers.py). The run prints inputs per minute and what
it found, per target.

Targets are a registry, `TARGETS`: a name, the file suffix, the seed files and ``run(data,
tmp)``, which writes ``data`` under the temporary folder ``tmp`` and reads it, and optionally
its own ``mutate(rnd, data) -> (mutant, ops)``. The container decoder is the target "mch5"
(benchmarks/fuzz_container.py: its byte and structured mutations, checksums recomputed)::

    python benchmarks/fuzz.py --hours 8 --target mch5

tests/test_fuzz_readers.py drives the same targets and mutations with hypothesis.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import random
import re
import resource
import signal
import struct
import sys
import tempfile
import time
import tracemalloc
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
DATA = Path(os.environ.get("MOCODEC_DATA", REPO.parent / "shared" / "data"))
EXAMPLES = REPO / "tools" / "examples"
FOUND = REPO / "tests" / "fuzz" / "found"

# Replacements for a number (or insertions anywhere): the values that broke readers before.
NASTY = [b"1e300", b"-1e300", b"1e-320", b"0", b"-0", b"nan", b"-nan", b"inf", b"-inf", b"Infinity",
         "\u00b2".encode(), "\u00b3".encode(), "\u0663".encode(), "\uff11".encode(), b"", b"1e17", b"-1e17",
         b"99999999999999999999", b"9" * 5000, b"1_000", b"0x10", b"1e9", b"1.5e9", b"-1", b"+5", b".", b"-",
         b"1e", b"4294967296", b"2147483648", b"65535", b"-32768", b"1e-7", b"0.0000001", b"\x00", b"\xff",
         b"\r", b"\n", b"\t", b"{", b"}", b":", b"#"]
# Words of each format's vocabulary, to put where they do not belong.
WORDS = {
    "bvh": [b"HIERARCHY", b"ROOT", b"JOINT", b"End Site", b"OFFSET", b"CHANNELS", b"MOTION", b"Frames:", b"Frame Time:",
            b"{", b"}", b"Xrotation", b"Zposition", b"CHANNELS 99", b"End"],
    "amc": [b":FULLY-SPECIFIED", b":RADIANS", b":DEGREES", b"root", b"lfemur", b"1", b"0", b"99999", b"#", b"lhipjoint"],
    "asf": [b":root", b":bonedata", b":hierarchy", b":units", b"begin", b"end", b"dof", b"axis", b"length", b"direction",
            b"order", b"name", b"root", b"lfemur", b"rx", b"tx", b"l", b"XYZ", b"XXY", b"limits"],
}
# 16- and 32-bit words to overwrite binary headers and records with.
WORDS16 = [0, 1, 2, 0xFFFF, 0x7FFF, 0x8000, 0xFFFE, 0x00FF, 0x0100, 0xFFF9]
WORDS32 = [struct.pack("<f", v) for v in (0.0, -1.0, 1e30, -1e30, 1e-40, float("nan"), float("inf"), 1e9, -0.01)]


@dataclass
class Target:
    """One reader to fuzz: what its files are called, small real files to start from, and
    ``run(data, tmp)``, which writes ``data`` under folder ``tmp`` and reads it."""

    suffix: str
    seeds: Callable[[], list[tuple[str, bytes]]]
    run: Callable[[bytes, Path], object]
    binary: bool = False
    mutate: Callable[[random.Random, bytes], tuple[bytes, list]] | None = None  # default: `random_ops` + `apply`


def _cut_amc(data: bytes, frames: int) -> bytes:
    """The AMC ``data`` up to (not including) the line of frame ``frames + 1``."""
    m = re.search(rb"(?m)^%d\s*$" % (frames + 1), data)
    return data[: m.start()] if m else data


def _bvh_seeds():
    return [(p.name, p.read_bytes()) for p in sorted((REPO / "tests" / "vectors" / "valid").glob("*.bvh"))]


def _amc_seeds():
    return [("09_06-run.amc[:4 frames]", _cut_amc((EXAMPLES / "09_06-run.amc").read_bytes(), 4))]


def _asf_seeds():
    return [("09-run.asf", (EXAMPLES / "09-run.asf").read_bytes())]


def _c3d_seeds():
    import crafted

    out = [("tiny int16", crafted.c3d_tiny())]
    vicon = DATA / "c3d" / "Vicon.c3d"
    if vicon.exists():
        out.append(("Vicon.c3d[:3 frames]", crafted.c3d_cut(vicon.read_bytes(), 3)))
    return out


def _load(path: Path, **options):
    from mocodec.formats.load import load_with_source

    return load_with_source(path, **options)


def _summary(motion) -> tuple:
    sk = motion.skeleton
    return (sk.names, sk.parents.tobytes(), sk.offsets.tobytes(), sk.end_site_offsets.tobytes(),
            motion.rotations.tobytes(), motion.translations.tobytes(), motion.frame_time)


SMALL_CHUNK = 251  # bytes: the lines of a seed then span many chunks, and chunk edges get tested


def _chunked_alike(fn):
    """``fn()``, read a second time in chunks of `SMALL_CHUNK` bytes: the two reads must agree
    exactly (the same arrays or the same error), else the AssertionError is the finding."""
    from mocodec.codec.errors import MocodecError
    from mocodec.formats import _text

    error = None
    try:
        result = fn()
        first = _summary(result[0])
    except MocodecError as e:
        error, first = e, f"{type(e).__name__}: {e}"
    default, _text.CHUNK = _text.CHUNK, SMALL_CHUNK
    try:
        second = _summary(fn()[0])
    except MocodecError as e:
        second = f"{type(e).__name__}: {e}"
    finally:
        _text.CHUNK = default
    assert first == second, f"reading in {SMALL_CHUNK}-byte chunks differs: {str(first)[:200]} / {str(second)[:200]}"
    if error is not None:
        raise error
    return result


def _run_bvh(data: bytes, tmp: Path):
    (tmp / "fuzz.bvh").write_bytes(data)
    return _chunked_alike(lambda: _load(tmp / "fuzz.bvh"))


def _run_amc(data: bytes, tmp: Path):
    (tmp / "fuzz.amc").write_bytes(data)
    (tmp / "fuzz.asf").write_bytes((EXAMPLES / "09-run.asf").read_bytes())
    return _chunked_alike(lambda: _load(tmp / "fuzz.amc", asf=tmp / "fuzz.asf"))


def _run_asf(data: bytes, tmp: Path):
    (tmp / "fuzz.asf").write_bytes(data)
    (tmp / "fuzz.amc").write_bytes(_cut_amc((EXAMPLES / "09_06-run.amc").read_bytes(), 2))
    return _load(tmp / "fuzz.amc", asf=tmp / "fuzz.asf")


def _run_c3d(data: bytes, tmp: Path):
    (tmp / "fuzz.c3d").write_bytes(data)
    return _load(tmp / "fuzz.c3d")


def _container():
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fuzz_container

    return fuzz_container


TARGETS: dict[str, Target] = {
    "bvh": Target(".bvh", _bvh_seeds, _run_bvh),
    "amc": Target(".amc", _amc_seeds, _run_amc),
    "asf": Target(".asf", _asf_seeds, _run_asf),
    "c3d": Target(".c3d", _c3d_seeds, _run_c3d, binary=True),
    # the container decoder, through Archive and the command line (its failures: fuzz_container.run)
    "mch5": Target(".mch5", lambda: _container().seeds(), lambda data, tmp: _container().run(data, tmp), binary=True,
                   mutate=lambda rnd, data: _container().mutate(rnd, data)),
}


# -- mutations: (kind, *arguments), positions taken modulo the input's length ----------------
_TOKEN = re.compile(rb"[^ \t\r\n]+")
_NUM = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_LINE = re.compile(rb"[^\r\n]*(?:\r\n|\r|\n|$)")


def _nth(pattern: re.Pattern, data: bytes, n: int):
    spans = [m.span() for m in pattern.finditer(data) if m.end() > m.start()]
    return spans[n % len(spans)] if spans else None


def apply(data: bytes, ops) -> bytes:
    """``data`` changed by each mutation of ``ops`` in turn (deterministic: the same ops on the
    same bytes give the same mutant, which is what hypothesis shrinks and a regression keeps)."""
    for op in ops:
        kind, a = op[0], op[1]
        n = len(data)
        pos = a % (n + 1)
        if kind == "flip" and n:
            i = a % n
            data = data[:i] + bytes([data[i] ^ (1 << (op[2] % 8))]) + data[i + 1:]
        elif kind == "insert":
            data = data[:pos] + op[2] + data[pos:]
        elif kind == "delete":
            data = data[:pos] + data[pos + op[2]:]
        elif kind == "truncate":
            data = data[:pos]
        elif kind == "swap":
            s, t = _nth(_TOKEN, data, a), _nth(_TOKEN, data, op[2])
            if s and t and s != t:
                (s, t) = sorted((s, t))
                data = data[:s[0]] + data[t[0]:t[1]] + data[s[1]:t[0]] + data[s[0]:s[1]] + data[t[1]:]
        elif kind == "number":
            s = _nth(_NUM, data, a)
            if s:
                data = data[:s[0]] + op[2] + data[s[1]:]
        elif kind == "token":
            s = _nth(_TOKEN, data, a)
            if s:
                data = data[:s[0]] + op[2] + data[s[1]:]
        elif kind == "repeat":
            s = _nth(_LINE, data, a)
            if s:
                data = data[:s[1]] + data[s[0]:s[1]] * op[2] + data[s[1]:]
        elif kind == "word16" and n >= 2:
            i = a % (n - 1)
            data = data[:i] + struct.pack("<H", op[2] & 0xFFFF) + data[i + 2:]
        elif kind == "word32" and n >= 4:
            i = a % (n - 3)
            data = data[:i] + op[2] + data[i + 4:]
    return data


def random_ops(rnd: random.Random, name: str, size: int) -> list[tuple]:
    """One to four mutations for target ``name``, drawn as the hypothesis strategy draws them."""
    binary = TARGETS[name].binary
    # binary headers and parameters sit in the first KiB: aim there half the time
    def pos():
        return rnd.randrange(1024 if binary and rnd.random() < 0.5 else max(size, 1) + 1)

    ops = []
    for _ in range(rnd.choice((1, 1, 2, 3, 4))):
        kinds = ["flip", "insert", "delete", "truncate"] + (["word16", "word32"] * 2 if binary else
                                                             ["swap", "number", "number", "token", "repeat"])
        kind = rnd.choice(kinds)
        if kind == "flip":
            ops.append((kind, pos(), rnd.randrange(8)))
        elif kind == "insert":
            ops.append((kind, pos(), rnd.choice(NASTY + WORDS.get(name, [])) if rnd.random() < 0.7
                        else bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 9)))))
        elif kind == "delete":
            ops.append((kind, pos(), rnd.choice((1, 1, 2, 8, 64, 512))))
        elif kind == "truncate":
            ops.append((kind, pos()))
        elif kind == "swap":
            ops.append((kind, rnd.randrange(1 << 16), rnd.randrange(1 << 16)))
        elif kind == "number":
            ops.append((kind, rnd.randrange(1 << 16), rnd.choice(NASTY)))
        elif kind == "token":
            ops.append((kind, rnd.randrange(1 << 16), rnd.choice(WORDS.get(name, [b"x"]) + NASTY)))
        elif kind == "repeat":
            ops.append((kind, rnd.randrange(1 << 16), rnd.choice((2, 3, 10, 1000))))
        elif kind == "word16":
            ops.append((kind, pos(), rnd.choice(WORDS16)))
        else:
            ops.append((kind, pos(), rnd.choice(WORDS32)))
    return ops


# -- one checked run --------------------------------------------------------------------------
class Overtime(Exception):
    """Raised by the CPU-time alarm inside a reader that runs past its time limit."""


def _alarm(signum, frame):
    raise Overtime()


def _address_space() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * resource.getpagesize()


def run_limited(fn: Callable[[], object], time_limit: float, budget: int, trace: bool = False) -> str | None:
    """Call ``fn()``; None when it returns or raises a MocodecError within the limits, else what
    went wrong (the exception's traceback, or the time or memory used).

    Time is CPU time (a busy machine does not make a slow reader), enforced by an alarm.
    Memory: by default the address space may grow by ``budget`` bytes, enforced by a temporary
    RLIMIT_AS, so that an allocation beyond it is a MemoryError (cheap; catches the bombs);
    with ``trace`` the peak of Python and numpy allocations (tracemalloc: precise, but 4-13
    times slower) may reach ``budget``.
    """
    from mocodec.codec.errors import MocodecError

    old_handler = signal.signal(signal.SIGPROF, _alarm)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    tracing = tracemalloc.is_tracing()
    if trace:
        if not tracing:
            tracemalloc.start()
        tracemalloc.reset_peak()
    else:
        cap = _address_space() + budget
        resource.setrlimit(resource.RLIMIT_AS, (cap if hard == resource.RLIM_INFINITY else min(cap, hard), hard))
    t0 = time.process_time()
    failure = None
    try:
        signal.setitimer(signal.ITIMER_PROF, time_limit)
        try:
            fn()
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
    except MocodecError as e:
        if not str(e).strip():
            failure = f"{type(e).__name__} with an empty message"
    except Overtime:
        failure = f"took more than {time_limit:g} s of CPU time"
    except MemoryError:
        failure = f"MemoryError: asked for more than {budget / 2**20:.0f} MiB"
    except Exception as e:  # noqa: BLE001 - anything else is what we look for
        failure = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    finally:
        if trace:
            peak = tracemalloc.get_traced_memory()[1]
            if not tracing:
                tracemalloc.stop()
        else:
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGPROF, old_handler)
    used = time.process_time() - t0
    if failure is None and trace and peak > budget:
        failure = f"peak allocation {peak / 2**20:.1f} MiB (limit {budget / 2**20:.1f} MiB)"
    if failure is None and used > time_limit:
        failure = f"took {used:.2f} s of CPU time (limit {time_limit:g} s)"
    return failure


def check(name: str, data: bytes, tmp: Path, time_limit: float = 5.0, memory_factor: float = 20.0,
          side_bytes: int = 0, trace: bool = False) -> str | None:
    """`run_limited` of target ``name`` on ``data``: the memory budget is ``memory_factor``
    times the input's size (plus ``side_bytes``, the files the target adds) plus 256 MiB of
    address space, or plus 32 MiB of allocations with ``trace``."""
    budget = int(memory_factor * (len(data) + side_bytes)) + ((32 if trace else 256) << 20)
    failure = run_limited(lambda: TARGETS[name].run(data, tmp), time_limit, budget, trace)
    return failure and failure + f" (a {len(data):,}-byte input)"


def warm_up(names, tmp: Path) -> None:
    """Read every seed of ``names`` once without limits: the first read of each kind imports what
    it needs (scipy maps a few hundred MiB of address space), which is not part of any input's run."""
    for n in names:
        for _, seed in TARGETS[n].seeds():
            TARGETS[n].run(seed, tmp)


def save(name: str, data: bytes, failure: str, ops, out: Path = FOUND) -> Path:
    """Keep a failing input as a regression file ``out/<target>-<hash><suffix>`` (+ ``.txt``)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}-{hashlib.sha1(data).hexdigest()[:12]}{TARGETS[name].suffix}"
    path.write_bytes(data)
    path.with_suffix(path.suffix + ".txt").write_text(f"target: {name}\nmutations: {ops!r}\n\n{failure}\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=0.0, help="how long to run, hours (default: --minutes)")
    ap.add_argument("--minutes", type=float, default=1.0, help="how long to run, minutes (default 1)")
    ap.add_argument("--target", default="all", choices=["all", *TARGETS], help="which reader (default: all, in turn)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0: the same run every time)")
    ap.add_argument("--time-limit", type=float, default=2.0, help="seconds one input may take (default 2)")
    ap.add_argument("--memory-factor", type=float, default=20.0,
                    help="peak allocation allowed, times the input's size, plus 32 MiB (default 20)")
    ap.add_argument("--out", type=Path, default=FOUND, help=f"where failing inputs are saved (default {FOUND})")
    ap.add_argument("--trace-memory", action="store_true",
                    help="measure peak allocation with tracemalloc (precise, 4-7 times slower) instead of an "
                         "address-space limit of memory-factor x size + 256 MiB")
    args = ap.parse_args(argv)
    names = list(TARGETS) if args.target == "all" else [args.target]
    seeds = {n: TARGETS[n].seeds() for n in names}
    seconds = (args.hours * 3600) or args.minutes * 60
    rnd = random.Random(args.seed)
    counts = {n: 0 for n in names}
    found = {n: [] for n in names}
    busy = {n: 0.0 for n in names}
    start = last = time.perf_counter()
    print(f"fuzzing {', '.join(names)} for {seconds / 60:g} min (seed {args.seed}); failures go to {args.out}", flush=True)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        warm_up(names, tmp)
        i = 0
        while time.perf_counter() - start < seconds:
            name = names[i % len(names)]
            i += 1
            label, seed = rnd.choice(seeds[name])
            if TARGETS[name].mutate is not None:
                data, ops = TARGETS[name].mutate(rnd, seed)
            else:
                ops = random_ops(rnd, name, len(seed))
                data = apply(seed, ops)
            t = time.perf_counter()
            failure = check(name, data, tmp, args.time_limit, args.memory_factor, side_bytes=8192,
                            trace=args.trace_memory)
            busy[name] += time.perf_counter() - t
            counts[name] += 1
            if failure:
                path = save(name, data, failure, ops, args.out)
                found[name].append(path)
                print(f"  FOUND {name} ({label}, {ops!r:.100}): {failure.strip().splitlines()[-1][:160]}\n    -> {path}",
                      flush=True)
            if time.perf_counter() - last > 60:
                last = time.perf_counter()
                print(f"  {last - start:6.0f} s: " + ", ".join(f"{n} {counts[n]:,}" for n in names), flush=True)
    elapsed = time.perf_counter() - start
    print(f"\n{'target':8} {'inputs':>9} {'per min':>9} {'found':>6}   (per min: of the time spent on that target)")
    for n in names:
        rate = counts[n] / busy[n] * 60 if busy[n] else 0.0
        print(f"{n:8} {counts[n]:9,} {rate:9,.0f} {len(found[n]):6}")
    total = sum(counts.values())
    print(f"{'all':8} {total:9,} {total / elapsed * 60:9,.0f} {sum(map(len, found.values())):6}   ({elapsed:.0f} s)")
    return 1 if any(found.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
