"""`mocodec view FILE...`: a local page that plays the source and the decoded or engine motion side
by side, with the keyframes on the timeline and in a strip, and the per-frame error under them.

The page (``tools/web/``: HTML, CSS and ES modules, drawn on 2D canvases, nothing fetched from
anywhere else) is served from this process on 127.0.0.1 with the motion as JSON: world points per
frame (`view_scene`). Endpoints: ``/`` the page, ``/<asset>`` its files, ``/api/scene.json`` the
groups and figures, ``/api/figure/<n>.json`` one figure's points, keys and errors (the engine's
made on first request).
"""

from __future__ import annotations

import errno
import http.server
import ipaddress
import json
import re
import signal
import sys
import threading
import webbrowser
from pathlib import Path

from ..codec.engine import INTERPOLATIONS, LINEAR
from ..codec.errors import InvalidParameterError
from .codec_cmd import parse_length_mm
from .inputs import add_input_options
from .view_scene import STRIP_DEFAULT, Scene, build_scene

__all__ = ["add_parser", "cmd_view", "make_server", "WEB"]

WEB = Path(__file__).resolve().parent / "web"
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8"}
COMPARE = ("decode", "engine", "both")
_FIGURE = re.compile(r"/api/figure/(\d{1,9})\.json")


def _assets() -> dict:
    """The page's files by URL path, read once (a fixed set: no request names a path on disk)."""
    files = {"/" + p.name: p for p in WEB.iterdir() if p.suffix in TYPES and p.is_file()}
    if "/viewer.html" not in files:
        raise InvalidParameterError(f"the viewer's page is missing from {WEB} (a broken install: reinstall mocodec)")
    files["/"] = files["/viewer.html"]
    return {k: (p.read_bytes(), TYPES[p.suffix]) for k, p in files.items()}


class _Handler(http.server.BaseHTTPRequestHandler):
    server_version = "mocodec-view"
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):  # the terminal shows the address and errors, not every request
        pass

    def _send(self, status: int, body: bytes, ctype: str = "text/plain; charset=utf-8", head: bool = False):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def do_HEAD(self):
        self.do_GET(head=True)

    def do_GET(self, head: bool = False):
        srv = self.server
        if srv.hosts is not None and self.headers.get("Host", "") not in srv.hosts:
            # served on loopback: a page from elsewhere that resolves its name to 127.0.0.1 gets nothing
            return self._send(403, b"forbidden: use the address mocodec view printed\n", head=head)
        path = self.path.split("?", 1)[0]
        if path in srv.assets:
            body, ctype = srv.assets[path]
            return self._send(200, body, ctype, head)
        if path == "/api/scene.json":
            return self._send(200, srv.scene_bytes, "application/json", head)
        m = _FIGURE.fullmatch(path)
        if m and int(m.group(1)) < len(srv.scene.figures):
            try:
                data = srv.scene.figure_data(int(m.group(1)))
            except Exception as e:  # a figure that cannot be made: the page says so, the server stays up
                msg = json.dumps({"error": f"{type(e).__name__}: {e}"}).encode()
                return self._send(500, msg, "application/json", head)
            return self._send(200, json.dumps(data).encode(), "application/json", head)
        return self._send(404, b"not found\n", head=head)


