"""A Python client of `mocodec serve` (the protocol: docs/protocol.md), for tests, tools and
Python engines (Blender, Panda3D): connect, open a clip, take poses at any time.

    from mocodec.tools.stream import Client

    with Client("ws://127.0.0.1:8765/") as c:
        print(c.clips())                       # what the server has
        s = c.open("walk", tier=1)             # tiers 0 and 1 (10 mm, then 1 mm by default)
        s.wait()                               # until the tier asked for is complete
        rotations, translations = s.pose(0.5)  # (J, 4) xyzw quaternions, (J, 3) metres, local

A stream's poses are glTF LINEAR interpolation of the keys received, computed as three.js does
(`keystream.KeySet`): within the bound of the last complete tier at every source frame (for a
live stream: at every frame up to ``s.through``). Messages are read on a background thread;
every method may be called from any thread. Needs ``websockets`` (``pip install 'mocodec[serve]'``).
"""

from __future__ import annotations

import json
import threading
import time

from ..codec.errors import FormatError, InvalidParameterError, StreamError
from ..codec.keystream import KeyHeader, KeySet, unpack_records
from .serve import KEYS_HEADER, KEYS_MESSAGE, PROTOCOL, TIER_OPEN

__all__ = ["Client", "Stream", "parse_keys_message"]


def parse_keys_message(data: bytes):
    """``(tier, stream, through, captured, keys block)`` of a binary KEYS message."""
    if len(data) < KEYS_HEADER.size or data[0] != KEYS_MESSAGE:
        raise StreamError(f"a binary message that is not a KEYS message (type {data[0] if data else None}, "
                          f"{len(data)} bytes)")
    kind, tier, stream, through, captured = KEYS_HEADER.unpack_from(data, 0)
    return tier, stream, through, captured, memoryview(data)[KEYS_HEADER.size:]


