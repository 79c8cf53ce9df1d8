"""Exported glTF in a real engine, in a real browser: three.js (GLTFLoader + AnimationMixer) in
headless Chromium samples the world transform of every bone and end site at every source frame
time, and the Khronos glTF-Validator reads every file.

Needs node, the npm packages of tests/web (`npm ci` there) and chromium; `.ci/run` installs them.
Without them these tests skip and say what is missing, except under CI=true, where they fail.

The margin: three.js keeps key times and values in float32 (as the file stores them) and computes
interpolation and transforms in float64; `codec.engine` emulates exactly that, so three.js's
motion differs from the emulation's by float64 rounding only (measured: under 2e-15 m). The test
asserts that difference below 1e-12 m and three.js's error within the bound plus 1e-9 mm."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA
from mocodec.codec.engine import engine_error, evaluate_tracks, raw_keys
from mocodec.formats.gltf import export_clip, write_gltf
from mocodec.formats.load import load_clip

sys.path.insert(0, str(Path(__file__).resolve().parent / "web"))
import threejs  # noqa: E402

MARGIN_MM = 1e-9
EMULATION_M = 1e-12

# a Bandai BVH (cm, 30 Hz, 6 channels on every joint), an HDM05 AMC (ASF axes, 120 Hz), a CMU BVH
# (mixed rotation orders, 120 Hz); the long ones cut to their first 360 frames to keep the run short
CLIPS = [
    ("bandai", DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh", None),
    ("hdm05", DATA / "hdm05" / "amc" / "HDM_bd_depositFloorR_001_120.amc", 360),
    ("cmu", DATA / "cmu_bvh" / "131_01.bvh", 360),
]
BOUNDS = (0.1, 1.0, 10.0)
INTERPOLATIONS = ("linear", "cubicspline")
try:
    import meshopt  # noqa: F401  (the optional extra; in the test extra, so CI has it)
    MESHOPT = True
except ImportError:
    MESHOPT = False
needs_meshopt = pytest.mark.skipif(not MESHOPT, reason="the meshopt package is not installed (pip install 'mocodec[meshopt]')")


@pytest.fixture(scope="module")
def web():
    threejs.require()
    if not CLIPS[0][1].exists():
        pytest.skip(f"no dev clips at {DATA}")
    return threejs


@pytest.fixture(scope="module")
def played(web, tmp_path_factory):
    """Every clip x bound x interpolation exported, plus each clip's plain per-frame export, all
    played in one browser session: {(name, bound, interpolation): (clip, keys, Sampled)}."""
    folder = tmp_path_factory.mktemp("gltf")
    jobs = []
    for name, path, frames in CLIPS:
        clip = load_clip(path)
        clip = clip if frames is None else clip.frames(0, frames)
        for bound in BOUNDS:
            for interp in INTERPOLATIONS:
                out = folder / f"{name}-{bound:g}mm-{interp}.glb"
                jobs.append(((name, bound, interp), clip, export_clip(clip, out, bound, interp).keys, out))
        if MESHOPT:
            for bound, interp in [(b, "linear") for b in BOUNDS] + [(1.0, "cubicspline")]:
                out = folder / f"{name}-{bound:g}mm-{interp}-meshopt.glb"
                jobs.append(((name, bound, interp + "+meshopt"), clip,
                             export_clip(clip, out, bound, interp, meshopt=True).keys, out))
        raw = raw_keys(clip)
        out = folder / f"{name}-raw.glb"
        write_gltf(out, raw, clip.name, clip.skeleton.offsets * clip.unit.metres)
        jobs.append(((name, None, "raw"), clip, raw, out))
    sampled = web.sample([j[3] for j in jobs])
    return {key: (clip, keys, s) for (key, clip, keys, _), s in zip(jobs, sampled)}, [j[3] for j in jobs]


def _three_js_error(clip, keys, s):
    J = len(keys.names)
    m, p = s.of(range(J + len(keys.end_site_parents)))  # joints, then end-site nodes
    return engine_error(clip, None, None, world=(m[:, :J], p)), m, p


@pytest.mark.parametrize("interp", INTERPOLATIONS)
@pytest.mark.parametrize("bound", BOUNDS)
@pytest.mark.parametrize("name", [c[0] for c in CLIPS])
def test_three_js_plays_within_the_bound(played, name, bound, interp):
    clip, keys, s = played[0][(name, bound, interp)]
    assert s.console_errors == []
    assert s.matrices.shape[0] == clip.frame_count
    err, m, p = _three_js_error(clip, keys, s)
    assert err.max() <= bound + MARGIN_MM, f"{name} at {bound} mm {interp}: three.js reached {err.max():.6f} mm"
    # three.js computed what the exporter's emulation computed, to float64 rounding
    J = len(keys.names)
    from mocodec.codec.engine import _compose_world

    rot, tr = evaluate_tracks(keys)
    wm, wp = _compose_world(clip.skeleton.parents, clip.skeleton.levels, rot, tr, np.float64)
    assert np.abs(wm - m[:, :J]).max() < EMULATION_M
    assert np.abs(wp - p[:, :J]).max() < EMULATION_M
    assert err.max() == pytest.approx(keys.reached_mm, abs=1e-9)


MESHOPT_CASES = [(b, "linear") for b in BOUNDS] + [(1.0, "cubicspline")]


@needs_meshopt
@pytest.mark.parametrize("bound,interp", MESHOPT_CASES)
@pytest.mark.parametrize("name", [c[0] for c in CLIPS])
def test_three_js_plays_meshopt_files_within_the_bound(played, name, bound, interp):
    test_three_js_plays_within_the_bound(played, name, bound, interp + "+meshopt")


def _node_name(name: str) -> str:
    """The node name three.js's GLTFLoader gives (PropertyBinding.sanitizeNodeName)."""
    return re.sub(r"[\[\].:/]", "", re.sub(r"\s", "_", name))


