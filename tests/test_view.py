"""`mocodec view`: what the server sends (checked against the codec's and the engine's own
measurements and an independent forward kinematics), how it serves it, the command's errors and
Ctrl-C, and the page itself in headless Chromium (it plays, the frames advance, the console
stays clean, nothing is fetched from elsewhere) and takes a screenshot: to the path in
MOCODEC_SCREENSHOT when set (docs/engines.md's picture is made so), else a temporary file.

The browser test needs node, the npm packages of tests/web (`npm ci` there) and chromium; without
them it skips and says what is missing, except under CI=true, where it fails."""

from __future__ import annotations

import base64
import contextlib
import http.client
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA, REPO, default_sigint
from mocodec.codec.decoder import ClipDecoder
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.engine import engine_keys
from mocodec.codec.keyframes import insertion_order
from mocodec.codec.metrics import shell_errors, world_points
from mocodec.formats.atomic import source_record
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip
from mocodec.tools.cli import build_parser, example_path, main
from mocodec.tools.codec_cmd import parse_length_mm
from mocodec.tools.view_cmd import WEB, make_server
from mocodec.tools.view_scene import build_scene

sys.path.insert(0, str(Path(__file__).resolve().parent / "web"))
import threejs  # noqa: E402  (the browser harness: what is missing, where chromium is)

EXAMPLE = example_path()  # CMU 09_06, a run: 141 frames at 120 Hz, shipped with mocodec


def scene_for(*argv, say=lambda s: None):
    args = build_parser().parse_args(["view", *map(str, argv)])
    bound = None if args.max_error is None else parse_length_mm(args.max_error)
    return build_scene(args, args.files, bound, strip=args.strip, compare=args.compare,
                       interpolation=args.interpolation.upper(), say=say)


