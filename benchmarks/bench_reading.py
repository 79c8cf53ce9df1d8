"""Reading archives (issue 13; docs/archives.md): first touch, and windows for training.

    python benchmarks/bench_reading.py touch     # open, first pose of a clip, pose from an untouched chunk
    python benchmarks/bench_reading.py windows   # formats.dataset.Windows: windows/s against .npy
    (--repeat N: fresh files per archive for `touch`, default 20; --keep DIR: keep the archives there)

Three archives made in the run from the dev clips: 20 HDM05 clips, 20 Bandai clips (short:
100-900 frames) and one long clip (CMU 135_06, 3,261 frames). Times are the minimum over
repeats (each repeat a freshly opened file, each pose at a random time in its chunk) of the
thread's CPU time, with its median and the minimum wall time beside it: on a loaded machine the
CPU time's minimum is the figure nearest a quiet one (waiting for a core is not counted; caches
emptied by other processes still are).

Prints measured figures; asserts nothing.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import DATA
from mocodec.codec.encoder import encode
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

SHORT = {"HDM05": sorted((DATA / "hdm05/amc").glob("*.amc"))[:20],
         "Bandai": sorted((DATA / "bandai_namco").glob("*.bvh"))[:20]}
LONG = DATA / "cmu_asfamc/usc_csci520_starter/135_06-martialArts.amc"


def archives(folder: Path) -> dict[str, Path]:
    """{label: path} of the three archives, encoded at the default settings."""
    out = {}
    for label, files in SHORT.items():
        out[label] = folder / f"{label}.mch5"
        write_archive(out[label], [encode(load_clip(f)) for f in files])
    out["long (CMU 135_06)"] = folder / "long.mch5"
    write_archive(out["long (CMU 135_06)"], [encode(load_clip(LONG))])
    return out


def _us(values) -> str:
    """Minimum and median of (CPU, wall) seconds, in microseconds."""
    v = np.asarray(values) * 1e6
    return f"{v[:, 0].min():5.0f} us ({np.median(v[:, 0]):.0f}; wall {v[:, 1].min():.0f})"


def _clock():
    return time.thread_time(), time.perf_counter()


def _since(t0) -> tuple[float, float]:
    t = _clock()
    return t[0] - t0[0], t[1] - t0[1]


def touch(paths: dict[str, Path], repeat: int) -> None:
    rng = np.random.default_rng(0)
    print(f"{'archive':<22} {'open':<26} {'first pose of a clip':<26} {'untouched chunk':<26} {'kept chunk':<26}")
    for label, path in paths.items():
        opened, first, untouched, kept = [], [], [], []
        with Archive(path) as a:
            names = a.names
        for r in range(repeat):
            t0 = _clock()
            a = Archive(path)
            opened.append(_since(t0))
            with a:
                for name in dict.fromkeys([names[r % len(names)], names[(r + len(names) // 2) % len(names)]]):
                    # the first pose of a clip: its metadata parsed and its first chunk touched
                    t0 = _clock()
                    dec = a.decoder(name)
                    x = rng.uniform(0, dec.starts[1] if dec.chunk_count > 1 else dec.frame_count - 1)
                    a.pose(name, x / dec.rate)
                    first.append(_since(t0))
                    bounds = dec.starts.tolist() + [dec.frame_count]
                    for c in range(1, dec.chunk_count):  # each further chunk: its first touch
                        x = rng.uniform(bounds[c], bounds[c + 1] - 1)
                        t0 = _clock()
                        a.pose(name, x / dec.rate)
                        untouched.append(_since(t0))
                    a.pose(name, x / dec.rate)  # a second touch: the last chunk decoded whole, kept
                    x = rng.uniform(bounds[-2], bounds[-1] - 1)
                    t0 = _clock()
                    a.pose(name, x / dec.rate)
                    kept.append(_since(t0))
        print(f"{label:<22} {_us(opened):<26} {_us(first):<26} {_us(untouched) if untouched else '-':<26} {_us(kept):<26}")
    print("targets: first pose of a clip in an open file <= 500 us, a pose from an untouched chunk <= 100 us")


def windows(paths: dict[str, Path], folder: Path, length: int = 64, count: int = 2000) -> None:
    """Windows/s from each archive (random windows, one process) against the same windows read
    from uncompressed float32 .npy files (memory-mapped, each opened once), and the bytes of each."""
    from mocodec.formats.dataset import Windows

    print(f"\n{length}-frame windows, {count} at random (seed 0), float32, one process (CPU time, best of 3)")
    print(f"{'archive':<22} {'mch5 windows/s':>16} {'no cache':>10} {'npy windows/s':>15} {'mch5 bytes':>12} {'npy bytes':>12}")
    for label, path in paths.items():
        ds = Windows(path, length=length, count=count, seed=0)
        npy = folder / f"{path.stem}-npy"
        npy.mkdir(exist_ok=True)
        with Archive(path) as a:
            for i, name in enumerate(ds.names):
                clip = a.decode(name)
                np.save(npy / f"{i}-r.npy", clip.rotations.astype(np.float32))
                np.save(npy / f"{i}-t.npy", clip.translations.astype(np.float32))
        npy_bytes = sum(p.stat().st_size for p in npy.iterdir())
        maps = [(np.load(npy / f"{i}-r.npy", mmap_mode="r"), np.load(npy / f"{i}-t.npy", mmap_mode="r"))
                for i in range(len(ds.names))]

        def from_npy():
            for i in range(len(ds)):
                c, f = ds.window(i)
                r, t = maps[c]
                np.array(r[f : f + length]), np.array(t[f : f + length])

        def from_mch5():
            ds.close()  # a fresh file each pass: no chunk kept from the last
            for i in range(len(ds)):
                ds[i]

        def cold():
            # a collection far larger than the chunk cache: every window decodes its chunks
            # afresh (the cache emptied before each; nothing else changes)
            d = ds._open()
            for i in range(len(ds) // 4):
                d._cache.clear()
                d._touched.clear()
                ds[i]

        rates = []
        for fn, n in ((from_mch5, len(ds)), (cold, len(ds) // 4), (from_npy, len(ds))):
            best = float("inf")
            for _ in range(3):
                t0 = _clock()
                fn()
                best = min(best, _since(t0)[0])
            rates.append(n / best)
        print(f"{label:<22} {rates[0]:>16,.0f} {rates[1]:>10,.0f} {rates[2]:>15,.0f} {path.stat().st_size:>12,} {npy_bytes:>12,}")
    print("mch5: decoded chunks kept between windows (the archive's cache of 64 chunks holds these small archives "
          "whole after the first pass); no cache: every window decodes its chunks afresh, as in a collection much "
          "larger than the cache")


if __name__ == "__main__":
    what = [a for a in sys.argv[1:] if not a.startswith("--")] or ["touch", "windows"]
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 20
    keep = sys.argv[sys.argv.index("--keep") + 1] if "--keep" in sys.argv else None
    with tempfile.TemporaryDirectory() as d:
        folder = Path(keep or d)
        folder.mkdir(exist_ok=True)
        made = {p.stem: p for p in folder.glob("*.mch5")}
        paths = archives(folder) if len(made) < 3 else {"HDM05": made["HDM05"], "Bandai": made["Bandai"],
                                                          "long (CMU 135_06)": made["long"]}
        if "touch" in what:
            touch(paths, repeat)
        if "windows" in what:
            windows(paths, Path(d))
