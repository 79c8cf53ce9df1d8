"""Play glTF files in three.js in headless Chromium and read back what the engine computed.

The reusable half of the browser tests (and of benchmarks that score other tools' files the same
way): `serve` puts a folder of files, the sampling page (``harness/``) and the npm packages
(``node_modules/``, from ``npm ci`` in this folder) on 127.0.0.1; `sample` drives Debian's
chromium through the page with ``sample.js`` (playwright-core; ``browser.js`` launches it, for
``view.js`` too) and returns, per file, the world matrix of every node at every source frame
time; `validate` runs the Khronos glTF-Validator.
Nothing is fetched from the internet. `missing` says what is not installed (the tests skip with
that reason, or fail under CI=true: `require`).
"""

from __future__ import annotations

import base64
import contextlib
import functools
import http.server
import json
import os
import shutil
import struct
import subprocess
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

WEB = Path(__file__).resolve().parent
CHROMIUM = os.environ.get("MOCODEC_CHROMIUM", "/usr/bin/chromium")


def missing() -> str | None:
    """Why the browser harness cannot run here, or None when it can."""
    if shutil.which("node") is None:
        return "node is not installed (the browser tests need Node.js 18+ and npm)"
    for pkg in ("three", "playwright-core", "gltf-validator"):
        if not (WEB / "node_modules" / pkg / "package.json").exists():
            return f"npm package {pkg} is missing: run `npm ci` in {WEB}"
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        return f"chromium is not installed at {CHROMIUM} (Debian: apt-get install chromium; or set MOCODEC_CHROMIUM)"
    return None


def require() -> None:
    """In a test: skip it, saying what is missing, when the harness cannot run here; fail it
    instead under CI=true (CI installs everything, so a missing piece is a broken setup)."""
    import pytest

    reason = missing()
    if reason:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"browser tests cannot run in CI: {reason}")
        pytest.skip(reason)


class _Quiet(http.server.SimpleHTTPRequestHandler):
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, ".js": "text/javascript",
                      ".mjs": "text/javascript", ".glb": "model/gltf-binary", ".gltf": "model/gltf+json"}

    def log_message(self, *args):  # keep test output clean
        pass


@contextlib.contextmanager
def serve(files_dir: Path):
    """Serve ``files_dir`` as ``/files/``, the page as ``/harness/`` and the npm packages as
    ``/node_modules/`` on 127.0.0.1; yields the base URL."""
    with tempfile.TemporaryDirectory(prefix="mocodec-web-") as root:
        r = Path(root)
        (r / "files").symlink_to(Path(files_dir).resolve(), target_is_directory=True)
        (r / "harness").symlink_to(WEB / "harness", target_is_directory=True)
        (r / "node_modules").symlink_to(WEB / "node_modules", target_is_directory=True)
        handler = functools.partial(_Quiet, directory=root)
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            yield f"http://127.0.0.1:{server.server_address[1]}/"
        finally:
            server.shutdown()
            server.server_close()


@dataclass
class Sampled:
    """What three.js computed for one file: ``matrices (T, N, 3, 3)`` and ``positions (T, N, 3)``
    world transforms (metres) of glTF nodes ``nodes (N,)`` at frames ``k / fps``."""

    file: str
    nodes: np.ndarray
    names: list
    matrices: np.ndarray
    positions: np.ndarray
    fps: float
    revision: str
    console_errors: list
    tracks: dict | None = None  # "node.property" -> (times, values) float32, as three.js loaded them

    def of(self, node_indices) -> tuple[np.ndarray, np.ndarray]:
        """Matrices and positions of the given glTF nodes, in that order."""
        where = {int(n): i for i, n in enumerate(self.nodes)}
        cols = [where[int(n)] for n in node_indices]
        return self.matrices[:, cols], self.positions[:, cols]


def sample(files, timeout_s: float = 300.0, rates: dict | None = None) -> list[Sampled]:
    """Play each glTF file in three.js (one browser, one page for all) and return what it
    computed. ``files``: paths in one folder; ``rates``: optional ``{path: (fps, frames)}`` for
    files without mocodec's extras (other tools' output)."""
    return list(sample_iter(files, timeout_s, rates))