@contextlib.contextmanager
def serving(scene):
    server = make_server(scene, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def get(server, path, host=None, method="GET"):
    port = server.server_address[1]
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    conn.request(method, path, headers={"Host": host or f"127.0.0.1:{port}"})
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, r.getheader("Content-Type"), body


def points(data) -> np.ndarray:
    raw = np.frombuffer(base64.b64decode(data["points"]), dtype="<f4")
    return raw.reshape(data["frame_count"], data["point_count"], 3)


@pytest.fixture(scope="module")
def example():
    """The bundled example at 1 mm, served: (server, scene JSON, {kind: figure JSON}, clip)."""
    scene = scene_for(EXAMPLE, "--max-error", "1mm")
    with serving(scene) as server:
        status, ctype, body = get(server, "/api/scene.json")
        assert status == 200 and ctype == "application/json"
        sj = json.loads(body)
        figures = {}
        for f in sj["groups"][0]["figures"]:
            status, _, body = get(server, f"/api/figure/{f['id']}.json")
            assert status == 200
            figures[f["kind"]] = json.loads(body)
        yield server, sj, figures, load_clip(EXAMPLE)


def test_the_scene_holds_source_decoded_and_engine(example):
    _, sj, figures, clip = example
    (g,) = sj["groups"]
    assert [f["kind"] for f in g["figures"]] == ["source", "decoded", "engine"]
    assert g["frame_count"] == clip.frame_count == 141 and g["fps"] == 120.0 and g["bound_mm"] == 1.0
    V = clip.joint_count + clip.skeleton.end_site_parents.size
    assert len(g["names"]) == len(g["parents"]) == V
    assert all(-1 <= p < i for i, p in enumerate(g["parents"]))
    assert g["figures"][2]["ready"] is False  # the engine's keys are made on first request


def test_points_are_the_clips_world_positions_in_metres(example):
    _, _, figures, clip = example
    want = world_points(clip.skeleton, clip.rotations, clip.translations) * clip.unit.metres
    got = points(figures["source"])
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 1e-5  # float32 of metres: 1e-5 m is 0.01 mm
    assert figures["source"]["errors"] is None


def test_decoded_errors_are_the_encoders_and_within_the_bound(example):
    _, sj, figures, clip = example
    d = figures["decoded"]
    enc = encode(clip, EncoderSettings(max_error_mm=1.0))
    dec = ClipDecoder(enc.frames[0])
    back = dec.decode(enc.frames[1:])
    m = clip.unit.metres
    shell = shell_errors(clip.skeleton, clip.rotations, clip.translations * m, back.rotations,
                         back.translations * m, 0.030) * 1000.0
    assert np.allclose(d["errors"]["shell_mm"], shell.max(axis=1), atol=1e-5)
    assert d["errors"]["shell_at"] == shell.argmax(axis=1).tolist()
    assert max(d["errors"]["shell_mm"]) <= 1.0 + 1e-6
    # the encoder's stored worst error covers the shell and every joint's and end site's position
    assert max(d["max_shell_mm"], d["max_position_mm"]) == pytest.approx(enc.meta["max_error_mm"], abs=1e-6)
    pos = np.linalg.norm(world_points(clip.skeleton, back.rotations, back.translations)
                         - world_points(clip.skeleton, clip.rotations, clip.translations), axis=-1) * clip.unit.mm
    assert np.allclose(d["errors"]["position_mm"], pos.max(axis=1), atol=1e-5)
    # the keys are the chunks' keyframes: as many as the encoder chose, first and last frame
    assert len(d["keys"]) == enc.meta["keyframe_count"]
    assert d["keys"][0] == 0 and d["keys"][-1] == clip.frame_count - 1 and np.all(np.diff(d["keys"]) > 0)
    assert np.abs(points(d) - world_points(clip.skeleton, back.rotations, back.translations) * m).max() < 1e-5


def test_engine_errors_are_what_the_engine_check_reached(example):
    _, sj, figures, clip = example
    e = figures["engine"]
    keys = engine_keys(clip, 1.0, "LINEAR")
    worst = max(e["max_shell_mm"], e["max_position_mm"])
    assert worst <= 1.0 + 1e-6
    # the viewer's forward kinematics treats the keys' quaternions as unit ones; the engine's
    # emulation composes matrices from them as three.js does (shorts are not exactly unit): the two
    # differ by float rounding of that (measured 3.4e-6 mm here)
    assert worst == pytest.approx(keys.reached_mm, abs=1e-5)
    assert e["track_count"] == len(keys.tracks) and e["interpolation"] == "LINEAR"
    assert sum(e["key_counts"]) == keys.key_count


def test_the_strip_is_the_selectors_first_picks(example):
    _, sj, _, clip = example
    strip = sj["groups"][0]["strip"]
    assert len(strip) == 8 and strip == sorted(strip)
    assert strip == sorted(insertion_order(clip, 8, "lri-greedy").tolist())
    assert strip[0] == 0 and strip[-1] == clip.frame_count - 1


def test_the_server_serves_the_page_and_nothing_else(example):
    server = example[0]
    status, ctype, page = get(server, "/")
    assert status == 200 and ctype.startswith("text/html")
    # every file the page and its modules name is served, as JavaScript or CSS
    names = set(re.findall(r'(?:src|href)="([\w.]+\.(?:js|css))"', page.decode()))
    for js in WEB.glob("*.js"):
        names |= set(re.findall(r'from "\./([\w.]+\.js)"', js.read_text()))
    assert {"viewer.js", "viewer.css", "sources.js", "stage.js", "charts.js"} <= names
    for name in names:
        status, ctype, _ = get(server, "/" + name)
        assert status == 200 and ctype.split(";")[0] in ("text/javascript", "text/css"), name
    assert get(server, "/viewer.js", method="HEAD")[0] == 200
    for path in ("/../pyproject.toml", "/%2e%2e/cli.py", "/view_cmd.py", "/api/figure/99.json", "/api/figure/-1.json",
                 "/web/viewer.js", "/api/scene"):
        assert get(server, path)[0] == 404, path
    # on loopback, a request naming another host (a rebinding page) is refused
    assert get(server, "/api/scene.json", host="attacker.example:80")[0] == 403
    assert get(server, "/api/scene.json", host=f"localhost:{server.server_address[1]}")[0] == 200


def test_the_page_needs_nothing_from_the_internet():
    for f in WEB.iterdir():
        text = f.read_text()
        assert not re.search(r"https?:|//[a-z0-9.-]+\.[a-z]{2,}/|import\s*\(", text), f.name
        assert not re.search(r'from\s+"(?!\./)', text), f.name  # modules only from beside it
    pyproject = (REPO / "pyproject.toml").read_text()
    assert re.search(r'"mocodec\.tools" = \[[^\]]*"web/\*"', pyproject)  # shipped inside the package


def test_a_mch5_file_is_shown_with_its_source_beside_it(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for f in EXAMPLE.parent.glob("09*"):
        shutil.copy(f, folder / f.name)
    clip = load_clip(folder / EXAMPLE.name)
    src = source_record(folder / EXAMPLE.name)  # name, size and SHA-256, as encode records them
    write_archive(folder / "run.mch5", [encode(clip, EncoderSettings(max_error_mm=5.0), source=src)])
    scene = scene_for(folder / "run.mch5")
    (g,) = scene.groups
    assert [f.kind for f in g.figures] == ["source", "decoded", "engine"] and g.notes == []
    assert g.bound_mm == 5.0  # the file's own bound
    d = scene.figure_data(1)
    assert d["max_shell_mm"] <= 5.0 + 1e-6
    with Archive(folder / "run.mch5") as a:
        assert d["keys"] == a.keyframes(a.names[0]).tolist()
    # its source given as well: one group, one source figure, the source encoded here beside the file's
    scene = scene_for(folder / "run.mch5", folder / EXAMPLE.name)
    (g,) = scene.groups
    assert [f.kind for f in g.figures] == ["source", "decoded", "decoded", "engine"]


def test_a_mch5_file_without_its_source_is_shown_alone_and_says_why(tmp_path):
    clip = load_clip(EXAMPLE)
    for name, src in (("none.mch5", None), ("away.mch5", {"file": "missing.amc"}),
                      ("escape.mch5", {"file": "../" + EXAMPLE.name}), ("abs.mch5", {"file": str(EXAMPLE)}),
                      ("other.mch5", {"file": EXAMPLE.name, "bytes": 12}),
                      ("hash.mch5", {"file": EXAMPLE.name, "bytes": EXAMPLE.stat().st_size, "sha256": "0" * 64})):
        write_archive(tmp_path / name, [encode(clip.frames(0, 40), EncoderSettings(max_error_mm=10.0), source=src)])
    shutil.copy(EXAMPLE, tmp_path / EXAMPLE.name)  # beside them, but not the clip they were made from
    shutil.copy(EXAMPLE.parent / "09-run.asf", tmp_path / "09-run.asf")
    for name, why in (("none.mch5", "does not name its source"), ("away.mch5", "is not beside it"),
                      ("escape.mch5", "not a plain file name"), ("abs.mch5", "not a plain file name"),
                      ("other.mch5", "not the file it was encoded from"), ("hash.mch5", "not the file it was encoded from")):
        (g,) = scene_for(tmp_path / name).groups
        assert [f.kind for f in g.figures] == ["decoded", "engine"], name
        assert len(g.notes) == 1 and why in g.notes[0] and g.notes[0].isprintable(), g.notes
    # beside it and the same bytes, but 141 frames against the 40 encoded: not its source either
    write_archive(tmp_path / "cut.mch5", [encode(clip.frames(0, 40), EncoderSettings(max_error_mm=10.0),
                                                 source={"file": EXAMPLE.name, "bytes": EXAMPLE.stat().st_size})])
    (g,) = scene_for(tmp_path / "cut.mch5").groups
    assert [f.kind for f in g.figures] == ["decoded", "engine"] and "does not match: it has 141 frames, the clip 40" in g.notes[0]


def test_a_collection_is_shown_like_a_file(tmp_path):
    for f in EXAMPLE.parent.glob("09*"):
        shutil.copy(f, tmp_path / f.name)
    coll = tmp_path / "coll"
    assert main(["encode", str(tmp_path / EXAMPLE.name), "--into", str(coll), "--max-error", "10mm"]) == 0
    scene = scene_for(coll, "--strip", "0")
    (g,) = scene.groups
    assert [f.kind for f in g.figures] == ["source", "decoded", "engine"] and g.notes == [] and g.bound_mm == 10.0
    with Archive(coll) as a:
        assert scene.figure_data(1)["keys"] == a.keyframes(a.names[0]).tolist()
        assert len(a.keyframes(a.names[0])) == a.decoder(a.names[0]).meta["keyframe_count"]


def test_archive_and_decoder_keyframes_agree(data_dir, tmp_path):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")
    enc = encode(clip, EncoderSettings(max_error_mm=10.0, chunk_frames=64))
    keys = ClipDecoder(enc.frames[0]).keyframes(enc.frames[1:])
    assert keys.size == enc.meta["keyframe_count"] < clip.frame_count
    assert keys[0] == 0 and keys[-1] == clip.frame_count - 1 and np.all(np.diff(keys) > 0)
    write_archive(tmp_path / "k.mch5", [enc])
    with Archive(tmp_path / "k.mch5") as a:
        assert np.array_equal(a.keyframes(a.names[0]), keys)


# -- the command -------------------------------------------------------------------------------------

def test_help_gives_every_option_and_default(capsys):
    with pytest.raises(SystemExit):
        main(["view", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for opt, default in (("--max-error", "0.1mm"), ("--host", "127.0.0.1"), ("--port", "0"), ("--no-open", "open it"),
                         ("--clip", "the only one"), ("--compare", "decode"), ("--strip", "8"),
                         ("--interpolation", "linear")):
        assert re.search(re.escape(opt) + r"[^-]*?\(default: " + re.escape(default), out), opt


@pytest.mark.parametrize("argv, message", [
    (["nothing.bvh"], "nothing.bvh: no such file"),
    (["{bad}"], "line"),
    (["{c3d}"], "C3D holds marker points"),
    ([str(EXAMPLE), "--clip", "x"], "--clip applies to .mch5 files only"),
    ([str(EXAMPLE), "--max-error", "-1"], "must be positive"),
    ([str(EXAMPLE), "--strip", "-2"], "--strip must be 0 or more"),
    ([str(EXAMPLE), "--port", "70000"], "--port must be 0 to 65535"),
])
def test_bad_input_is_one_line_before_anything_is_served(argv, message, tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    c3d = tmp_path / "m.c3d"
    c3d.write_bytes(b"\x02\x50" + bytes(510))
    argv = [a.replace("{bad}", str(bad)).replace("{c3d}", str(c3d)) for a in argv]
    assert main(["view", "--no-open", *argv]) == 1
    out, err = capsys.readouterr()
    assert "serving" not in out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mocodec view: error:") and message in lines[0], err


def test_a_port_in_use_is_a_clear_error_before_anything_is_encoded(capsys):
    scene = scene_for(EXAMPLE, "--strip", "0")
    with serving(scene) as server:
        port = server.server_address[1]
        assert main(["view", "--no-open", "--port", str(port), str(EXAMPLE), "--strip", "0"]) == 1
    out, err = capsys.readouterr()
    assert f"cannot serve on 127.0.0.1:{port}" in err and "choose another --port" in err
    assert "encoded" not in out  # the port is taken first: a busy one costs no encoding
    assert main(["view", "--no-open", "--host", "192.0.2.1", str(EXAMPLE)]) == 1  # TEST-NET-1: not this machine's
    assert "--host must be an address of this machine" in capsys.readouterr().err


@contextlib.contextmanager
def viewer_process(*argv, browser=None):
    """`mocodec view --no-open --port 0 ...` in a child process: yields (process, page URL). With
    ``browser`` (a BROWSER command for Python's webbrowser), without --no-open."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    opening = []
    if browser is None:
        opening = ["--no-open"]
    else:
        env["BROWSER"] = browser
    proc = subprocess.Popen([sys.executable, "-m", "mocodec.tools.cli", "view", *opening, "--port", "0", *map(str, argv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=default_sigint)
    try:
        url, seen = None, []
        for line in proc.stdout:
            seen.append(line)
            m = re.search(r"serving (http://127\.0\.0\.1:\d+/)", line)
            if m:
                url = m.group(1)
                break
        assert url, f"no address printed: {''.join(seen)} {proc.stderr.read() if proc.poll() is not None else ''}"
        yield proc, url
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_ctrl_c_stops_the_server_cleanly():
    with viewer_process(EXAMPLE, "--strip", "2") as (proc, url):
        port = int(url.rsplit(":", 1)[1].strip("/"))
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        conn.request("GET", "/api/scene.json")
        assert conn.getresponse().status == 200
        conn.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0
    assert "mocodec view: stopped" in out and err == ""


def test_the_page_opens_in_the_users_browser(tmp_path):
    """Without --no-open the address goes to the user's browser (Python's webbrowser, which a
    BROWSER command overrides: here one that writes down what it was given)."""
    seen = tmp_path / "opened.txt"
    script = tmp_path / "browser.py"
    script.write_text(f"import sys\nopen({str(seen)!r}, 'w').write(sys.argv[1])\n")
    with viewer_process(EXAMPLE, "--strip", "0", browser=f"{sys.executable} {script} %s") as (proc, url):
        deadline = time.monotonic() + 30
        while not (seen.exists() and seen.read_text()) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert seen.exists() and seen.read_text() == url


# -- the page, in a real browser ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def browser():
    threejs.require()
    return threejs


def test_the_page_plays_in_chromium_and_saves_the_screenshot(browser, tmp_path):
    """The bundled example at 10 mm (keys on part of the frames): play with the page's button,
    watch the clock, switch to both comparisons, click a pose of the strip, take the picture."""
    shot = tmp_path / "viewer.png"
    with viewer_process(EXAMPLE, "--max-error", "10mm") as (proc, url):
        run = subprocess.run(["node", str(browser.WEB / "view.js"), url, str(shot), "1280", "860"], cwd=browser.WEB,
                             env={**os.environ, "MOCODEC_CHROMIUM": browser.CHROMIUM},
                             capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr[-2000:]
    seen = json.loads(run.stdout)
    assert seen["problems"] == []  # no console error or warning, no failed request, nothing fetched elsewhere
    samples = seen["samples"]
    assert all(s["playing"] and s["ready"] and s["errors"] == [] for s in samples)
    # the clock runs and frames are drawn: the frame shown changes, the page redraws
    assert len({s["frame"] for s in samples}) >= 3
    assert samples[-1]["framesDrawn"] > samples[0]["framesDrawn"]
    assert all(0 <= s["frame"] < 141 for s in samples)
    # orbit and zoom move the camera; a click on the chart seeks there; the speed is the one chosen
    before, orbited = seen["before"]["camera"], seen["orbited"]["camera"]
    assert orbited["yaw"] != before["yaw"] and orbited["pitch"] != before["pitch"] and orbited["distance"] > before["distance"]
    assert seen["scrubbed"]["time"] == pytest.approx(0.25 * seen["axis"]["duration"], abs=2 / 120)
    assert seen["slowed"]["speed"] == 0.5
    assert seen["compared"]["compare"] == "both" and sorted(seen["compared"]["loaded"]) == [0, 1, 2]
    # the strip's 4th pose seeks to its keyframe, paused
    assert seen["clicked"]["frame"] == seen["cell"]["frame"] and not seen["clicked"]["playing"]
    # the watch on requests catches one for elsewhere (the script makes it on purpose, at the end)
    # (and blocked: it fails to resolve)
    assert "left the server: http://mocodec-probe.invalid/x" in seen["probe"]
    assert "request failed: http://mocodec-probe.invalid/x" in seen["probe"]
    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and int.from_bytes(png[16:20], "big") == 1280
    if os.environ.get("MOCODEC_SCREENSHOT"):
        shutil.copy(shot, os.environ["MOCODEC_SCREENSHOT"])
