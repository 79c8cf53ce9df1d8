"""glTF export without a browser: engine keys hold the bound, the emulation is the engine's
arithmetic, the file holds exactly the keys, and `mocodec export` behaves.

The browser half (three.js and the Khronos validator) is tests/test_gltf_browser.py."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from conftest import DATA
from mocodec.codec import meshopt_filters, quat
from mocodec.codec.clip import Clip
from mocodec.codec.engine import (CUBICSPLINE, LINEAR, SHORT_SCALE, _hermite, _slerp_flat, engine_error, engine_keys,
                                  evaluate_tracks, raw_keys, unit_shorts)
from mocodec.codec.errors import InvalidParameterError
from mocodec.codec.skeleton import Skeleton
from mocodec.codec.units import UNITS
from mocodec.formats.gltf import export_clip, read_gltf
from mocodec.formats.load import load_clip
from mocodec.tools.cli import main

BANDAI = DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
HDM05 = DATA / "hdm05" / "amc" / "HDM_bd_depositFloorR_001_120.amc"
CMU_BVH = DATA / "cmu_bvh" / "131_01.bvh"

needs_data = pytest.mark.skipif(not BANDAI.exists(), reason=f"no dev clips at {DATA}")


def _clip(path, frames=None):
    c = load_clip(path)
    return c if frames is None else c.frames(0, frames)


# -- the engine's arithmetic --------------------------------------------------------------------

def test_slerp_flat_is_slerp_for_unit_quaternions():
    rng = np.random.default_rng(1)
    a, b = Rotation.random(200, random_state=rng), Rotation.random(200, random_state=rng)
    t = rng.random(200)
    got = _slerp_flat(a.as_quat(), b.as_quat(), t, np.float64)
    want = np.array([Slerp([0, 1], Rotation.concatenate([a[i], b[i]]))(t[i]).as_quat() for i in range(200)])
    assert np.abs(np.abs(np.einsum("ij,ij->i", got, want)) - 1).max() < 1e-12


def test_hermite_reproduces_a_cubic():
    # p(u) = 1 + 2u - 3u^2 + 4u^3 on an interval of 0.5 s: tangents are dp/dt = p'(u) / 0.5
    u = np.linspace(0, 1, 11)
    p = lambda x: 1 + 2 * x - 3 * x**2 + 4 * x**3  # noqa: E731
    dp = lambda x: 2 - 6 * x + 12 * x**2  # noqa: E731
    td = 0.5
    c0, c1 = dp(0) / td * td, dp(1) / td * td
    got = _hermite(np.full((11, 1), p(0)), np.full((11, 1), c0), np.full((11, 1), p(1)), np.full((11, 1), c1), u, np.float64)
    assert np.allclose(got[:, 0], p(u), atol=1e-12)


def test_unit_shorts_are_unit_enough_for_the_validator():
    q = Rotation.random(5000, random_state=3).as_quat()
    c = unit_shorts(q)
    v = c.astype(np.float64) * SHORT_SCALE
    assert c.min() >= -32767
    assert np.abs(np.linalg.norm(v, axis=1) - 1).max() < 2e-5
    assert np.abs(v - q).max() <= 1.0 * SHORT_SCALE + 1e-12


# -- meshopt's filters, as the spec defines them -----------------------------------------------------

try:
    import meshopt
except ImportError:
    meshopt = None
needs_meshopt = pytest.mark.skipif(meshopt is None, reason="the meshopt package is not installed")


def _quats(n=4000, seed=5):
    rng = np.random.default_rng(seed)
    near = Rotation.from_rotvec(rng.normal(scale=0.01, size=(n // 2, 3))).as_quat()  # near the identity
    return np.concatenate([Rotation.random(n - n // 2, random_state=seed).as_quat(), near])


def _scalar_quat_decode(enc):
    """meshoptimizer's scalar quaternion decoder, its float32 operations in its order, rounding halves away
    from zero (written from its source, to show that our encodings decode alike there)."""
    f = np.float32
    e = enc.astype(np.int32)
    s = (e[:, 3] | 3).astype(f)
    x, y, z = (e[:, k].astype(f) for k in range(3))
    ws = s * s
    ww = ((ws * f(2) - x * x) - y * y) - z * z
    w = np.sqrt(np.maximum(ww, f(0)))
    ss = f(32767.0 / np.sqrt(2.0)) / s
    out = [np.trunc(v * ss + np.where(v >= 0, f(0.5), f(-0.5))) for v in (x, y, z)] + [np.trunc(w * ss + f(0.5))]
    qc = e[:, 3] & 3
    res = np.empty((len(e), 4), dtype=np.int16)
    rows = np.arange(len(e))
    for k, v in zip((1, 2, 3, 0), out):
        res[rows, (qc + k) & 3] = v
    return res


def _simd_quat_decode(enc):
    """Its SIMD decoders' order (w from s*(s+s) minus x*x + (y*y + z*z)), rounding halves to even."""
    f = np.float32
    e = enc.astype(np.int32)
    s = (e[:, 3] | 3).astype(f)
    x, y, z = (e[:, k].astype(f) for k in range(3))
    ww = s * (s + s) - (x * x + (y * y + z * z))
    w = np.sqrt(np.maximum(ww, f(0)))
    ss = f(32767.0 / np.sqrt(2.0)) / s
    out = [np.rint(v * ss) for v in (x, y, z, w)]
    qc = e[:, 3] & 3
    res = np.empty((len(e), 4), dtype=np.int16)
    rows = np.arange(len(e))
    for k, v in zip((1, 2, 3, 0), out):
        res[rows, (qc + k) & 3] = v
    return res