def sample_iter(files, timeout_s: float = 300.0, rates: dict | None = None):
    """`sample`, yielding each file's `Sampled` as soon as the browser has it (a long list of
    large clips need not sit in memory at once). ``timeout_s``: per file."""
    files = [Path(f) for f in files]
    folder = files[0].resolve().parent
    if any(f.resolve().parent != folder for f in files):
        raise ValueError("sample() serves one folder: put the files side by side")
    urls = []
    for f in files:
        url = "files/" + f.name
        if rates and f in rates:
            fps, frames = rates[f]
            url += f"#fps={fps!r}&frames={int(frames)}"
        urls.append(url)
    env = {**os.environ, "MOCODEC_CHROMIUM": CHROMIUM, "MOCODEC_TIMEOUT_MS": str(int(timeout_s * 1000))}
    with serve(folder) as base, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(["node", str(WEB / "sample.js"), base, *urls], cwd=WEB, env=env,
                                stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            for line in proc.stdout:
                yield _parse(json.loads(line))
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if proc.returncode != 0:
            err.seek(0)
            raise RuntimeError(f"the browser harness failed: {err.read().strip()[-2000:]}")


def _parse(r: dict) -> Sampled:
    if not r.get("ok"):
        raise RuntimeError(f"{r.get('file')}: the page failed: {r.get('error')}")
    nodes = np.array(r["nodes"], dtype=np.int64)
    world = np.frombuffer(base64.b64decode(r["world"]), dtype="<f8").reshape(r["frames"], nodes.size, 12)
    matrices = np.swapaxes(world[..., :9].reshape(r["frames"], nodes.size, 3, 3), -1, -2)  # columns -> rows
    tracks = {t["name"]: (np.frombuffer(base64.b64decode(t["times"]), dtype="<f4"),
                          np.frombuffer(base64.b64decode(t["values"]), dtype="<f4")) for t in r.get("tracks", [])}
    return Sampled(r["file"], nodes, r["names"], np.ascontiguousarray(matrices), np.ascontiguousarray(world[..., 9:]),
                   float(r["fps"]), r["revision"], r["console_errors"], tracks)


def decompressed(path: Path, out: Path) -> Path:
    """A copy of a glTF file with every EXT_meshopt_compression view decoded (meshoptimizer's own
    decoder, the ``meshopt`` package) into a plain buffer, so that the validator, which cannot
    look inside compressed views, checks the data itself (unit rotations, time ranges)."""
    import meshopt

    from mocodec.formats.gltf import read_gltf

    doc, data = read_gltf(path)
    chunks, size = [], 0
    for view in doc.get("bufferViews", []):
        ext = view.pop("extensions", {}).pop("EXT_meshopt_compression", None)
        if ext is None:
            raw = data[view.get("byteOffset", 0): view.get("byteOffset", 0) + view["byteLength"]]
        else:
            src = data[ext.get("byteOffset", 0): ext.get("byteOffset", 0) + ext["byteLength"]]
            raw = meshopt.decode_gltf_buffer(src, ext["count"], ext["byteStride"], ext["mode"],
                                             ext.get("filter", "NONE")).tobytes()
        pad = (-size) % 4
        chunks.append(b"\0" * pad)
        size += pad
        view.update(buffer=0, byteOffset=size)
        view.pop("extensions", None)
        chunks.append(raw)
        size += len(raw)
    doc["buffers"] = [{"byteLength": size}]
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in doc:
            doc[key] = [e for e in doc[key] if e != "EXT_meshopt_compression"]
            if not doc[key]:
                del doc[key]
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    body = b"".join(chunks)
    body += b"\0" * ((-len(body)) % 4)
    out = Path(out)
    out.write_bytes(struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(body)) + struct.pack("<II", len(text), 0x4E4F534A)
                    + text + struct.pack("<II", len(body), 0x004E4942) + body)
    return out


def play_streams(module: Path, jobs: list[dict], timeout_s: float = 300.0) -> list[dict]:
    """Run the package's JS stream client (``module``, tools/web/mocodec-stream.js) in headless
    chromium through ``harness/stream.html`` for each job (``{url, clip, tier, live_frames}``:
    a `mocodec serve` server on 127.0.0.1); returns the page's results, poses decoded as arrays
    ``rotations (T, J, 4)``, ``translations (T, J, 3)``, ``points (T, J + E, 3)``."""
    env = {**os.environ, "MOCODEC_CHROMIUM": CHROMIUM, "MOCODEC_TIMEOUT_MS": str(int(timeout_s * 1000))}
    with tempfile.TemporaryDirectory(prefix="mocodec-stream-") as folder:
        (Path(folder) / module.name).symlink_to(Path(module).resolve())
        with serve(Path(folder)) as base:
            run = subprocess.run(["node", str(WEB / "stream.js"), base, json.dumps(jobs)], cwd=WEB, env=env,
                                 capture_output=True, text=True, timeout=timeout_s + 60)
    if run.returncode != 0:
        raise RuntimeError(f"the browser harness failed: {run.stderr.strip()[-2000:]}")
    out = []
    for line in run.stdout.splitlines():
        r = json.loads(line)
        if r.get("ok"):
            T, J, E = r["frames"], r["joints"], r["end_sites"]
            for key, shape in (("rotations", (T, J, 4)), ("translations", (T, J, 3)), ("points", (T, J + E, 3))):
                r[key] = np.frombuffer(base64.b64decode(r[key]), dtype="<f8").reshape(shape)
        out.append(r)
    return out


def validate(files) -> list[dict]:
    """The Khronos glTF-Validator's counts per file: errors, warnings, infos, hints, messages."""
    run = subprocess.run(["node", str(WEB / "validate.js"), *map(str, files)], cwd=WEB, capture_output=True,
                         text=True, timeout=60 + 10 * len(files))
    if run.returncode != 0:
        raise RuntimeError(f"the validator failed: {run.stderr.strip()[-2000:]}")
    return [json.loads(line) for line in run.stdout.splitlines()]
