"""The codec's figures (issue 4; docs/performance.md), measured side by side with ACL.

    python benchmarks/bench_codec.py sizes      # bytes at the default bound vs ACL, all dev clips
    python benchmarks/bench_codec.py sizes --effort high
    python benchmarks/bench_codec.py sizes --max-error 1   # another bound, mm
    python benchmarks/bench_codec.py access     # chunked vs unchunked size, container overhead
    python benchmarks/bench_codec.py speed      # encode / decode frames per second, pose latency, memory
    python benchmarks/bench_codec.py keys       # keyframes-only placement against the selector alone

Prints measured figures; asserts nothing.
"""

from __future__ import annotations

import csv
import sys
import tempfile
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from _common import DATA, best_time
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.errors import InvalidParameterError
from mocodec.codec.metrics import bound_errors
from mocodec.formats.acclaim import read_amc
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

ANCHORS = DATA.parent / "anchors"


def acl_rows(bound_mm: float = 0.1):
    """ACL's bytes and worst error per clip at ``bound_mm`` (its precision sweep away from 0.1 mm)."""
    with open(ANCHORS / "acl_2.1_default.csv") as f:
        rows = {r["clip"]: r for r in csv.DictReader(f)}
    if abs(bound_mm - 0.1) > 1e-12:
        with open(ANCHORS / "acl_2.1_precision_sweep.csv") as f:
            sweep = {r["clip"]: r for r in csv.DictReader(f) if abs(float(r["precision_cm"]) * 10 - bound_mm) < 1e-9}
        if set(sweep) != set(rows):
            raise SystemExit(f"ACL's precision sweep has no figures at {bound_mm} mm for every dev clip")
        rows = {k: dict(acl_compressed_bytes=r["compressed_size"], acl_max_error_cm=r["max_error_cm"]) for k, r in sweep.items()}
    return rows


def _source(key: str) -> Path:
    group, name = key.split("/", 1)
    return DATA / "hdm05/amc" / f"{name}.amc" if group == "hdm05" else DATA / "bandai_namco" / f"{name}.bvh"


def _encode_one(args):
    key, settings = args
    clip = load_clip(_source(key))
    t = time.perf_counter()
    enc = encode(clip, settings)
    seconds = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.mch5"
        write_archive(path, [enc])
        file_bytes = path.stat().st_size
        with Archive(path) as a:
            back = a.decode(a.names[0])
    err = bound_errors(clip, back, settings.shell_mm)  # the shell, and every joint's and end site's position
    over = int((err.shell_mm > settings.max_error_mm).sum() + (err.position_mm > settings.max_error_mm).sum())
    meta_bytes = len(enc.frames[0])
    worst = (float(err.shell_mm.max()), float(err.position_mm.max()))
    return enc, key, enc.size, enc.size - meta_bytes, file_bytes, worst, over, seconds, clip.frame_count, enc.meta["keyframe_count"]


def sizes(settings=EncoderSettings(), jobs=2):
    acl = acl_rows(settings.max_error_mm)
    keys = sorted(acl)
    with ProcessPoolExecutor(jobs) as pool:
        results = list(pool.map(_encode_one, [(k, settings) for k in keys]))
    totals = {}
    for _, key, payload, motion, file_bytes, worst, over, seconds, frames, nkeys in results:
        g = key.split("/")[0]
        t = totals.setdefault(g, dict(clips=0, acl=0, payload=0, motion=0, file=0, over=0, worst=0.0, worst_pos=0.0, acl_over=0,
                                      acl_worst=0.0))
        a = acl[key]
        t["clips"] += 1
        t["acl"] += int(a["acl_compressed_bytes"])
        t["payload"] += payload
        t["motion"] += motion
        t["file"] += file_bytes
        t["over"] += over
        t["worst"] = max(t["worst"], worst[0])
        t["worst_pos"] = max(t["worst_pos"], worst[1])
        t["acl_worst"] = max(t["acl_worst"], float(a["acl_max_error_cm"]) * 10)
        t["acl_over"] += float(a["acl_max_error_cm"]) * 10 > settings.max_error_mm
    print(f"bound {settings.max_error_mm} mm on a {settings.shell_mm:g} mm shell and on every joint's and end site's "
          f"position, every frame (ACL's figures: its shell)")
    print(f"{'set':8} {'clips':>5} {'ACL bytes':>10} {'ours file':>10} {'ours data':>10} {'file/ACL':>9} {'data/ACL':>9} "
          f"{'shell mm':>9} {'point mm':>9} {'errors over':>11} {'ACL worst mm':>12} {'ACL clips over':>14}")
    for g, t in totals.items():
        print(f"{g:8} {t['clips']:>5} {t['acl']:>10,} {t['file']:>10,} {t['payload']:>10,} {t['file'] / t['acl']:>9.3f} "
              f"{t['payload'] / t['acl']:>9.3f} {t['worst']:>9.4f} {t['worst_pos']:>9.4f} {t['over']:>11} {t['acl_worst']:>12.4f} "
              f"{t['acl_over']:>14}")
    # the same clips as one archive per set: a skeleton several clips share is stored once
    with tempfile.TemporaryDirectory() as d:
        for g, t in totals.items():
            for dictionary in (False, None):
                path = Path(d) / f"{g}.mch5"
                write_archive(path, [r[0] for r in results if r[1].startswith(g + "/")], dictionary=dictionary)
                data = stored_bytes(path)
                size = path.stat().st_size
                with Archive(path) as a:
                    how = f"zstd dictionary of {a._file['dictionary'].size:,} bytes" if "dictionary" in a._file else "no dictionary"
                print(f"{g:8} as one archive, {how}: file {size:,} bytes ({size / t['acl']:.3f} x ACL), data {data:,} "
                      f"({data / t['acl']:.3f} x ACL)")
    return totals


