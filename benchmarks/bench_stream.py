"""Streaming keyframes on loopback (issue 12; docs/streaming.md).

1. Bandwidth per character: the bytes a client receives (KEYS messages: keys blocks and their
   16-byte headers, before permessage-deflate) for a clip at 0.1, 1 and 10 mm, against sending
   every frame as float32 quaternions for every joint plus the root position (J x 16 + 12 bytes a
   frame, what VMC/OSC-style per-frame senders send). Stored clips: a tier of a tiered clip (10,
   1, 0.1 mm) and a single-bound clip; live: the online encoder's blocks (lookahead 8).
2. The online encoder's lookahead and its cost: bytes against the offline keys of the same clip
   at 1 mm, for lookaheads 1, 4, 8, 16.
3. Latency from a frame's capture time to its pose being final at the client, median and p99,
   for a live 120 Hz source replayed at its rate, lookahead 8 and 16.
4. 50 clients on one live stream, the server a `mocodec serve` process pinned to one core: each
   block's delay at every client, the server's CPU use, and the bound checked at a sample of
   clients on every frame.

    python benchmarks/bench_stream.py                  # all four (about two minutes)
    python benchmarks/bench_stream.py --only 1,2       # some of them
    python benchmarks/bench_stream.py --clients 50 --core 0

Prints measured figures beside the per-frame baseline; nothing is asserted. Latency and the 50
clients are wall-clock figures: on a loaded machine they include waiting for a core.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from _common import DATA
from mocodec.codec.engine import engine_error
from mocodec.codec.errors import StreamError
from mocodec.codec.keystream import KeySet, pack_records
from mocodec.codec.online import OnlineEncoder
from mocodec.codec.tiers import build_tiers, encode_tiers
from mocodec.formats.container import write_archive
from mocodec.formats.load import load_clip
from mocodec.tools.batch import find_inputs
from mocodec.tools.serve import KEYS_HEADER, Server
from mocodec.tools.stream import Client

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from serving import running  # noqa: E402

BOUNDS = (10.0, 1.0, 0.1)
LONG = DATA / "cmu_bvh" / "131_01.bvh"


def per_frame_bytes(clip) -> int:
    """float32 (x, y, z, w) per joint and the root's float32 position, every frame."""
    return clip.frame_count * (clip.joint_count * 16 + 12)


def online_bytes(clip, bound: float, lookahead: int) -> tuple[int, int]:
    """(KEYS bytes, keys) of a live stream of ``clip`` through the online encoder."""
    enc = OnlineEncoder(clip.skeleton, clip.fps, clip.unit.metres, bound, lookahead)
    blocks = []
    for i in range(0, clip.frame_count, lookahead):
        blocks += enc.push(clip.rotations[i : i + lookahead], clip.translations[i : i + lookahead])
    blocks += enc.flush()
    held, size = KeySet(enc.header), 0
    for b in blocks:
        size += KEYS_HEADER.size + len(pack_records(list(b.records), held))
        held.apply(b.records)
    return size, held.key_count


def _single(name: str, bound: float) -> str:
    return f"{name}-{bound:g}mm".replace(".", "_")


def bandwidth(clips, folder: Path) -> None:
    print("1. bandwidth per character: KEYS bytes received / per-frame float32 quaternions + root position")
    names, encoded = [], []
    for c in clips:
        encoded.append(encode_tiers(c, BOUNDS))
        names.append(f"{c.name}-tiers")
        for b in BOUNDS:
            encoded.append(encode_tiers(c, (b,)))
            names.append(_single(c.name, b))
    path = folder / "bandwidth.mch5"
    write_archive(path, encoded, names=names)
    rows = {("tier", b): 0 for b in BOUNDS} | {("single", b): 0 for b in BOUNDS} | {("live", b): 0 for b in BOUNDS}
    base = 0
    with running(Server([path])) as url, Client(url) as cl:
        for c in clips:
            base += per_frame_bytes(c)
            for k, b in enumerate(BOUNDS):
                rows[("tier", b)] += cl.open(f"{c.name}-tiers", tier=k).wait().bytes
                rows[("single", b)] += cl.open(_single(c.name, b)).wait().bytes
    for c in clips:
        for b in BOUNDS:
            rows[("live", b)] += online_bytes(c, b, 8)[0]
    seconds = sum(c.frame_count / c.fps for c in clips)
    print(f"   {len(clips)} clip(s), {seconds:.1f} s of motion; per-frame baseline {base:,} bytes "
          f"({base * 8 / seconds / 1000:.1f} kbit/s per character)")
    print(f"   {'bound':>7} {'tier of 10/1/0.1':>22} {'single-bound clip':>22} {'live, lookahead 8':>22}")
    for b in BOUNDS:
        cells = []
        for kind in ("tier", "single", "live"):
            n = rows[(kind, b)]
            cells.append(f"{n:>9,} {n / base:>5.3f}x {n * 8 / seconds / 1000:>5.1f}k")
        print(f"   {b:>5g}mm " + " ".join(f"{x:>22}" for x in cells))
    print("   (bytes, ratio to per-frame, kbit/s; the header message with the skeleton, once per stream, not counted)")


def lookahead_cost(clip) -> None:
    print(f"\n2. the online encoder's lookahead at 1 mm, {clip.name} ({clip.frame_count} frames at {clip.fps:g} Hz)")
    off = build_tiers(clip, (1.0,))
    held = KeySet(off.header)
    offline = KEYS_HEADER.size + len(pack_records(list(off.tiers[0].records), held))
    print(f"   offline (whole clip, one KEYS message): {offline:,} bytes, {off.tiers[0].key_count:,} keys")
    for la in (1, 4, 8, 16):
        t = time.process_time()
        size, keys = online_bytes(clip, 1.0, la)
        cpu = time.process_time() - t
        print(f"   lookahead {la:>2} ({la / clip.fps * 1000:5.1f} ms): {size:>9,} bytes ({size / offline:.2f}x offline), "
              f"{keys:,} keys, encoder {clip.frame_count / cpu:,.0f} frames per CPU second")


