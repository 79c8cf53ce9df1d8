"""`mocodec serve` and the Python client (mocodec.tools.stream) on 127.0.0.1: tiers and live
streams arrive with their bound held at the client on every frame; bad peers (malformed,
oversized, unknown clips, a client that never reads, one that leaves mid-tier) and bad live
sources (a stall, NaN) get a clear error or a clean close, and everyone else is still served."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

pytest.importorskip("websockets")

from conftest import DATA  # noqa: E402
from mocodec.codec.encoder import encode  # noqa: E402
from mocodec.codec.engine import engine_error  # noqa: E402
from mocodec.codec.errors import InvalidParameterError, StreamError  # noqa: E402
from mocodec.codec.tiers import encode_tiers  # noqa: E402
from mocodec.formats.bvh import read_bvh, write_bvh  # noqa: E402
from mocodec.formats.container import Archive, write_archive  # noqa: E402
from mocodec.formats.load import load_clip  # noqa: E402
from mocodec.tools.serve import CLOSE_SLOW, PROTOCOL, Limits, Server  # noqa: E402
from mocodec.tools.stream import Client  # noqa: E402
from serving import running  # noqa: E402

BANDAI = DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
CMU = DATA / "cmu_bvh" / "131_01.bvh"
pytestmark = pytest.mark.skipif(not BANDAI.exists(), reason=f"no dev clips at {DATA}")
TIERS = (10.0, 1.0, 0.1)


@pytest.fixture(scope="module")
def walk():
    return load_clip(BANDAI).frames(0, 90)


@pytest.fixture(scope="module")
def archive(walk, tmp_path_factory):
    """A tiered clip as stored, and a lattice clip whose tiers the server builds on demand."""
    path = tmp_path_factory.mktemp("serve") / "clips.mch5"
    lattice = walk.frames(0, 40)
    object.__setattr__(lattice, "name", "short")
    write_archive(path, [encode_tiers(walk, TIERS), encode(lattice)], names=["walk", "short"])
    return path


def _frames_error(clip, stream):
    rot, tr = stream.poses(np.arange(clip.frame_count) / clip.fps)
    return engine_error(clip, rot, tr)


def test_tiers_arrive_each_within_its_bound_at_the_client(walk, archive):
    with running(Server([archive])) as url, Client(url) as c:
        clips = {d["name"]: d for d in c.clips()}
        assert clips["walk"]["tiers"] == list(TIERS) and clips["walk"]["stored_tiers"]
        assert clips["short"]["frame_count"] == 40 and not clips["short"]["stored_tiers"]
        sizes = []
        for tier, bound in enumerate(TIERS):
            s = c.open("walk", tier=tier).wait()
            assert s.tier == tier and s.wait_end()["reason"] == "complete"
            assert _frames_error(walk, s).max() <= bound
            sizes.append(s.bytes)
        assert sizes == sorted(sizes) and sizes[0] < sizes[-1]  # a coarse tier costs less
        s = c.open("short").wait()  # tiers built when first asked for, from the decoded clip
        with Archive(archive) as a:
            decoded = a.decode("short")
        assert s.tier == 2 and _frames_error(decoded, s).max() <= 0.1
        assert s.info["tiers"][0]["max_error_mm"] == 10.0


def _raw(url, **kw):
    from websockets.sync.client import connect
    ws = connect(url, subprotocols=[PROTOCOL], **kw).__enter__()
    assert json.loads(ws.recv(timeout=10))["type"] == "hello"
    return ws


def _reply(ws):
    while True:
        msg = ws.recv(timeout=10)
        if isinstance(msg, str):
            return json.loads(msg)


def test_malformed_and_unknown_requests_get_errors_and_the_connection_stays(archive):
    with running(Server([archive], limits=Limits(max_message=4096))) as url:
        ws = _raw(url)
        for message, code, text in [("not json", "malformed", "not JSON"), (b"\x01\x02", "malformed", "binary"),
                                    ("[1]", "malformed", "JSON object"), ('{"type": "dance"}', "malformed", "unknown message type"),
                                    ('{"type": "open", "stream": 1, "clip": "nope"}', "unknown_clip", "no clip 'nope'"),
                                    ('{"type": "open", "stream": 1, "clip": "walk", "tier": 7}', "bad_tier", "tiers 0-2"),
                                    ('{"type": "open", "stream": "x", "clip": "walk"}', "malformed", "stream"),
                                    ('{"type": "stop", "stream": 9}', "unknown_stream", "no open stream")]:
            ws.send(message)
            r = _reply(ws)
            assert r["type"] == "error" and r["code"] == code and text in r["message"], (message, r)
        ws.send('{"type": "list"}')
        assert _reply(ws)["type"] == "clips"  # still served
        ws.send("x" * 5000)  # past max_message: closed with 1009, the others go on
        with pytest.raises(Exception):
            while True:
                ws.recv(timeout=10)
        assert ws.close_code == 1009
        with Client(url) as c:
            assert [d["name"] for d in c.clips()] == ["walk", "short"]
        with pytest.raises(StreamError, match="no clip 'nope'"):
            with Client(url) as c:
                c.open("nope").wait()


def test_a_client_that_never_reads_is_closed_and_the_others_are_served(archive):
    limits = Limits(send_timeout=1.0, max_streams=200, write_limit=16 * 1024)
    server = Server([archive], limits=limits)
    with running(server) as url:
        sock = socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1].strip("/"))))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        ws = _raw(url, sock=sock, max_queue=1)
        for i in range(200):  # megabytes of keys it will never read
            ws.send(json.dumps({"type": "open", "stream": i, "clip": "walk"}))
        t = time.monotonic()
        with Client(url) as c:  # meanwhile another client is served at once
            s = c.open("walk", tier=0).wait(timeout=10)
            assert s.tier == 0
        assert time.monotonic() - t < 5
        deadline = time.monotonic() + 30
        while server.clients > 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert server.clients == 0  # closed with 4001, then cut (a socket never read cannot take the close frame)
        sock.close()


def test_a_client_that_leaves_mid_tier_leaves_the_server_serving(archive):
    server = Server([archive])
    with running(server) as url:
        for _ in range(3):
            ws = _raw(url)
            ws.send(json.dumps({"type": "open", "stream": 0, "clip": "walk"}))
            assert _reply(ws)["type"] == "header"
            ws.socket.shutdown(socket.SHUT_RDWR)  # gone without a close frame
            ws.socket.close()
        with Client(url) as c:
            assert c.open("walk", tier=1).wait().tier == 1
        deadline = time.monotonic() + 10
        while server.clients > 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server.clients == 0


# -- live sources ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def live_bvh(tmp_path_factory):
    """60 frames of a 120 Hz CMU clip as BVH (half a second of replay)."""
    clip = read_bvh(CMU).frames(0, 60)
    path = tmp_path_factory.mktemp("live") / "cap.bvh"
    write_bvh(clip, path)
    return path, read_bvh(path, units=clip.unit.name)


def test_a_replayed_live_source_holds_the_bound_on_every_frame(live_bvh):
    path, clip = live_bvh
    server = Server(live=[("cap", str(path))], live_max_error_mm=1.0, lookahead=8, units=clip.unit.name)
    with running(server) as url, Client(url) as c:
        s = c.open("cap").wait(timeout=30)
        assert s.wait_end()["reason"] == "complete" and s.ended["frame_count"] == 60
        assert s.info["live"] and s.info["lookahead_frames"] == 8
        assert _frames_error(clip, s).max() <= 1.0
        latency = [arrived - captured for through, captured, arrived in s.arrivals]
        assert 0 <= min(latency) and max(latency) < 2.0  # 8 frames of lookahead are 67 ms; the rest is work
        late = c.open("cap").wait(timeout=10)  # a client that joins after the end gets the whole history
        assert _frames_error(clip, late).max() <= 1.0


def _growing(path, text, stop):
    with open(path, "w") as f:
        f.write(text)
        f.flush()
        stop.wait()


def test_a_live_source_that_stalls_ends_with_a_message_and_keeps_its_frames(live_bvh, tmp_path):
    path, clip = live_bvh
    lines = path.read_text().splitlines()
    motion = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time"))
    grow = tmp_path / "grow.bvh"
    stop = threading.Event()
    writer = threading.Thread(target=_growing, args=(grow, "\n".join(lines[: motion + 21]) + "\n", stop), daemon=True)
    writer.start()
    time.sleep(0.2)
    limits = Limits(stall_timeout=0.5)
    server = Server(live=[("grow", str(grow))], follow=True, units=clip.unit.name, limits=limits)
    try:
        with running(server) as url, Client(url) as c:
            s = c.open("grow")
            with pytest.raises(StreamError, match="no data for 0.5 s after 20 frames"):
                s.wait(timeout=30)
            assert s.through == 19  # every frame received was encoded and sent
            assert _frames_error(clip.frames(0, 20), s).max() <= 1.0
            assert [d["state"] for d in c.clips()] == ["failed"]
    finally:
        stop.set()


def test_a_live_source_with_nan_fails_at_its_line_and_keeps_the_frames_before(live_bvh, tmp_path):
    path, clip = live_bvh
    lines = path.read_text().splitlines()
    motion = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time"))
    toks = lines[motion + 31].split()
    toks[4] = "nan"
    lines[motion + 31] = " ".join(toks)
    bad = tmp_path / "nan.bvh"
    bad.write_text("\n".join(lines) + "\n")
    server = Server([], live=[("nan", str(bad))], units=clip.unit.name)
    with running(server) as url, Client(url) as c:
        s = c.open("nan")
        with pytest.raises(StreamError, match=f"line {motion + 32}: .*frame 30 holds NaN"):
            s.wait(timeout=30)
        assert s.through == 29 and _frames_error(clip.frames(0, 30), s).max() <= 1.0


def test_nothing_to_serve_and_missing_sources_are_refused(tmp_path):
    with pytest.raises(InvalidParameterError, match="nothing to serve"):
        Server([])
    with pytest.raises(InvalidParameterError, match="no such file"):
        Server(live=[("x", str(tmp_path / "missing.bvh"))])


def test_serve_command_takes_a_live_source_on_stdin(live_bvh):
    import re
    import subprocess
    import sys

    path, clip = live_bvh
    proc = subprocess.Popen([sys.executable, "-m", "mocodec.tools.cli", "serve", "--live", "-", "--port", "0",
                             "--units", clip.unit.name, "--lookahead", "4"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        port = re.search(r"ws://127\.0\.0\.1:(\d+)/", line)
        assert port, line + proc.stderr.read()
        text = path.read_text()
        half = text.index("\n", len(text) // 2)
        with Client(f"ws://127.0.0.1:{port.group(1)}/") as c:
            proc.stdin.write(text[:half])  # a capture writes as it goes
            proc.stdin.flush()
            s = c.open("stdin")
            s.wait(frame=10, timeout=30)
            assert s.info["lookahead_frames"] == 4 and s.ended is None
            proc.stdin.write(text[half:])
            proc.stdin.close()
            assert s.wait_end(timeout=30)["frame_count"] == 60
            assert _frames_error(clip, s).max() <= 1.0
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode in (0, -15)