def stored_bytes(path) -> int:
    """The bytes of the file's datasets: its clips, the skeletons they share and the dictionary."""
    with Archive(path) as a:
        return sum(a.info(n)["bytes"] for n in a.names) + sum(a.shared_bytes().values())


def structure_bytes(path) -> int:
    """File bytes that are HDF5 structure: not dataset data, not attribute values."""
    import h5py

    size = Path(path).stat().st_size
    with h5py.File(path, "r") as f:
        content = sum(np.asarray(x).nbytes for x in f.attrs.values())

        def count(_, obj):
            nonlocal content
            content += sum(np.asarray(x).nbytes for x in obj.attrs.values())
            if isinstance(obj, h5py.Dataset):
                content += obj.nbytes

        f.visititems(count)  # datasets, and /skeletons
    return size - content


def access():
    acl = acl_rows()
    keys = sorted(k for k in acl if k.startswith("hdm05"))[:20] + sorted(k for k in acl if k.startswith("bandai"))[:20]
    for chunk in (64, 128, 256) if "--quick" not in sys.argv else ():
        with ProcessPoolExecutor(2) as pool:
            chunked = sum(r[2] for r in pool.map(_encode_one, [(k, EncoderSettings(chunk_frames=chunk)) for k in keys]))
            whole = sum(r[2] for r in pool.map(_encode_one, [(k, EncoderSettings(chunk_frames=10**9)) for k in keys]))
        print(f"chunks of {chunk:>3} frames: {chunked:,} bytes vs one chunk per clip {whole:,} bytes: +{100 * (chunked / whole - 1):.1f} % "
              f"({len(keys)} clips)")
    # container overhead: one 301-frame clip, then an archive of 100 clips
    clip = load_clip(DATA / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")
    enc = encode(clip)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "one.mch5"
        write_archive(p, [enc])
        size = p.stat().st_size
        st = structure_bytes(p)
        print(f"one {clip.frame_count}-frame clip: file {size:,} bytes, data {enc.size:,}; HDF5 structure {st:,} bytes "
              f"({100 * st / size:.1f} %), catalog and attributes {size - enc.size - st:,}")
        files = sorted((DATA / "hdm05/amc").glob("*.amc")) + sorted((DATA / "bandai_namco").glob("*.bvh"))
        encs = [encode(load_clip(f)) for f in files[:100]]
        p = Path(d) / "many.mch5"
        write_archive(p, encs)
        size = p.stat().st_size
        data = stored_bytes(p)  # shared skeletons are stored once, so less than the clips' own
        st = structure_bytes(p)
        print(f"archive of {len(encs)} clips: file {size:,} bytes, data {data:,} (clips encoded alone: "
              f"{sum(e.size for e in encs):,}); HDF5 structure {st:,} bytes ({100 * st / size:.2f} %), "
              f"catalog and attributes {size - data - st:,}")


def _keys_only_pair(args):
    """(clip, bound, frames, refined keys, refined bytes, selector-only keys, selector-only bytes)."""
    path, bound = args
    clip = load_clip(path)
    refined = encode(clip, EncoderSettings(max_error_mm=bound, residuals=False))
    lo, hi, best = 2, clip.frame_count, None  # fewest lri-greedy keys that hold the bound alone
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            best, hi = encode(clip, EncoderSettings(max_error_mm=bound, residuals=False, keyframes=mid)), mid
        except InvalidParameterError:
            lo = mid + 1
    best = best or encode(clip, EncoderSettings(max_error_mm=bound, residuals=False, keyframes=clip.frame_count))
    return (clip.name, bound, clip.frame_count, refined.meta["keyframe_count"], refined.size,
            best.meta["keyframe_count"], best.size)


def keys_only():
    files = (sorted((DATA / "hdm05/amc").glob("*.amc"))[:10] + sorted((DATA / "bandai_namco").glob("*.bvh"))[:10]
             + sorted((DATA / "cmu_asfamc/usc_csci520_starter").glob("*.amc")))
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(_keys_only_pair, [(f, b) for b in (1.0, 5.0) for f in files]))
    print(f"keyframes only (--no-residuals), {len(files)} clips: the encoder's placement (evenly spaced keys for 2 % of the frames, then keys "
          f"where the decoded motion breaks the bound) against the fewest lri-greedy keys that hold it alone")
    for b in (1.0, 5.0):
        sel = [r for r in rows if r[1] == b]
        frames = sum(r[2] for r in sel)
        rk, rb, sk, sb = (sum(r[i] for r in sel) for i in (3, 4, 5, 6))
        print(f"{b:g} mm: refined {rk:,} keys of {frames:,} frames, {rb:,} bytes; selector alone {sk:,} keys, {sb:,} bytes; "
              f"refined / alone = {rb / sb:.3f}")