def _frame_latency(stream, fps: float, since: float = 0.0) -> np.ndarray:
    """Per frame: the time its pose became final at the client minus its capture time (s)."""
    out, done = [], -1
    for through, captured, arrived in stream.arrivals:
        if through <= done:
            continue
        frames = np.arange(done + 1, through + 1)
        cap = captured - (through - frames) / fps
        keep = cap >= since
        out.append(arrived - cap[keep])
        done = through
    return np.concatenate(out) if out else np.zeros(0)


def latency(clip_path: Path, clip) -> None:
    print(f"\n3. latency capture -> final pose, live {clip_path.name} replayed at {clip.fps:g} Hz, 1 mm")
    for la in (8, 16):
        server = Server(live=[("live", str(clip_path))], live_max_error_mm=1.0, lookahead=la)
        with running(server) as url, Client(url) as c:
            s = c.open("live")
            s.wait_end(timeout=clip.frame_count / clip.fps + 60)
        lat = _frame_latency(s, clip.fps) * 1000
        err = engine_error(clip, *s.poses(np.arange(clip.frame_count) / clip.fps)).max()
        print(f"   lookahead {la} ({la / clip.fps * 1000:.0f} ms of frames): median {np.median(lat):.1f} ms, "
              f"p99 {np.percentile(lat, 99):.1f} ms, max {lat.max():.1f} ms over {lat.size} frames; "
              f"worst error at the client {err:.4f} mm")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def many_clients(clip_path: Path, clip, n: int, core: int) -> None:
    print(f"\n4. {n} clients on one live stream ({clip_path.name}, {clip.fps:g} Hz, 1 mm, lookahead 8), "
          f"the server pinned to core {core}")
    proc = subprocess.Popen([sys.executable, "-m", "mocodec.tools.cli", "serve", "--live", str(clip_path), "--port", "0",
                             "--max-error", "1mm"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: os.sched_setaffinity(0, {core}))
    try:
        line = proc.stdout.readline()
        m = re.search(r"ws://127\.0\.0\.1:(\d+)/", line)
        if not m:
            raise SystemExit(f"the server did not start: {line}{proc.stderr.read()}")
        url = f"ws://127.0.0.1:{m.group(1)}/"
        cpu0, t0 = _cpu_seconds(proc.pid), time.time()
        clients = [Client(url) for _ in range(n)]
        joined = time.time()
        streams = [c.open(clip_path.stem) for c in clients]
        failed = []
        for s in streams:
            try:
                s.wait_end(timeout=clip.frame_count / clip.fps + 120)
            except StreamError as e:  # closed by the server (4001: fell behind) or timed out
                failed.append(str(e))
        wall, cpu = time.time() - t0, _cpu_seconds(proc.pid) - cpu0
        delays = np.concatenate([[a - c for th, c, a in s.arrivals if c >= joined + 0.5] for s in streams]) * 1000
        frame_lat = np.concatenate([_frame_latency(s, clip.fps, joined + 0.5) for s in streams]) * 1000
        closed = len(failed)
        checked = [engine_error(clip.frames(0, s.through + 1), *s.poses(np.arange(s.through + 1) / clip.fps)).max()
                   for s in streams[::10] if s.through >= 0]
        print(f"   {n} clients held the stream to its end: {n - closed} ({closed} closed or failed"
              f"{': ' + failed[0] if failed else ''})")
        print(f"   block delay (capture of its last frame -> at a client): median {np.median(delays):.1f} ms, "
              f"p99 {np.percentile(delays, 99):.1f} ms, max {delays.max():.1f} ms ({delays.size} deliveries)")
        print(f"   frame latency capture -> final pose at a client: median {np.median(frame_lat):.1f} ms, "
              f"p99 {np.percentile(frame_lat, 99):.1f} ms")
        motion = clip.frame_count / clip.fps
        print(f"   server CPU {cpu:.2f} s for {motion:.1f} s of motion ({cpu / motion:.2f} core-seconds per second: one "
              f"dedicated core holds real time when this is below 1; the online encoder runs once for all clients); "
              f"wall {wall:.1f} s")
        print(f"   worst error on every frame at {len(checked)} sampled clients: {max(checked):.4f} mm (bound 1 mm)")
        for c in clients:
            c.close()
    finally:
        proc.terminate()
        proc.wait(10)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default="1,2,3,4", help="which parts, e.g. 1,3 (default: all)")
    ap.add_argument("--clips", type=int, default=8, help="short Bandai clips in part 1 (default: 8)")
    ap.add_argument("--clients", type=int, default=50, help="clients of part 4 (default: 50)")
    ap.add_argument("--core", type=int, default=0, help="the core part 4's server is pinned to (default: 0)")
    args = ap.parse_args(argv)
    parts = {int(x) for x in args.only.split(",")}
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    long = load_clip(LONG)
    with tempfile.TemporaryDirectory() as tmp:
        if 1 in parts:
            short = [load_clip(p) for p in find_inputs([DATA / "bandai_namco"])[: args.clips]]
            bandwidth(short, Path(tmp))
            bandwidth([long], Path(tmp))
        if 2 in parts:
            lookahead_cost(long)
        if 3 in parts:
            latency(LONG, long)
        if 4 in parts:
            many_clients(LONG, long, args.clients, args.core)
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
