"""Encoding at scale (issue 13; docs/archives.md): the whole `mocodec encode` command over the
HDM05 and Bandai dev folders with ``--jobs 1`` and ``--jobs 2``, a Dask LocalCluster of 1 and 2
workers encoding the same clips into a collection, and what that predicts for 100 workers on an
AMASS-size input.

    python benchmarks/bench_scale.py                  # the 105 dev clips
    python benchmarks/bench_scale.py --clips 20       # the first 20 of each folder: a quick look
    python benchmarks/bench_scale.py --repeat 3       # best of 3 of each
    python benchmarks/bench_scale.py --shard-sizes    # bytes of the dev clips in shards of 8 ... 64 clips

Prints measured figures; nothing is asserted. Wall times on a shared machine vary with what
else runs: compare figures of the same run, and rerun on a quiet machine for docs.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import DATA
from mocodec.formats.collection import Shard, index_bytes, parse_index
from mocodec.tools.batch import find_inputs

AMASS_FRAMES = 17_000_000  # about 40+ hours at 120 Hz (issue 13)
AMASS_CLIPS = 10_000
WORKERS = 100


def dev_inputs(per_folder: int | None, tmp: Path) -> list[Path]:
    """The dev clips (all, or the first ``per_folder`` of each folder, linked into ``tmp``)."""
    folders = [DATA / "hdm05", DATA / "bandai_namco"]
    if per_folder is None:
        return folders
    out = tmp / "inputs"
    for folder in folders:
        dest = out / folder.name
        dest.mkdir(parents=True)
        for p in find_inputs([folder])[:per_folder]:
            rel = p.relative_to(folder)
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            os.symlink(p, dest / rel)
        if (folder / "asf").is_dir():  # AMC files find their ASF beside them
            os.symlink(folder / "asf", dest / "asf", target_is_directory=True)
    return [out / f.name for f in folders]


def frames_of(inputs) -> tuple[int, int]:
    from mocodec.formats.load import load_clip

    files = find_inputs(inputs)
    return len(files), sum(load_clip(p).frame_count for p in files)


def command(inputs, out: Path, jobs: int, repeat: int) -> tuple[float, float]:
    """(best wall time s, its CPU seconds, every process of it) of the whole command, in a fresh
    process: imports, reading, encoding, writing."""
    best = (math.inf, 0.0)
    for _ in range(repeat):
        out.unlink(missing_ok=True)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mocodec.tools.cli", "encode", *map(str, inputs), str(out), "--jobs", str(jobs)],
                       check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command and its workers, all waited for
        best = min(best, (wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime))
    return best


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def cluster(inputs, tmp: Path, workers: int, shard_clips: int, repeat: int) -> dict:
    """A LocalCluster of ``workers`` processes: start-up, best wall time of encode_collection,
    and the CPU seconds each worker spent in it (the busiest one is the wall time a machine with
    a free core per worker would take, less the scheduling and the index)."""
    from dask.distributed import Client, LocalCluster

    from mocodec.tools.cluster import encode_collection

    t = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as lc, Client(lc) as client:
        client.wait_for_workers(workers)
        out = {"start_s": time.perf_counter() - t, "wall_s": math.inf}
        for _ in range(repeat):
            folder = tmp / f"coll{workers}"
            shutil.rmtree(folder, ignore_errors=True)
            cpu = client.run(_cpu)
            t = time.perf_counter()
            res = encode_collection(inputs, folder, client=client, shard_clips=shard_clips)
            wall = time.perf_counter() - t
            used = [v - cpu[k] for k, v in client.run(_cpu).items()]
            if wall < out["wall_s"]:
                out.update(wall_s=wall, worker_cpu_s=sorted(used, reverse=True), shards=len(res["shards"]))
    return out


def index_cost(clips: int, shards: int) -> tuple[float, float, int]:
    """(write s, parse s, bytes) of an index of ``clips`` clips in ``shards`` shards."""
    per = -(-clips // shards)
    entries = [Shard(f"shard-{i:06d}.mch5", 12_345_678, 123456789, tuple(f"subject{i:04d}_motion{k:03d}_poses" for k in range(per)),
                     (1700,) * per) for i in range(shards)]
    t = time.perf_counter()
    data = index_bytes(entries)
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "index.mcc").write_bytes(data)
    write = time.perf_counter() - t
    t = time.perf_counter()
    parse_index(data, "bench")
    return write, time.perf_counter() - t, len(data)


def shard_sizes(inputs) -> None:
    """The dev clips encoded once, then written as one file and as shards of 8 to 64 clips: what
    a shard's own dictionary, skeletons, catalog and HDF5 structure cost against one file."""
    from mocodec.codec.encoder import EncoderSettings
    from mocodec.formats.container import write_archive
    from mocodec.tools.batch import encode_input
    from mocodec.tools.parallel import iter_tasks

    files = find_inputs(inputs)
    encs = [None] * len(files)
    for i, res in iter_tasks(encode_input, [(p, EncoderSettings(), {}) for p in files]):
        encs[i] = res[1]
    with tempfile.TemporaryDirectory() as d:
        def total(k):
            return sum(write_archive(Path(d) / "s.mch5", encs[a : a + k])["file_bytes"] for a in range(0, len(encs), k))

        whole = total(len(encs))
        print(f"{len(encs)} clips, one file: {whole:,} bytes; a file per clip: {total(1):,} ({total(1) / whole - 1:+.1%})")
        for k in (8, 16, 32, 64):
            t = total(k)
            print(f"  shards of {k:>2} clips ({-(-len(encs) // k):>2} shards): {t:,} bytes ({t / whole - 1:+.1%})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=None, metavar="N", help="the first N clips of each folder (default: all)")
    ap.add_argument("--repeat", type=int, default=1, metavar="N", help="best of N runs of each (default: 1)")
    ap.add_argument("--shard-clips", type=int, default=16, metavar="N",
                    help="clips per shard on the cluster (default: 16, so 2 workers have several shards each)")
    ap.add_argument("--no-cluster", action="store_true", help="skip the LocalCluster runs")
    ap.add_argument("--shard-sizes", action="store_true", help="only the shard-size comparison")
    ap.add_argument("--json", action="store_true", help="print JSON as well")
    args = ap.parse_args()
    if args.shard_sizes:
        with tempfile.TemporaryDirectory() as d:
            shard_sizes(dev_inputs(args.clips, Path(d)))
        return
    print(f"machine: {os.cpu_count()} cores, load average {', '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min); "
          "figures of a shared machine: rerun on a quiet one for docs")
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        inputs = dev_inputs(args.clips, tmp)
        clips, frames = frames_of(inputs)
        print(f"input: {clips} clips, {frames:,} frames (HDM05 + Bandai dev folders"
              f"{f', first {args.clips} of each' if args.clips else ''})")
        for jobs in (1, 2):
            wall, cpu = command(inputs, tmp / f"jobs{jobs}.mch5", jobs, args.repeat)
            out[f"jobs{jobs}"] = {"wall_s": wall, "cpu_s": cpu}
            print(f"mocodec encode --jobs {jobs} (whole command): {wall:6.1f} s wall, {frames / wall:6,.0f} frames/s; "
                  f"{cpu:6.1f} CPU s in all its processes")
        same = (tmp / "jobs1.mch5").read_bytes() == (tmp / "jobs2.mch5").read_bytes()
        print(f"  wall speed-up {out['jobs1']['wall_s'] / out['jobs2']['wall_s']:.2f} x with 2 jobs; files identical: {same}")
        if not args.no_cluster and importlib.util.find_spec("distributed") is None:
            print("LocalCluster: skipped (pip install 'mocodec[cluster]')")
            args.no_cluster = True
        if not args.no_cluster:
            for workers in (1, 2):
                c = cluster(inputs, tmp, workers, args.shard_clips, args.repeat)
                out[f"cluster{workers}"] = c
                busy = c["worker_cpu_s"][0]
                print(f"LocalCluster, {workers} worker{'s' if workers > 1 else ' '} ({c['shards']} shards of <= {args.shard_clips} clips): "
                      f"{c['wall_s']:6.1f} s wall, {frames / c['wall_s']:6,.0f} frames/s; CPU s per worker "
                      f"{', '.join(f'{x:.1f}' for x in c['worker_cpu_s'])} (busiest: {frames / busy:,.0f} frames/s); "
                      f"start-up {c['start_s']:.1f} s, not counted")
            same = all((tmp / "coll1" / p.name).read_bytes() == p.read_bytes() for p in (tmp / "coll2").iterdir()
                       if not p.name.startswith("."))
            one, two = out["cluster1"], out["cluster2"]
            print(f"  wall speed-up {one['wall_s'] / two['wall_s']:.2f} x on 2 workers; on free cores (busiest worker's CPU) "
                  f"{one['worker_cpu_s'][0] / two['worker_cpu_s'][0]:.2f} x; collections identical: {same}")
            # one worker's rate on a core of its own: its CPU time, and the wall time the scheduler, the
            # index and the waiting added beyond it on this machine
            rate = frames / one["worker_cpu_s"][0]
            overhead = max(0.0, one["wall_s"] - one["worker_cpu_s"][0]) / one["shards"]
            shards = math.ceil(AMASS_CLIPS / 64)
            waves = math.ceil(shards / WORKERS)
            task = AMASS_FRAMES / shards / rate
            write, parse, size = index_cost(AMASS_CLIPS, shards)
            total = waves * (task + overhead) + write
            out.update(rate_per_worker=rate, overhead_per_shard_s=overhead, predicted_s=total, index_bytes=size)
            print(f"prediction, {WORKERS} workers, AMASS-size input ({AMASS_FRAMES / 1e6:.0f} M frames, {AMASS_CLIPS:,} clips, "
                  f"the default 64 clips a shard = {shards} shards):")
            print(f"  a worker encodes {rate:,.0f} frames/s on a core of its own (1 worker above: frames / its CPU s); "
                  f"a shard of {AMASS_FRAMES / shards:,.0f} frames takes {task:,.0f} s, plus {overhead:.1f} s a shard of "
                  f"scheduling and waiting (measured above, wall less CPU)")
            print(f"  {waves} waves of {WORKERS} tasks ({shards / (waves * WORKERS):.0%} of the workers busy on average); "
                  f"the index of {AMASS_CLIPS:,} clips: {size / 1e3:,.0f} KB, written in {write * 1e3:.0f} ms, "
                  f"parsed in {parse * 1e3:.0f} ms")
            print(f"  about {total / 60:,.0f} min wall ({AMASS_FRAMES / total:,.0f} frames/s), against "
                  f"{AMASS_FRAMES / rate / 3600:,.1f} h on one worker")
    print(f"load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min)")
    if args.json:
        print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
