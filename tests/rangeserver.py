"""A local HTTP server for remote-reading tests: serves one folder, honours ``Range:`` (one
``bytes=a-b`` range, as fsspec sends), and counts every request and body byte it sends."""

from __future__ import annotations

import re
import threading
from contextlib import contextmanager
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")


class Counter:
    def __init__(self):
        self.lock = threading.Lock()
        self.reset()

    def reset(self):
        with self.lock:
            self.requests, self.bytes, self.ranges = 0, 0, []

    def add(self, start: int, length: int):
        with self.lock:
            self.requests += 1
            self.bytes += length
            self.ranges.append((start, length))


class _Handler(SimpleHTTPRequestHandler):
    def __init__(self, *args, counter: Counter, ranges: bool, **kwargs):
        self.counter, self.ranges = counter, ranges
        super().__init__(*args, **kwargs)

    def log_message(self, *args):  # quiet
        pass

    def do_GET(self):
        path = Path(self.translate_path(self.path))
        if not path.is_file():
            self.send_error(404)
            return
        data = path.read_bytes()
        m = _RANGE.match(self.headers.get("Range", ""))
        if self.ranges and m and (m.group(1) or m.group(2)):
            if m.group(1):
                a = int(m.group(1))
                b = min(int(m.group(2)) if m.group(2) else len(data) - 1, len(data) - 1)
            else:  # a suffix: the last n bytes
                a, b = max(0, len(data) - int(m.group(2))), len(data) - 1
            if a >= len(data) or b < a:
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.end_headers()
                return
            body = data[a : b + 1]
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {a}-{b}/{len(data)}")
        else:
            a, body = 0, data
            self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        if self.ranges:
            self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        self.counter.add(a, len(body))  # before the body: the client may go on as soon as it has it
        self.wfile.write(body)

    def do_HEAD(self):
        path = Path(self.translate_path(self.path))
        if not path.is_file():
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Length", str(path.stat().st_size))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()


@contextmanager
def serve(folder, ranges: bool = True):
    """``(base URL, Counter)`` of a server on 127.0.0.1 serving ``folder`` while the block runs;
    ``ranges=False``: one that ignores ``Range:`` and always sends the whole file."""
    counter = Counter()
    handler = partial(_Handler, counter=counter, ranges=ranges, directory=str(folder))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", counter
    finally:
        server.shutdown()
        server.server_close()