@pytest.mark.parametrize("bits", [4, 8, 12, 14, 16])
def test_quaternion_filter_decodes_alike_in_every_float32_decoder(bits):
    q = _quats()
    enc, robust = meshopt_filters.quat_encode(q, bits)
    # a few within 0.01 of the identity have no tie-free encoding near them at 16 bits: a track
    # holding one does not store at that level
    assert robust.mean() > 0.99 and (bits < 16 or not robust.all())
    ours = meshopt_filters.quat_decode(enc)
    assert np.array_equal(ours[robust], _scalar_quat_decode(enc)[robust])
    assert np.array_equal(ours[robust], _simd_quat_decode(enc)[robust])
    # and near the rounded encoding: within a step on each component but for a few near the
    # identity moved further along one axis (16 steps at most)
    step = np.sqrt(0.5) / (2 ** (bits - 1) - 1) * 2 + 2 / 32767  # an angle, per step of a component
    err = (Rotation.from_quat(ours.astype(np.float64)).inv() * Rotation.from_quat(q)).magnitude()
    assert np.mean(err < 2 * step) > 0.99 and err.max() < 17 * step


def _turn(shorts, q):
    """Angle (radians) between decoded shorts and unit quaternions ``q``."""
    d = shorts.astype(np.float64)
    d /= np.linalg.norm(d, axis=1)[:, None]
    return 2 * np.arccos(np.minimum(np.abs(np.einsum("nk,nk->n", d, q)), 1.0))


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_quaternion_filter_picks_the_closest_decoding_of_the_rounding_and_its_neighbours(bits):
    q = _quats()
    enc, robust = meshopt_filters.quat_encode(q, bits)
    got = _turn(meshopt_filters.quat_decode(enc), q)
    # the rounded encoding, written from the filter's definition (largest component left out, the
    # others scaled by sqrt(2) and the K-bit 1.0, its index in the low bits of the fourth)
    n = np.arange(len(q))
    qc = np.argmax(np.abs(q), axis=1)
    sign = np.where(q[n, qc] < 0, -1.0, 1.0)
    one = 2 ** (bits - 1) - 1
    rounded = np.rint(np.stack([q[n, (qc + k) % 4] for k in (1, 2, 3)], axis=1) * sign[:, None] * np.sqrt(2) * one)
    tag = (one & ~3) | qc
    beaten = 0
    for move in [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]:
        cand = np.column_stack([np.clip(rounded + move, -one, one), tag]).astype(np.int16)
        raw, ww = meshopt_filters._quat_raw(cand)
        fine = meshopt_filters._robust(raw, ww) & robust
        turn = _turn(meshopt_filters.quat_decode(cand), q)
        assert (got[fine] <= turn[fine] + 1e-12).all()
        if move == (0, 0, 0):
            beaten = int((got[fine] < turn[fine] - 1e-12).sum())
    # the decoder's rounding to shorts makes a neighbour closer than the rounding itself, mostly at 16 bits
    assert beaten > (len(q) // 10 if bits == 16 else 0)


@needs_meshopt
@pytest.mark.parametrize("bits", [4, 9, 16])
def test_quaternion_filter_matches_meshoptimizer(bits):
    enc, _ = meshopt_filters.quat_encode(_quats(), bits)
    packed = meshopt.encode_gltf_buffer(enc, "ATTRIBUTES")
    assert np.array_equal(meshopt.decode_gltf_buffer(packed, len(enc), 8, "ATTRIBUTES", "QUATERNION").view(np.int16),
                          meshopt_filters.quat_decode(enc))


@needs_meshopt
def test_exponential_filter_and_attribute_size_match_meshoptimizer():
    rng = np.random.default_rng(2)
    v = np.cumsum(rng.normal(size=(777, 3)), axis=0)
    enc = meshopt_filters.exp_encode(v, np.array([-10, -14, 0]))
    packed = meshopt.encode_gltf_buffer(enc, "ATTRIBUTES")
    got = meshopt.decode_gltf_buffer(packed, len(enc), 12, "ATTRIBUTES", "EXPONENTIAL").view(np.float32)
    assert np.array_equal(got, meshopt_filters.exp_decode(enc))
    assert np.abs(got - v).max() <= 0.5  # 2^0 on the last component
    for rows in (enc, meshopt_filters.quat_encode(_quats(), 12)[0], rng.integers(0, 256, (33, 20), dtype=np.uint8),
                 np.zeros((1, 4), np.float32), rng.normal(size=(5000, 4)).astype(np.float32)):
        assert meshopt_filters.attribute_size(rows) == len(meshopt.encode_gltf_buffer(rows.reshape(len(rows), -1),
                                                                                      "ATTRIBUTES"))


# -- keys hold the bound --------------------------------------------------------------------------

@needs_data
@pytest.mark.parametrize("interpolation", [LINEAR, CUBICSPLINE])
@pytest.mark.parametrize("bound", [0.1, 1.0, 10.0])
def test_engine_keys_hold_the_bound(interpolation, bound):
    clip = _clip(BANDAI)
    keys = engine_keys(clip, bound, interpolation)
    assert keys.reached_mm <= bound and keys.reached_float32_mm <= bound
    rot, tr = evaluate_tracks(keys)
    err = engine_error(clip, rot, tr)
    assert err.max() == pytest.approx(keys.reached_mm, rel=1e-9)
    rot32, tr32 = evaluate_tracks(keys, float32=True)
    assert engine_error(clip, rot32, tr32).max() <= bound * (1 + 1e-6)
    # fewer keys than frames on every channel at a loose bound; each track's times are frames
    assert keys.key_count < len(keys.tracks) * clip.frame_count
    for t in keys.tracks:
        assert t.interpolation == interpolation
        assert np.all(np.diff(t.times) > 0)
        frames = t.times.astype(np.float64) * clip.fps
        assert np.allclose(frames, np.round(frames), atol=1e-3)
        assert t.times[0] == 0 and round(float(t.times[-1]) * clip.fps) == clip.frame_count - 1


@needs_data
@pytest.mark.parametrize("interpolation", [LINEAR, CUBICSPLINE])
@pytest.mark.parametrize("bound", [0.1, 1.0, 10.0])
def test_meshopt_keys_hold_the_bound_as_their_filters_decode(interpolation, bound):
    clip = _clip(HDM05, 240)
    keys = engine_keys(clip, bound, interpolation, meshopt=True)
    assert keys.reached_mm <= bound and keys.reached_float32_mm <= bound
    rot, tr = evaluate_tracks(keys)
    assert engine_error(clip, rot, tr).max() == pytest.approx(keys.reached_mm, rel=1e-9)
    filters = set()
    for t in keys.tracks:
        filters.add(t.filter)
        assert np.array_equal(meshopt_filters.exp_decode(t.times_encoded), t.times)
        if t.filter == "QUATERNION":
            assert np.array_equal((meshopt_filters.quat_decode(t.encoded) * SHORT_SCALE).astype(np.float32), t.values)
        elif t.filter == "EXPONENTIAL":
            got = meshopt_filters.exp_decode(t.encoded)
            if interpolation == CUBICSPLINE:
                assert np.array_equal(got, np.stack([t.in_tangents, t.values, t.out_tangents], axis=1))
            else:
                assert np.array_equal(got, t.values)
    assert "EXPONENTIAL" in filters and (interpolation == CUBICSPLINE or "QUATERNION" in filters)


@needs_data
def test_meshopt_key_times_sit_on_a_grid_of_16_steps_a_frame():
    clip = _clip(HDM05, 240)  # 120 Hz: 2^11 steps a second
    keys = engine_keys(clip, 1.0, LINEAR, meshopt=True)
    assert keys.reached_mm <= 1.0
    for t in keys.tracks:
        v = t.times_encoded.astype(np.int64)
        assert ((((v >> 24) ^ 0x80) - 0x80) == -11).all()
        frames = np.rint(t.times.astype(np.float64) * clip.fps)
        assert np.abs(t.times - frames / clip.fps).max() * clip.fps <= 0.5 * clip.fps / 2 ** 11 + 1e-9
        assert (np.diff(t.times) > 0).all()
    # off-frame keys cost no keys to speak of: the same bound on exact frame times
    exact = engine_keys(clip, 1.0, LINEAR, meshopt=True, time_exponent=24)
    assert keys.key_count <= 1.05 * exact.key_count


@needs_data
def test_meshopt_keys_on_sharp_turns_fall_back_to_finer_times():
    # CMU 131_01's right thumb turns so fast that keys up to 1/34 of a frame off cannot hold 1 mm
    clip = _clip(CMU_BVH, 200)
    with pytest.raises(InvalidParameterError):
        engine_keys(clip, 1.0, LINEAR, meshopt=True, time_exponent=11)
    keys = engine_keys(clip, 1.0, LINEAR, meshopt=True)
    assert keys.reached_mm <= 1.0 and keys.reached_float32_mm <= 1.0
    exponents = np.concatenate([((t.times_encoded.astype(np.int64) >> 24) ^ 0x80) - 0x80 for t in keys.tracks])
    assert (exponents < -11).any()
    rot, tr = evaluate_tracks(keys)
    assert engine_error(clip, rot, tr).max() == pytest.approx(keys.reached_mm, rel=1e-9)


@needs_data
def test_looser_bounds_take_fewer_bytes():
    clip = _clip(HDM05, 240)
    sizes = [engine_keys(clip, b, LINEAR).animation_bytes() for b in (0.1, 1.0, 10.0)]
    assert sizes[0] > sizes[1] > sizes[2]
    assert raw_keys(clip).animation_bytes() > sizes[0]


def _still_clip(frames=10):
    sk = Skeleton(names=("root", "a", "b"), parents=np.array([-1, 0, 1]),
                  offsets=np.array([[0, 0, 0], [0, 10, 0], [0, 10, 0]], dtype=float),
                  end_site_parents=np.array([2]), end_site_offsets=np.array([[0, 5, 0]], dtype=float))
    rot = np.broadcast_to(Rotation.from_euler("y", 30, degrees=True).as_quat(), (frames, 3, 4)).copy()
    tr = np.broadcast_to(sk.offsets, (frames, 3, 3)).copy()
    return Clip(sk, rot, tr, 1 / 30, UNITS["cm"], name="still")


def test_a_still_clip_keeps_its_length_with_one_two_key_track():
    keys = engine_keys(_still_clip(), 0.1, LINEAR)
    assert len(keys.tracks) == 1 and keys.tracks[0].key_count == 2
    assert keys.tracks[0].times[-1] == np.float32(9 / 30)
    assert keys.reached_mm <= 0.1


def test_a_moving_joint_gets_a_track_and_a_still_one_none():
    clip = _still_clip(40)
    rot = clip.rotations.copy()
    angle = np.linspace(0, 90, 40)
    rot[:, 2] = Rotation.from_euler("x", angle[:, None], degrees=True).as_quat()
    moving = clip.with_motion(rot, clip.translations)
    keys = engine_keys(moving, 0.1, LINEAR)
    assert [(t.joint, t.path) for t in keys.tracks] == [(2, "rotation")]
    # a constant-speed turn is one slerp: two keys suffice
    assert keys.tracks[0].key_count == 2
    assert keys.reached_mm <= 0.1


def test_one_frame_clip():
    keys = engine_keys(_still_clip(1), 1.0, CUBICSPLINE)
    assert keys.interpolation == LINEAR and keys.tracks[0].key_count == 1


@pytest.mark.parametrize("kwargs", [{"max_error_mm": 0}, {"max_error_mm": float("nan")}, {"interpolation": "STEP"},
                                    {"shell_mm": -1}])
def test_engine_keys_rejects_bad_parameters(kwargs):
    with pytest.raises(InvalidParameterError):
        engine_keys(_still_clip(), **kwargs)


# -- the file holds the keys: an independent reading of the written bytes ---------------------------

_COMPONENTS = {5126: np.float32, 5122: np.int16, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor(doc, data, index):
    a = doc["accessors"][index]
    v = doc["bufferViews"][a["bufferView"]]
    dtype = _COMPONENTS[a["componentType"]]
    n = a["count"] * _WIDTH[a["type"]]
    ext = v.get("extensions", {}).get("EXT_meshopt_compression")
    if ext is not None:  # meshoptimizer's own decoder undoes the codec and the filter
        src = data[ext.get("byteOffset", 0): ext.get("byteOffset", 0) + ext["byteLength"]]
        view = meshopt.decode_gltf_buffer(src, ext["count"], ext["byteStride"], ext["mode"], ext.get("filter", "NONE"))
        arr = np.frombuffer(view.tobytes(), dtype=dtype, count=n, offset=a.get("byteOffset", 0))
        arr = arr.reshape(a["count"], _WIDTH[a["type"]])
        if a.get("normalized"):
            return (arr.astype(np.float64) * (1.0 / 32767)).astype(np.float32)
        return arr
    arr = np.frombuffer(data, dtype=dtype, count=n, offset=v.get("byteOffset", 0) + a.get("byteOffset", 0))
    arr = arr.reshape(a["count"], _WIDTH[a["type"]])
    if a.get("normalized"):
        return (arr.astype(np.float64) * (1.0 / 32767)).astype(np.float32)  # as three.js reads them
    return arr


def _motion_from_file(path, clip):
    """Local motion at every source frame, from the file's nodes and animation alone, with slerp /
    lerp / Hermite written here from the glTF spec (not the exporter's code)."""
    doc, data = read_gltf(path)
    J = clip.joint_count
    nodes = doc["nodes"]
    T = clip.frame_count
    ts = np.arange(T) / clip.fps
    rot = np.array([n.get("rotation", [0, 0, 0, 1]) for n in nodes[:J]], dtype=float)[None].repeat(T, 0)
    tr = np.array([n.get("translation", [0, 0, 0]) for n in nodes[:J]], dtype=float)[None].repeat(T, 0)
    anim = doc["animations"][0]
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        times = _accessor(doc, data, s["input"])[:, 0].astype(np.float64)
        out = _accessor(doc, data, s["output"]).astype(np.float64)
        i = np.clip(np.searchsorted(times, ts, side="right"), 1, max(1, times.size - 1))
        if times.size == 1:
            val = np.repeat(out[:1], T, 0)
        else:
            t0, t1 = times[i - 1], times[i]
            u = np.clip((ts - t0) / (t1 - t0), 0, 1)[:, None]
            if s["interpolation"] == "LINEAR":
                a, b = out[i - 1], out[i]
                if ch["target"]["path"] == "rotation":
                    val = Slerp_rows(a, b, u[:, 0])
                else:
                    val = a * (1 - u) + b * u
            else:
                k = out.reshape(times.size, 3, -1)
                td = (t1 - t0)[:, None]
                p0, m0, p1, m1 = k[i - 1, 1], k[i - 1, 2] * td, k[i, 1], k[i, 0] * td
                val = (2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * m0 + (-2 * u**3 + 3 * u**2) * p1 + (u**3 - u**2) * m1
                if ch["target"]["path"] == "rotation":
                    val = val / np.linalg.norm(val, axis=1, keepdims=True)
        target = rot if ch["target"]["path"] == "rotation" else tr
        target[:, ch["target"]["node"]] = val
    return rot, tr


def Slerp_rows(a, b, u):
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    b = np.where((np.einsum("ij,ij->i", a, b) < 0)[:, None], -b, b)
    rel = quat.mul(quat.conj(a), b)
    return quat.mul(a, quat.exp(quat.log(rel) * u[:, None]))


@needs_data
@pytest.mark.parametrize("suffix,compress", [(".glb", False), (".gltf", False), (".glb", True)])
@pytest.mark.parametrize("interpolation", ["linear", "cubicspline"])
def test_the_written_file_plays_within_the_bound(tmp_path, suffix, compress, interpolation):
    if compress and meshopt is None:
        pytest.skip("the meshopt package is not installed")
    clip = _clip(HDM05, 200)
    out = tmp_path / f"clip{suffix}"
    result = export_clip(clip, out, 1.0, interpolation, meshopt=compress)
    assert out.stat().st_size == result.file_bytes
    rot, tr = _motion_from_file(out, clip)
    err = engine_error(clip, rot, tr)
    # an independent float64 reading: the bound, plus float32 ulps where this reading normalizes
    assert err.max() <= 1.0 + 1e-4
    assert abs(err.max() - result.keys.reached_mm) < 1e-3
    doc, _ = read_gltf(out)
    assert [n["name"] for n in doc["nodes"][: clip.joint_count]] == list(clip.skeleton.names)
    assert doc["animations"][0]["name"] == clip.name
    assert doc["skins"][0]["joints"] == list(range(clip.joint_count))


@needs_data
def test_auto_keeps_the_smaller_file(tmp_path):
    clip = _clip(BANDAI)
    result = export_clip(clip, tmp_path / "a.glb", 1.0, "auto")
    assert set(result.tried) == {LINEAR, CUBICSPLINE}
    assert result.file_bytes == min(result.tried.values())
    assert result.tried[result.keys.interpolation] == result.file_bytes


@needs_data
def test_glb_layout(tmp_path):
    export_clip(_clip(BANDAI), tmp_path / "a.glb", 1.0, "linear")
    raw = (tmp_path / "a.glb").read_bytes()
    magic, version, total = struct.unpack_from("<III", raw)
    assert (magic, version, total) == (0x46546C67, 2, len(raw))
    n, kind = struct.unpack_from("<II", raw, 12)
    assert kind == 0x4E4F534A and n % 4 == 0
    json.loads(raw[20:20 + n])


# -- the command ------------------------------------------------------------------------------------

@needs_data
def test_export_command_json(tmp_path, capsys):
    out = tmp_path / "walk.glb"
    assert main(["export", str(BANDAI), str(out), "--max-error", "1mm", "--interpolation", "linear", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["file_bytes"] == out.stat().st_size
    assert row["reached_mm"] <= 1.0 and row["interpolation"] == LINEAR
    assert row["animation_bytes"] < row["raw_animation_bytes"]


@needs_data
def test_export_from_an_archive(tmp_path, capsys):
    arc = tmp_path / "a.mch5"
    assert main(["encode", str(BANDAI), str(arc)]) == 0
    capsys.readouterr()
    assert main(["export", str(arc), str(tmp_path / "a.gltf"), "--max-error", "10mm"]) == 0
    assert "engine error at most" in capsys.readouterr().out
    assert main(["export", str(arc), str(tmp_path / "b.glb"), "--clip", "nope"]) == 1
    assert main(["export", str(BANDAI), str(tmp_path / "c.glb"), "--clip", "x"]) == 1


@needs_data
def test_export_command_errors(tmp_path, capsys):
    assert main(["export", str(BANDAI), str(tmp_path / "x.fbx")]) == 1
    assert ".glb" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "missing.bvh"), str(tmp_path / "x.glb")]) == 1
    assert "missing.bvh" in capsys.readouterr().err
    assert main(["export", str(BANDAI), str(tmp_path / "x.glb"), "--max-error", "-1"]) == 1
    assert not (tmp_path / "x.glb").exists()
    # an input is never overwritten, even when named with a glTF suffix
    src = tmp_path / "clip.glb"
    src.write_bytes(BANDAI.read_bytes())
    assert main(["export", str(src), str(src)]) == 1
    assert src.read_bytes() == BANDAI.read_bytes()
    assert list(tmp_path.glob(".*.tmp")) == []
