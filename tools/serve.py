"""`mocodec serve`: stream engine keyframes over WebSocket (the protocol: docs/protocol.md).

Clips of .mch5 files are sent as progressive tiers (tiered clips as stored; other clips get
their tiers built when a client first asks for them); live sources (a BVH file replayed at its
rate, a growing file, stdin) go through the online keyframe encoder and are sent block by block.
Every client costs the server a bounded buffer: a client that does not read is closed (code
4001), a malformed message gets an error reply, an oversized one closes the connection (1009), and
nothing one client does stops the others. Needs the ``websockets`` package (``pip install
'mocodec[serve]'``).
"""

from __future__ import annotations

import asyncio
import codecs
import json
import math
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.keystream import KeyHeader, KeySet, pack_records
from ..codec.online import DEFAULT_LOOKAHEAD, OnlineEncoder
from ..codec.tiers import DEFAULT_TIERS_MM, build_tiers, parse_tiers
from ..formats.container import Archive
from ..formats.live import BVHStream

__all__ = ["PROTOCOL", "PROTOCOL_VERSION", "Limits", "Server", "serve", "add_parser", "KEYS_MESSAGE", "KEYS_HEADER",
           "TIER_OPEN", "CLOSE_SLOW"]

PROTOCOL = "mocodec.1"  # the WebSocket subprotocol a client offers
PROTOCOL_VERSION = 1
KEYS_MESSAGE = 1  # binary message type (docs/protocol.md)
KEYS_HEADER = struct.Struct("<BBHId")  # type, tier, stream, through frame, capture time
TIER_OPEN = 0xFFFFFFFF  # "through" of a piece that does not end its tier
CLOSE_SLOW = 4001  # a client that does not read, or falls behind a live stream
CLOSE_MALFORMED = 1008  # too many malformed messages
SERVER = "mocodec 0.1.0"


def _ws():
    try:
        import websockets  # noqa: F401
        from websockets.asyncio.server import serve as ws_serve
        return ws_serve
    except ImportError:
        raise InvalidParameterError("mocodec serve needs the websockets package: pip install 'mocodec[serve]'") from None


@dataclass(frozen=True)
class Limits:
    """What one client may cost the server (docs/protocol.md, Limits)."""

    max_message: int = 64 * 1024  # bytes of one client message; larger closes with 1009
    max_queue: int = 16  # client messages buffered before the server stops reading
    write_limit: int = 256 * 1024  # bytes buffered for one client before a send waits
    send_timeout: float = 10.0  # seconds a send may wait for the client to read; then 4001
    live_lag: float = 5.0  # seconds a client may fall behind a live stream; then 4001
    max_streams: int = 16  # streams open at once on one connection
    max_clients: int = 256  # connections at once; more get HTTP 503
    max_bad: int = 16  # malformed messages before the connection is closed (1008)
    piece_bytes: int = 1 << 20  # the largest keys block one message carries (a tier may take several)
    stall_timeout: float = 5.0  # seconds a live source may send nothing before it is ended


# -- what is served -------------------------------------------------------------------------------

@dataclass
class _Prepared:
    """A clip's tiers as they go out: the header and, per tier, its pieces (keys blocks)."""

    header: KeyHeader
    tiers: list  # dicts: max_error_mm, reached_mm, keys, pieces (list of bytes), bytes


def _pieces(header: KeyHeader, tiers, piece_bytes: int) -> list:
    """Keys blocks per tier, each at most about ``piece_bytes``: a tier's records in order,
    packed against the keys held before them (the tiers before and the pieces before)."""
    held = KeySet(header)
    out = []
    for t in tiers:
        pieces, batch, size = [], [], 0
        for r in t.records:
            est = 16 + r.key_count * (1 + 4 * (4 if r.channel == 0 else 3))
            if batch and size + est > piece_bytes:
                pieces.append(pack_records(batch, held))
                held.apply(batch)
                batch, size = [], 0
            batch.append(r)
            size += est
        pieces.append(pack_records(batch, held))
        held.apply(batch)
        out.append({"max_error_mm": t.max_error_mm, "reached_mm": t.reached_mm, "keys": t.key_count,
                    "pieces": pieces, "bytes": sum(len(p) for p in pieces)})
    return out