@pytest.mark.parametrize("interp", [i + "+meshopt" for i in INTERPOLATIONS] + list(INTERPOLATIONS))
@pytest.mark.parametrize("name", [c[0] for c in CLIPS])
def test_three_js_reads_exactly_the_checked_keys(played, name, interp):
    """The keyframes three.js holds after loading (meshopt's decoder run, filters undone, shorts
    dequantized) are the exporter's, bit for bit: the values the bound was checked on."""
    if "meshopt" in interp and not MESHOPT:
        pytest.skip("the meshopt package is not installed")
    clip, keys, s = played[0][(name, 1.0, interp)]
    assert len(s.tracks) == len(keys.tracks)
    for t in keys.tracks:
        prop = "quaternion" if t.path == "rotation" else "position"
        times, values = s.tracks[f"{_node_name(keys.names[t.joint])}.{prop}"]
        assert np.array_equal(times, t.times)
        want = t.values if t.interpolation == "LINEAR" else np.stack([t.in_tangents, t.values, t.out_tangents], axis=1)
        assert np.array_equal(values, want.astype(np.float32).reshape(-1)), f"{keys.names[t.joint]} {t.path}"


@pytest.mark.parametrize("name", [c[0] for c in CLIPS])
def test_three_js_plays_the_plain_export_exactly(played, name):
    clip, keys, s = played[0][(name, None, "raw")]
    err, _, _ = _three_js_error(clip, keys, s)
    assert err.max() < 0.01  # float32 storage only (CMU: 0.0014 mm)
    assert err.max() == pytest.approx(keys.reached_mm, abs=1e-9)


def test_validator_finds_no_errors_or_warnings(played, web, tmp_path):
    files = list(played[1])
    # the .gltf form and the other dev-clip families (CMU ASF/AMC, Xia's retargeted BVH)
    for path, bound in ((DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh", 1.0),
                        (DATA / "cmu_asfamc" / "usc_csci520_starter" / "09_06-run.amc", 1.0),
                        (DATA / "xia_style" / "angry_13_000.bvh", 10.0)):
        out = tmp_path / (path.stem + ".gltf")
        export_clip(load_clip(path), out, bound, "auto")
        files.append(out)
    # meshopt files once more with their views decoded: the validator cannot look inside them
    for f in list(files):
        if "meshopt" in f.name:
            files.append(web.decompressed(f, tmp_path / f"{f.stem}-decoded.glb"))
    reports = web.validate(files)
    assert len(reports) == len(files)
    for r in reports:
        assert r["errors"] == 0 and r["warnings"] == 0, f"{r['file']}: {r['messages']}"