class Stream:
    """One open stream (`Client.open`).

    Attributes: ``clip``; ``id``; ``info`` (the header message: tiers, live, lookahead...);
    ``header`` (`keystream.KeyHeader`); ``tier``: the last complete tier (-1 before the first);
    ``through``: the last frame whose pose is final (-1 before any); ``ended``: None, or the
    end message; ``arrivals``: ``(through frame, capture time, arrival time)`` of each keys
    message that completed frames (seconds of each side's clock; for latency).
    """

    def __init__(self, client: "Client", sid: int, clip: str, want: int):
        self.client = client
        self.id = sid
        self.clip = clip
        self.want = want
        self.info: dict | None = None
        self.header: KeyHeader | None = None
        self.tier = -1
        self.through = -1
        self.ended: dict | None = None
        self.error: StreamError | None = None
        self.arrivals: list = []
        self.bytes = 0
        self._keys: KeySet | None = None  # the complete tiers (or the live keys so far)
        self._staging: KeySet | None = None  # a tier's first pieces, until its last arrives
        self._cond = threading.Condition()

    # -- from the reader thread ---------------------------------------------------------------

    def _on_json(self, msg: dict) -> None:
        with self._cond:
            kind = msg["type"]
            if kind == "header":
                self.info = msg
                self.want = int(msg.get("tier", self.want))
                self.header = KeyHeader.from_json(msg, f"stream {self.id} header")
                self._keys = KeySet(self.header)
            elif kind == "end":
                self.ended = msg
                if msg.get("reason") == "failed":
                    self.error = StreamError(f"clip {self.clip!r}: {msg.get('message', 'the stream failed')}", "failed")
            elif kind == "error":
                self.error = StreamError(f"clip {self.clip!r}: {msg.get('message')}", msg.get("code"))
                self.ended = msg
            self._cond.notify_all()

    def _on_keys(self, tier: int, through: int, captured: float, block, size: int) -> None:
        now = time.time()
        with self._cond:
            if self.header is None:
                raise StreamError(f"stream {self.id}: keys before its header")
            base = self._staging if self._staging is not None else self._keys
            records = unpack_records(block, self.header.joint_count, self.header.frame_count,
                                     f"stream {self.id}, tier {tier}", base)
            live = bool(self.info.get("live"))
            if through == TIER_OPEN:  # more of this tier follows: keep it aside
                if self._staging is None:
                    self._staging = self._keys.copy()
                self._staging.apply(records)
            else:
                if self._staging is not None:
                    self._staging.apply(records)
                    self._keys, self._staging = self._staging, None
                else:
                    self._keys.apply(records)
                self.through = through
                self.tier = tier if not live else 0
                self.arrivals.append((through, captured, now))
            self.bytes += size
            self._cond.notify_all()

    def _fail(self, error: StreamError) -> None:
        with self._cond:
            if self.ended is None:
                self.error = error
                self.ended = {"type": "end", "reason": "closed", "message": str(error)}
            self._cond.notify_all()

    # -- for the caller ------------------------------------------------------------------------

    def wait(self, tier: int | None = None, frame: int | None = None, timeout: float | None = 60.0) -> "Stream":
        """Block until ``tier`` is complete (default: the tier asked for), or for a live stream
        until frame ``frame`` is final (default: its end); StreamError if it fails first."""
        deadline = None if timeout is None else time.monotonic() + timeout

        def ready():
            if self.error is not None or self.ended is not None:
                return True
            if self.info is None:
                return False
            if self.info.get("live"):
                return self.ended is not None if frame is None else self.through >= frame or self.ended is not None
            return self.tier >= (self.want if tier is None else tier) or self.ended is not None

        with self._cond:
            while not ready():
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise StreamError(f"clip {self.clip!r}: timed out after {timeout:g} s waiting for "
                                      f"{'frame ' + str(frame) if frame is not None else 'tier ' + str(tier if tier is not None else self.want)}")
                self._cond.wait(left)
            if self.error is not None:
                raise self.error
        return self

    @property
    def keys(self) -> KeySet:
        """The keys of the complete tiers (a copy: the stream may go on)."""
        with self._cond:
            if self._keys is None:
                raise StreamError(f"clip {self.clip!r}: no header yet (wait() first)")
            return self._keys.copy()

    def poses(self, times):
        """Local rotations ``(N, J, 4)`` and translations ``(N, J, 3)`` (metres) at ``times`` seconds."""
        with self._cond:
            if self._keys is None:
                raise StreamError(f"clip {self.clip!r}: no header yet (wait() first)")
            return self._keys.poses(times)

    def pose(self, t: float):
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` (metres) at ``t`` seconds."""
        rot, tr = self.poses([t])
        return rot[0], tr[0]

    def wait_end(self, timeout: float | None = 60.0) -> dict:
        """Block until the stream's end (or error) message; returns it (StreamError on a failure)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self.ended is None:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise StreamError(f"clip {self.clip!r}: no end of stream in {timeout:g} s")
                self._cond.wait(left)
            if self.error is not None:
                raise self.error
            return self.ended

    def stop(self) -> None:
        """Ask the server to stop sending this stream (what arrived stays)."""
        self.client._send({"type": "stop", "stream": self.id})


class Client:
    """A connection to a `mocodec serve` server (``url`` like ``ws://127.0.0.1:8765/``)."""

    def __init__(self, url: str = "ws://127.0.0.1:8765/", timeout: float = 10.0, max_size: int = 64 << 20):
        try:
            from websockets.sync.client import connect
        except ImportError:
            raise InvalidParameterError("the stream client needs the websockets package: pip install 'mocodec[serve]'") from None
        from websockets.exceptions import InvalidHandshake, InvalidURI

        try:
            # entered as a context manager (what websockets 17 asks for); closed by close()
            self._ws = connect(url, subprotocols=[PROTOCOL], open_timeout=timeout, max_size=max_size).__enter__()
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as e:
            raise StreamError(f"{url}: cannot connect ({e})") from None
        self.url = url
        self._streams: dict[int, Stream] = {}
        self._replies: list = []
        self._cond = threading.Condition()
        self._next = 0
        self.closed: StreamError | None = None
        self.hello = self._recv_json()
        if self.hello.get("type") != "hello":
            raise StreamError(f"{url}: the server did not say hello ({self.hello!r:.200})")
        self._thread = threading.Thread(target=self._read, name="mocodec stream client", daemon=True)
        self._thread.start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=5)

    def _recv_json(self) -> dict:
        msg = self._ws.recv(timeout=10)
        try:
            out = json.loads(msg)
        except (TypeError, json.JSONDecodeError):
            raise StreamError(f"{self.url}: expected a JSON message, got {msg!r:.100}") from None
        if not isinstance(out, dict) or not isinstance(out.get("type"), str):
            raise StreamError(f"{self.url}: a message without a type ({out!r:.100})")
        return out

    def _send(self, obj: dict) -> None:
        if self.closed is not None:
            raise self.closed
        self._ws.send(json.dumps(obj))

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for msg in self._ws:
                if isinstance(msg, bytes):
                    tier, sid, through, captured, block = parse_keys_message(msg)
                    s = self._streams.get(sid)
                    if s is None:
                        continue  # a stream stopped meanwhile
                    try:
                        s._on_keys(tier, through, captured, block, len(msg))
                    except FormatError as e:
                        s._fail(StreamError(f"stream {sid}: a malformed keys message ({e})"))
                    continue
                obj = json.loads(msg)
                sid = obj.get("stream")
                if obj.get("type") in ("header", "end", "tier") or (obj.get("type") == "error" and sid in self._streams):
                    s = self._streams.get(sid)
                    if s is not None:
                        s._on_json(obj)
                    continue
                with self._cond:
                    self._replies.append(obj)
                    self._cond.notify_all()
            why = StreamError(f"{self.url}: the server closed the connection", 1000)
        except ConnectionClosed as e:
            code = e.rcvd.code if e.rcvd is not None else None
            reason = e.rcvd.reason if e.rcvd is not None else "no close frame"
            why = StreamError(f"{self.url}: the connection closed ({code}: {reason})", code)
        except (StreamError, ValueError) as e:
            why = StreamError(f"{self.url}: {e}")
        self.closed = why
        for s in list(self._streams.values()):
            s._fail(why)
        with self._cond:
            self._cond.notify_all()

    def _reply(self, kind: str, timeout: float = 30.0) -> dict:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for i, r in enumerate(self._replies):
                    if r["type"] in (kind, "error"):
                        del self._replies[i]
                        if r["type"] == "error":
                            raise StreamError(f"{self.url}: {r.get('message')}", r.get("code"))
                        return r
                if self.closed is not None:
                    raise self.closed
                left = deadline - time.monotonic()
                if left <= 0:
                    raise StreamError(f"{self.url}: no {kind} reply in {timeout:g} s")
                self._cond.wait(left)

    def clips(self) -> list[dict]:
        """The clips the server has: name, live, frame_count, fps, tiers (mm)..."""
        self._send({"type": "list"})
        return self._reply("clips")["clips"]

    def open(self, clip: str, tier: int | None = None) -> Stream:
        """Start receiving ``clip``: its tiers 0..``tier`` (default: every tier), or a live
        stream's keys (its history first). Returns at once; `Stream.wait` blocks."""
        sid = self._next
        self._next += 1
        s = Stream(self, sid, clip, -1 if tier is None else tier)
        self._streams[sid] = s
        msg = {"type": "open", "stream": sid, "clip": clip}
        if tier is not None:
            msg["tier"] = tier
        self._send(msg)
        return s