class ViewServer(http.server.ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    stopping = False

    def handle_error(self, request, client_address):
        """A browser that goes away mid-request is no error; anything else is one line, not a
        traceback; nothing while stopping (a request thread cut short by the exit)."""
        e = sys.exc_info()[1]
        if self.stopping or isinstance(e, (ConnectionError, TimeoutError)):
            return
        print(f"mocodec view: error answering {client_address[0]}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)

    def __init__(self, address, scene: Scene | None = None):
        super().__init__(address, _Handler)
        self.assets = _assets()
        if scene is not None:
            self.show(scene)
        host, port = self.server_address[:2]
        self.url = f"http://{host}:{port}/" if ":" not in host else f"http://[{host}]:{port}/"
        self.hosts = None
        if _loopback(host):
            self.hosts = {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]", host)}


    def show(self, scene: Scene) -> None:
        """What to serve (before `serve_forever`: the port is taken first, so that a port in use
        is found before the inputs are read and encoded)."""
        self.scene = scene
        self.scene_bytes = json.dumps(scene.scene_json()).encode()


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def make_server(scene: Scene | None, host: str = "127.0.0.1", port: int = 0) -> ViewServer:
    """The viewer's HTTP server bound to ``host:port`` (0: any free port), not yet serving;
    ``scene`` None: given later with `ViewServer.show`."""
    if not 0 <= port <= 65535:
        raise InvalidParameterError(f"--port must be 0 to 65535, got {port}")
    try:
        return ViewServer((host, port), scene)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            what = "choose another --port, or 0 for any free one"
        else:  # not an address of this machine, or not an address at all
            what = "--host must be an address of this machine, such as the default 127.0.0.1"
        raise InvalidParameterError(f"cannot serve on {host}:{port}: {e.strerror or e} ({what})") from None


def cmd_view(args) -> int:
    bound = None if args.max_error is None else parse_length_mm(args.max_error)
    if args.strip < 0:
        raise InvalidParameterError(f"--strip must be 0 or more keyframes, got {args.strip}")
    if not 0 <= args.port <= 65535:
        raise InvalidParameterError(f"--port must be 0 to 65535, got {args.port}")
    server = make_server(None, args.host, args.port)
    try:
        server.show(build_scene(args, args.files, bound, strip=args.strip, compare=args.compare,
                                interpolation=args.interpolation.upper(), say=lambda s: print(s, flush=True)))
    except BaseException:
        server.server_close()
        raise
    if not _loopback(args.host):
        print(f"note: serving on {args.host}, not loopback: anyone who can reach this machine can see the page",
              file=sys.stderr)
    print(f"mocodec view: serving {server.url} (Ctrl-C stops)", flush=True)
    if not args.no_open:
        threading.Thread(target=webbrowser.open, args=(server.url,), daemon=True).start()
    previous = signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops it as Ctrl-C does
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.stopping = True
        server.server_close()
    print("mocodec view: stopped", flush=True)
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def add_parser(sub) -> None:
    p = sub.add_parser(
        "view", help="play the source and the decoded or engine motion side by side in your browser",
        description="Play a clip's source and its decoded motion (and, on request, the motion an engine computes "
                    "from the glTF keys `mocodec export` writes) side by side on a local page: play/pause, scrub, "
                    "speed, orbit (drag) and zoom (wheel); the keyframes on the timeline and as a strip of poses; "
                    "the per-frame error under them (ACL's shell metric and joint/end-site positions, mm) with the "
                    "bound. A BVH/AMC file is encoded at --max-error; a .mch5 clip is shown against its source "
                    "when that file (by the name the .mch5 records) is beside it, else alone. Several files are "
                    "shown side by side; .mch5 files of one source share its figure. The page is served from this "
                    "machine, nothing is fetched from the internet; Ctrl-C stops the server.")
    p.add_argument("files", nargs="+", metavar="FILE", help="BVH, AMC or .mch5 files")
    p.add_argument("--clip", default=None, metavar="NAME", help="which clip of a .mch5 archive (default: the only one)")
    p.add_argument("--max-error", default=None, metavar="VALUE[mm|cm|m]",
                   help="the error bound to encode mocap files at, and of the engine keys (default: 0.1mm; "
                        "for a .mch5 file, the bound it was encoded with; a bare number is mm)")
    p.add_argument("--compare", choices=COMPARE, default="decode",
                   help="what the page shows beside the source at first: mocodec's decoded motion, the engine's "
                        "motion from glTF keys, or both (default: decode; the page switches)")
    p.add_argument("--interpolation", choices=[i.lower() for i in INTERPOLATIONS], default=LINEAR.lower(),
                   help="glTF key interpolation of the engine figure (default: linear, what `mocodec export` "
                        "keeps on the dev clips)")
    p.add_argument("--strip", type=int, default=STRIP_DEFAULT, metavar="N",
                   help=f"keyframes in the strip: the first N the encoder's keyframe selector picks "
                        f"(default: {STRIP_DEFAULT}; 0 hides it)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default: 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=0, help="port to serve on (default: 0, any free port)")
    p.add_argument("--no-open", action="store_true",
                   help="print the page's address instead of opening it in your browser (default: open it)")
    add_input_options(p)
    p.set_defaults(run=cmd_view)