class StoredClip:
    """A clip of a .mch5 file; its tiers are read (tiered clips) or built (others) once, on demand."""

    def __init__(self, name: str, path: str, stored_name: str, info: dict, tiers_mm, limits: Limits):
        self.name = name
        self.path = path
        self.stored_name = stored_name
        self.frame_count = int(info["frame_count"])
        self.fps = float(info["fps"])
        self.stored_tiers = info.get("tiers")
        self.tiers_mm = tuple(self.stored_tiers or tiers_mm)
        self.limits = limits
        self._prepared: asyncio.Future | None = None
        self._lock = threading.Lock()

    def describe(self) -> dict:
        return {"name": self.name, "live": False, "frame_count": self.frame_count, "fps": self.fps,
                "duration": (self.frame_count - 1) / self.fps, "tiers": list(self.tiers_mm),
                "stored_tiers": self.stored_tiers is not None}

    async def prepare(self) -> _Prepared:
        if self._prepared is None:
            self._prepared = asyncio.ensure_future(asyncio.to_thread(self._prepare))
        return await asyncio.shield(self._prepared)

    def _prepare(self) -> _Prepared:
        with self._lock, Archive(self.path) as arc:
            if self.stored_tiers is not None:  # as stored: no search, the records of each tier
                dec = arc.decoder(self.stored_name)
                header, tiers, held = dec.header, [], KeySet(dec.header)
                for t, records in zip(dec.tiers, arc.tier_records(self.stored_name)):
                    held.apply(records)
                    tiers.append(_TierView(float(t["max_error_mm"]), float(t.get("reached_mm", math.nan)),
                                           held.key_count, records))
            else:
                clip = arc.decode(self.stored_name)
                built = build_tiers(clip, self.tiers_mm)
                header, tiers = built.header, built.tiers
        return _Prepared(header, _pieces(header, tiers, self.limits.piece_bytes))


@dataclass(frozen=True)
class _TierView:
    max_error_mm: float
    reached_mm: float
    key_count: int
    records: list