def speed():
    src = read_amc(DATA / "cmu_asfamc/usc_csci520_starter/135_06-martialArts.amc")
    reps = -(-10_000 // src.frame_count)
    long = src.with_motion(np.tile(src.rotations, (reps, 1, 1))[:10_000], np.tile(src.translations, (reps, 1, 1))[:10_000])
    for clip in (src, long):
        t = best_time(lambda: encode(clip), 1)
        print(f"encode {clip.frame_count} frames x {clip.joint_count} joints at the default bound: {t:.2f} s, "
              f"{clip.frame_count / t:,.0f} frames/s ({clip.frame_count * clip.joint_count * 40 / t / 2**20:.1f} MiB/s "
              f"of ACL's 40-byte bone-frames)")
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "long.mch5"
        write_archive(p, [encode(long)])
        with Archive(p) as a:
            name = a.names[0]
            a.decode(name)
            t = best_time(lambda: a.decode(name), 5)
            print(f"decode the whole {long.frame_count}-frame clip: {t * 1000:.1f} ms, {long.frame_count / t:,.0f} frames/s")
            tracemalloc.start()
            clip = a.decode(name)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            arrays = clip.rotations.nbytes + clip.translations.nbytes
            print(f"decode peak memory {peak / 2**20:.1f} MiB for {arrays / 2**20:.1f} MiB of decoded arrays ({peak / arrays:.2f} x)")
        rng = np.random.default_rng(0)
        times = rng.uniform(0, (long.frame_count - 1) / long.fps, 2000)
        with Archive(p) as a:
            name = a.names[0]
            for x in times:  # warm: every chunk touched twice, so decoded whole and kept
                a.pose(name, x)
                a.pose(name, x)
            t0 = time.perf_counter()
            for x in times:
                a.pose(name, x)
            warm = (time.perf_counter() - t0) / times.size
        print(f"one pose at a random time from an open file, its chunk kept: {warm * 1e6:.1f} us")
        # cold: one pose in each chunk, each the first touch of its chunk (decodes only its frames)
        for chunk in (64, 256):
            q = Path(d) / f"chunks{chunk}.mch5"
            write_archive(q, [encode(long, EncoderSettings(chunk_frames=chunk))])
            with Archive(q) as a:
                name = a.names[0]
                starts = np.array(a.decoder(name).starts.tolist() + [long.frame_count])
                picks = (starts[:-1] + rng.uniform(0, 1, starts.size - 1) * (np.diff(starts) - 1)) / long.fps
                t0 = time.perf_counter()
                for x in picks:
                    a.pose(name, x)
                cold = (time.perf_counter() - t0) / picks.size
            print(f"one pose at a random time, first touch of its chunk, {chunk}-frame chunks: {cold * 1e6:.0f} us "
                  f"({picks.size} chunks)")


if __name__ == "__main__":
    what = [a for a in sys.argv[1:] if not a.startswith("--")] or ["sizes", "access", "speed"]
    effort = "high" if "--effort" in sys.argv and sys.argv[sys.argv.index("--effort") + 1] == "high" else "default"
    bound = sys.argv[sys.argv.index("--max-error") + 1] if "--max-error" in sys.argv else "0.1"
    what = [w for w in what if w not in (effort, bound)]
    for w in what:
        if w == "sizes":
            sizes(EncoderSettings(effort=effort, max_error_mm=float(bound)))
        else:
            {"access": access, "speed": speed, "keys": keys_only}[w]()
