"""A `mocodec serve` server on 127.0.0.1 in a background thread, for the stream tests."""

from __future__ import annotations

import asyncio
import contextlib
import threading

from mocodec.tools.serve import Server


@contextlib.contextmanager
def running(server: Server):
    """Start ``server`` on a free port in its own event loop thread; yields its ws:// URL."""
    loop = asyncio.new_event_loop()
    started = threading.Event()
    port = []

    def run():
        asyncio.set_event_loop(loop)
        try:
            port.append(loop.run_until_complete(server.start("127.0.0.1", 0)))
        finally:
            started.set()
        loop.run_forever()

    thread = threading.Thread(target=run, name="mocodec test server", daemon=True)
    thread.start()
    started.wait(30)
    if not port:
        raise RuntimeError("the test server did not start")
    try:
        yield f"ws://127.0.0.1:{port[0]}/"
    finally:
        asyncio.run_coroutine_threadsafe(server.stop(), loop).result(30)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(30)
        loop.close()