class LiveSource:
    """A live BVH source through the online encoder; its blocks kept for clients that join late."""

    def __init__(self, name: str, source: str, max_error_mm: float, lookahead: int, follow: bool, units, limits: Limits):
        self.name = name
        self.source = source
        self.max_error_mm = max_error_mm
        self.lookahead = lookahead
        self.follow = follow
        self.units = units
        self.limits = limits
        self.state = "waiting"  # waiting (no frame yet) -> live -> ended | failed
        self.message = ""
        self.header: KeyHeader | None = None
        self.history: list = []  # (keys block, through frame, capture time of that frame, time it was made)
        self.frames = 0
        self._held: KeySet | None = None
        self._changed = asyncio.Event()
        self.task: asyncio.Task | None = None

    def describe(self) -> dict:
        return {"name": self.name, "live": True, "state": self.state, "frame_count": None,
                "frames_so_far": self.frames, "fps": None if self.header is None else self.header.fps,
                "tiers": [self.max_error_mm], "lookahead_frames": self.lookahead,
                **({"message": self.message} if self.message else {})}

    @property
    def done(self) -> bool:
        return self.state in ("ended", "failed")

    @property
    def tiers_mm(self) -> tuple:
        return (self.max_error_mm,)

    async def changed(self) -> None:
        await self._changed.wait()

    def _publish(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    def _emit(self, blocks, capture_times) -> None:
        for b in blocks:
            payload = pack_records(list(b.records), self._held)
            self._held.apply(b.records)
            self.history.append((payload, b.through, capture_times(b.through), time.time()))
        if blocks:
            self._publish()

    def _end(self, state: str, message: str) -> None:
        self.state, self.message = state, message
        self._publish()

    async def run(self) -> None:
        """Read the source until it ends or fails; every frame received is encoded and sent."""
        chunks: asyncio.Queue = asyncio.Queue(maxsize=64)
        loop = asyncio.get_running_loop()
        stop = threading.Event()
        reader = threading.Thread(target=_read_source, args=(self.source, self.follow, chunks, loop, stop),
                                  name=f"mocodec live {self.name}", daemon=True)
        reader.start()
        stream = BVHStream(self.source if self.source != "-" else "stdin", self.units, self.name)
        encoder = None
        replay = self.source != "-" and not self.follow  # a finished file plays at its own rate
        t0 = None
        arrival: dict = {}

        def capture_time(frame):
            if replay:
                return t0 + frame / encoder.fps
            return arrival.get(frame, time.time())

        try:
            while True:
                try:
                    item = await asyncio.wait_for(chunks.get(), self.limits.stall_timeout if not replay else None)
                except asyncio.TimeoutError:
                    raise _SourceError(f"{stream.label}: no data for {self.limits.stall_timeout:g} s after "
                                       f"{stream.frames} frames (line {stream.line}); the source stalled") from None
                if isinstance(item, BaseException):
                    raise _SourceError(f"{stream.label}: cannot read: {item}")
                last = item is None
                rot, tr = stream.finish() if last else stream.feed(item)
                if stream.first is not None and encoder is None:
                    first = stream.first
                    encoder = OnlineEncoder(first.skeleton, first.fps, first.unit.metres, self.max_error_mm,
                                            self.lookahead)
                    t0 = time.time()
                if rot is not None and rot.shape[0]:
                    base = encoder.frames_seen
                    now = time.time()
                    for k in range(rot.shape[0]):
                        arrival[base + k] = now
                    if replay:  # frames leave at their capture time
                        for k in range(rot.shape[0]):
                            wait = t0 + (base + k) / encoder.fps - time.time()
                            if wait > 0:
                                await asyncio.sleep(wait)
                            await self._push(encoder, rot[k : k + 1], tr[k : k + 1], capture_time)
                    else:
                        await self._push(encoder, rot, tr, capture_time)
                    for f in [f for f in arrival if f < encoder.frames_seen - 4 * self.lookahead - 8]:
                        del arrival[f]
                if stream.error is not None:
                    raise _SourceError(str(stream.error))
                if last:
                    if encoder is None:
                        raise _SourceError(f"{stream.label}: the source ended before its first frame")
                    self._emit(encoder.flush(), capture_time)
                    self._end("ended", f"the source ended after {encoder.frames_seen} frames")
                    return
        except _SourceError as e:
            if encoder is not None:  # the frames before the fault are kept and sent
                self._emit(encoder.flush(), capture_time)
            self._end("failed", str(e))
        except MocodecError as e:
            if encoder is not None:
                self._emit(encoder.flush(), capture_time)
            self._end("failed", f"{stream.label}: {e}")
        finally:
            stop.set()

    async def _push(self, encoder, rot, tr, capture_time) -> None:
        blocks = await asyncio.to_thread(encoder.push, rot, tr)  # a block's search stays off the event loop
        if self.header is None:
            self.header = encoder.header
            self._held = KeySet(self.header)
            self.state = "live"
            self._publish()
        self.frames = encoder.frames_seen
        self._emit(blocks, capture_time)


class _SourceError(Exception):
    pass


def _read_source(source: str, follow: bool, chunks: asyncio.Queue, loop, stop: threading.Event) -> None:
    """Thread: hand the source's text to the event loop in chunks; None at its end."""
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")

    def put(item):
        fut = asyncio.run_coroutine_threadsafe(chunks.put(item), loop)
        while not stop.is_set():
            try:
                return fut.result(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return None

    try:
        f = sys.stdin.buffer if source == "-" else open(source, "rb")
    except OSError as e:
        put(e)
        return
    try:
        while not stop.is_set():
            data = f.read1(65536) if source == "-" else f.read(65536)
            if data:
                put(decoder.decode(data))
                continue
            if source == "-" or not follow:
                put(decoder.decode(b"", final=True))
                put(None)
                return
            time.sleep(0.02)  # a growing file: wait for more
    except OSError as e:
        put(e)
    finally:
        if source != "-":
            f.close()


# -- the server -----------------------------------------------------------------------------------

class _Client:
    """One connection: its open streams and its send lock."""

    def __init__(self, ws, server: "Server"):
        self.ws = ws
        self.server = server
        self.streams: dict[int, asyncio.Task] = {}
        self.bad = 0
        self.closing = False

    async def send(self, message) -> None:
        """Send, or close the connection with 4001 if the client does not read in time."""
        try:
            await asyncio.wait_for(self.ws.send(message), self.server.limits.send_timeout)
        except asyncio.TimeoutError:
            await self.close(CLOSE_SLOW, f"the client did not read for {self.server.limits.send_timeout:g} s")
            raise _Closed() from None

    async def json(self, obj) -> None:
        await self.send(json.dumps(obj, separators=(",", ":")))

    async def close(self, code: int, reason: str) -> None:
        if not self.closing:
            self.closing = True
            self.server.log(f"closing a client ({code}: {reason})")
            try:  # a client that does not read cannot take the close frame either: then the TCP connection goes
                await asyncio.wait_for(self.ws.close(code, reason[:120]), self.server.limits.send_timeout)
            except asyncio.TimeoutError:
                self.ws.transport.abort()

    async def error(self, code: str, message: str, stream=None) -> None:
        await self.json({"type": "error", "code": code, "message": message, "stream": stream})


class _Closed(Exception):
    pass


class Server:
    """The clips and live sources served, and the WebSocket server that serves them.

    ``archives``: .mch5 paths; ``live``: ``[(name, source)]`` with source a BVH path or ``-``
    (stdin). Run with ``await server.start(host, port)`` (returns the port) and ``await
    server.stop()``, or `serve` from the command line."""

    def __init__(self, archives=(), live=(), tiers_mm=DEFAULT_TIERS_MM, live_max_error_mm: float = 1.0,
                 lookahead: int = DEFAULT_LOOKAHEAD, follow: bool = False, units=None, limits: Limits = Limits(),
                 log=None):
        self.limits = limits
        self.tiers_mm = parse_tiers(tiers_mm)
        self.clips: dict = {}
        self.log = log or (lambda text: None)
        for path in archives:
            with Archive(path) as arc:
                for name in arc.names:
                    info = arc.info(name)
                    info["fps"] = arc.decoder(name).rate
                    info["tiers"] = arc.tiers(name)
                    self._add(StoredClip(self._unique(name), str(path), name, info, self.tiers_mm, limits))
        for name, source in live:
            if source != "-" and not Path(source).is_file():
                raise InvalidParameterError(f"{source}: no such file (a live source is a BVH file, a growing file, or - for stdin)")
            self._add(LiveSource(self._unique(name), source, live_max_error_mm, lookahead, follow, units, limits))
        if not self.clips:
            raise InvalidParameterError("nothing to serve: give .mch5 files or --live sources")
        self._server = None
        self.clients = 0

    def _unique(self, name: str) -> str:
        out, n = name, 2
        while out in self.clips:
            out, n = f"{name}_{n}", n + 1
        return out

    def _add(self, clip) -> None:
        self.clips[clip.name] = clip

    async def start(self, host: str = "127.0.0.1", port: int = 8765) -> int:
        ws_serve = _ws()

        def admit(connection, request):
            if self.clients >= self.limits.max_clients:
                return connection.respond(503, f"mocodec serve: {self.clients} clients already (the limit); try again later\n")
            return None

        for clip in self.clips.values():
            if isinstance(clip, LiveSource) and clip.task is None:
                clip.task = asyncio.ensure_future(clip.run())
        self._server = await ws_serve(self._handle, host, port, subprotocols=[PROTOCOL], process_request=admit,
                                      max_size=self.limits.max_message, max_queue=self.limits.max_queue,
                                      write_limit=self.limits.write_limit, server_header=SERVER,
                                      compression=None)  # keys blocks are packed already; deflate per client costs CPU per client
        return self._server.sockets[0].getsockname()[1]

    async def stop(self) -> None:
        for clip in self.clips.values():
            if isinstance(clip, LiveSource) and clip.task is not None:
                clip.task.cancel()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    async def _handle(self, ws) -> None:
        client = _Client(ws, self)
        self.clients += 1
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:  # the kernel's buffer for this client is bounded too (Linux doubles it)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.limits.write_limit)
        try:
            await client.json({"type": "hello", "protocol": PROTOCOL_VERSION, "server": SERVER,
                               "limits": {"max_message": self.limits.max_message, "max_streams": self.limits.max_streams,
                                          "send_timeout": self.limits.send_timeout, "live_lag": self.limits.live_lag}})
            async for message in ws:
                await self._message(client, message)
        except _Closed:
            pass
        except Exception as e:  # noqa: BLE001  a closed connection, or a bug: this client only
            from websockets.exceptions import ConnectionClosed

            if not isinstance(e, ConnectionClosed):
                self.log(f"internal error with a client: {type(e).__name__}: {e}")
                await client.close(1011, "internal error")
        finally:
            self.clients -= 1
            for task in client.streams.values():
                task.cancel()

    async def _message(self, client: _Client, message) -> None:
        if isinstance(message, bytes):
            return await self._bad(client, "binary messages are not part of the protocol from a client; send JSON text")
        try:
            obj = json.loads(message)
        except json.JSONDecodeError as e:
            return await self._bad(client, f"the message is not JSON ({e})")
        if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
            return await self._bad(client, "a message is a JSON object with a string 'type'")
        kind = obj["type"]
        if kind == "list":
            return await client.json({"type": "clips", "clips": [c.describe() for c in self.clips.values()]})
        if kind == "open":
            return await self._open(client, obj)
        if kind == "stop":
            sid = obj.get("stream")
            task = client.streams.get(sid) if type(sid) is int else None
            if task is None:
                return await client.error("unknown_stream", f"no open stream {sid!r}", sid if type(sid) is int else None)
            task.cancel()
            return None
        return await self._bad(client, f"unknown message type {kind!r} (expected list, open or stop)")

    async def _bad(self, client: _Client, text: str) -> None:
        client.bad += 1
        if client.bad > self.limits.max_bad:
            await client.close(CLOSE_MALFORMED, f"more than {self.limits.max_bad} malformed messages")
            raise _Closed()
        await client.error("malformed", text)

    async def _open(self, client: _Client, obj: dict) -> None:
        sid = obj.get("stream")
        if type(sid) is not int or not 0 <= sid <= 65535:
            return await self._bad(client, "open needs 'stream': an integer 0-65535 that names the stream")
        if sid in client.streams:
            return await client.error("stream_in_use", f"stream {sid} is open; stop it or use another number", sid)
        if len(client.streams) >= self.limits.max_streams:
            return await client.error("too_many_streams", f"{self.limits.max_streams} streams are open (the limit)", sid)
        name = obj.get("clip")
        clip = self.clips.get(name) if isinstance(name, str) else None
        if clip is None:
            names = list(self.clips)
            return await client.error("unknown_clip", f"no clip {name!r}; this server has {', '.join(names[:10])}"
                                      f"{', ...' if len(names) > 10 else ''} (send list)", sid)
        tier = obj.get("tier", -1)
        n = len(clip.tiers_mm)
        if type(tier) is not int or not -n <= tier < n:
            return await client.error("bad_tier", f"clip {name!r} has tiers 0-{n - 1} "
                                      f"({', '.join(f'{b:g} mm' for b in clip.tiers_mm)}); got {tier!r}", sid)
        run = self._live if isinstance(clip, LiveSource) else self._stored
        task = asyncio.ensure_future(self._stream(client, sid, run(client, sid, clip, tier % n)))
        client.streams[sid] = task

    async def _stream(self, client: _Client, sid: int, body) -> None:
        try:
            await body
        except asyncio.CancelledError:
            if not client.closing:
                try:
                    await client.json({"type": "end", "stream": sid, "reason": "stopped"})
                except Exception:  # noqa: BLE001  the connection went away meanwhile
                    pass
        except _Closed:
            pass
        except MocodecError as e:
            await client.error("clip_failed", str(e), sid)
        except Exception as e:  # noqa: BLE001
            from websockets.exceptions import ConnectionClosed

            if not isinstance(e, ConnectionClosed):
                self.log(f"internal error streaming {sid}: {type(e).__name__}: {e}")
                await client.error("internal", f"{type(e).__name__}: {e}", sid)
        finally:
            client.streams.pop(sid, None)

    def _header(self, sid: int, clip, header: KeyHeader, tiers: list, tier: int, live: bool) -> dict:
        return {"type": "header", "stream": sid, "clip": clip.name, "live": live, "interpolation": "LINEAR",
                "tier": tier, "tiers": tiers, **header.to_json()}

    async def _stored(self, client: _Client, sid: int, clip: StoredClip, tier: int) -> None:
        prepared = await clip.prepare()
        tiers = [{"max_error_mm": t["max_error_mm"], "reached_mm": t["reached_mm"], "keys": t["keys"], "bytes": t["bytes"]}
                 for t in prepared.tiers]
        await client.json(self._header(sid, clip, prepared.header, tiers, tier, False))
        last = clip.frame_count - 1
        for k in range(tier + 1):
            t = prepared.tiers[k]
            for i, piece in enumerate(t["pieces"]):
                through = last if i == len(t["pieces"]) - 1 else TIER_OPEN
                await client.send(KEYS_HEADER.pack(KEYS_MESSAGE, k, sid, through, 0.0) + piece)
            await client.json({"type": "tier", "stream": sid, "tier": k, **tiers[k]})
        await client.json({"type": "end", "stream": sid, "reason": "complete", "frame_count": clip.frame_count})

    async def _live(self, client: _Client, sid: int, live: LiveSource, tier: int) -> None:
        while live.header is None and not live.done:
            await live.changed()
        if live.header is None:
            await client.json({"type": "end", "stream": sid, "reason": "failed", "message": live.message})
            return
        tiers = [{"max_error_mm": live.max_error_mm}]
        await client.json(self._header(sid, live, live.header, tiers, 0, True) | {"lookahead_frames": live.lookahead})
        i, joined = 0, len(live.history)
        while True:
            while i < len(live.history):
                payload, through, captured, made = live.history[i]
                if i >= joined and time.time() - made > self.limits.live_lag:
                    await client.close(CLOSE_SLOW, f"the client fell {time.time() - made:.1f} s behind the live stream")
                    raise _Closed()
                await client.send(KEYS_HEADER.pack(KEYS_MESSAGE, 0, sid, through, captured) + payload)
                i += 1
            if live.done:
                reason = "complete" if live.state == "ended" else "failed"
                await client.json({"type": "end", "stream": sid, "reason": reason, "message": live.message,
                                   "frame_count": live.frames})
                return
            await live.changed()


# -- the command ----------------------------------------------------------------------------------

def serve(args) -> int:
    from .codec_cmd import parse_length_mm

    tiers = parse_tiers([parse_length_mm(t) for t in args.tiers.split(",") if t.strip()])
    live = []
    for src in args.live or []:
        live.append(("stdin" if src == "-" else Path(src).stem, src))
    limits = Limits(max_clients=args.max_clients, stall_timeout=args.stall_timeout, send_timeout=args.send_timeout)
    server = Server(args.archives, live, tiers, parse_length_mm(args.max_error), args.lookahead, args.follow,
                    args.units, limits, log=lambda text: print(f"mocodec serve: {text}", file=sys.stderr, flush=True))

    async def main():
        port = await server.start(args.host, args.port)
        n = len(server.clips)
        print(f"serving {n} clip{'s' if n != 1 else ''} on ws://{args.host}:{port}/ (subprotocol {PROTOCOL}); "
              f"Ctrl-C stops", flush=True)
        for c in server.clips.values():
            d = c.describe()
            what = "live" if d["live"] else f"{d['frame_count']} frames at {d['fps']:g} Hz"
            print(f"  {c.name}: {what}, tiers {', '.join(f'{b:g} mm' for b in d['tiers'])}", flush=True)
        try:
            await asyncio.Event().wait()
        finally:
            await server.stop()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        print("mocodec serve: stopped", file=sys.stderr)
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="stream engine keyframes of .mch5 clips or live BVH over WebSocket",
                       description="Serve clips of .mch5 files, and live BVH sources, as engine keyframes over "
                                   "WebSocket (docs/protocol.md): a client (the JS module tools/web/mocodec-stream.js, "
                                   "or mocodec.tools.stream) interpolates them as glTF LINEAR does, and each tier's "
                                   "bound holds on what it computes. Needs pip install 'mocodec[serve]'.")
    p.add_argument("archives", nargs="*", metavar="ARCHIVE.mch5", help=".mch5 files whose clips to serve")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1, this machine only; "
                                                       "0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default: 8765; 0 picks a free one and prints it)")
    p.add_argument("--tiers", default=",".join(f"{b:g}mm" for b in DEFAULT_TIERS_MM), metavar="B1,B2,...",
                   help="the tiers of clips not encoded with --tiers, coarse first (default: 10mm,1mm,0.1mm); built "
                        "when a client first asks for the clip")
    p.add_argument("--live", action="append", metavar="SOURCE",
                   help="a live BVH source: a file replayed at its own frame rate, a growing file with --follow, or - "
                        "for stdin; repeat for several (each is a clip named after its file)")
    p.add_argument("--follow", action="store_true",
                   help="read live files as they grow (tail -f): frames leave as they are written, and the stream "
                        "ends when nothing arrives for --stall-timeout (default: replay each file at its rate)")
    p.add_argument("--max-error", default="1mm", metavar="VALUE[mm|cm|m]",
                   help="the bound of live streams (default: 1mm; a bare number is mm)")
    p.add_argument("--lookahead", type=int, default=DEFAULT_LOOKAHEAD, metavar="FRAMES",
                   help=f"live streams: frames per block of the online encoder, the delay it adds: a frame waits for at "
                        f"most FRAMES - 1 later ones (default: {DEFAULT_LOOKAHEAD}, 58 ms at 120 Hz)")
    p.add_argument("--units", choices=["m", "cm", "mm", "inch", "acclaim"], default=None,
                   help="live BVH: length unit of its numbers (default: guessed from the skeleton's height)")
    p.add_argument("--stall-timeout", type=float, default=Limits.stall_timeout, metavar="SECONDS",
                   help=f"a live source that sends nothing this long is ended (default: {Limits.stall_timeout:g})")
    p.add_argument("--send-timeout", type=float, default=Limits.send_timeout, metavar="SECONDS",
                   help=f"a client that reads nothing this long while the server waits to send is closed with code "
                        f"4001 (default: {Limits.send_timeout:g})")
    p.add_argument("--max-clients", type=int, default=Limits.max_clients, metavar="N",
                   help=f"connections at once; more are refused with HTTP 503 (default: {Limits.max_clients})")
    p.set_defaults(run=serve)
