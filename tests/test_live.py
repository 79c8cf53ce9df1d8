"""Live input: the online keyframe encoder (bound at every frame, a stated delay, keys final once
sent) and BVH read as it is written (any piece sizes, bad lines named)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA
from mocodec.codec.engine import engine_error
from mocodec.codec.errors import InvalidClipError, InvalidParameterError, ParseError
from mocodec.codec.keystream import KeySet, pack_records, unpack_records
from mocodec.codec.online import OnlineEncoder
from mocodec.formats.bvh import read_bvh
from mocodec.formats.live import BVHStream

CMU = DATA / "cmu_bvh" / "131_01.bvh"
needs_data = pytest.mark.skipif(not CMU.exists(), reason=f"no dev clips at {DATA}")


@pytest.fixture(scope="module")
def run():
    return read_bvh(CMU).frames(0, 240)


@needs_data
@pytest.mark.parametrize("lookahead, frames", [(1, 50), (8, 240)])
def test_online_keys_hold_the_bound_and_are_final_once_sent(run, lookahead, frames):
    run = run.frames(0, frames)
    enc = OnlineEncoder(run.skeleton, run.fps, run.unit.metres, 1.0, lookahead)
    held, final = None, {}
    step = [1, 3, 7, 2]  # frames arrive in uneven pieces
    n = i = 0
    while n < run.frame_count:
        k = min(step[i % len(step)], run.frame_count - n)
        blocks = enc.push(run.rotations[n : n + k], run.translations[n : n + k])
        n += k
        i += 1
        if held is None and enc.header is not None:
            held = KeySet(enc.header)
        for b in blocks:  # as a client receives them: bytes, predicted from the keys held
            held.apply(unpack_records(pack_records(list(b.records), held), run.joint_count, None, "block", held))
            assert b.reached_mm <= 1.0
            final[b.through] = held.poses(np.arange(b.through + 1) / run.fps)
        through = max(final, default=0)
        assert through >= n - lookahead  # the delay: a frame waits for at most lookahead - 1 later ones
    for b in enc.flush():
        held.apply(b.records)
    rot, tr = held.poses(np.arange(run.frame_count) / run.fps)
    assert engine_error(run, rot, tr).max() <= 1.0
    for through, (r, t) in final.items():  # poses once final never change
        np.testing.assert_array_equal(r[:through], rot[:through])
        np.testing.assert_array_equal(t[:through], tr[:through])
        # at the block's last frame a later key moves the pose only by the float32 rounding of
        # key times (alpha ~1e-8 past the key) and the normalization three.js's slerpFlat does
        unit = r[through] / np.linalg.norm(r[through], axis=-1, keepdims=True)
        np.testing.assert_allclose(unit, rot[through] / np.linalg.norm(rot[through], axis=-1, keepdims=True), atol=1e-6)
        np.testing.assert_allclose(t[through], tr[through], atol=1e-6)


def test_online_refuses_nan_and_bad_parameters(run):
    enc = OnlineEncoder(run.skeleton, run.fps, run.unit.metres, 1.0, 4)
    enc.push(run.rotations[:3], run.translations[:3])
    bad = run.translations[3:5].copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(InvalidClipError, match="frame 4 holds NaN"):
        enc.push(run.rotations[3:5], bad)
    with pytest.raises(InvalidParameterError, match="lookahead"):
        OnlineEncoder(run.skeleton, run.fps, lookahead=0)
    with pytest.raises(InvalidParameterError, match="max_error"):
        OnlineEncoder(run.skeleton, run.fps, max_error_mm=-1)


@needs_data
def test_bvh_stream_reads_any_pieces_as_the_file_reader_does():
    text = CMU.read_text()
    whole = read_bvh(CMU)
    rng = np.random.default_rng(3)
    s = BVHStream("live.bvh")
    rots, trs, pos = [], [], 0
    while pos < len(text):
        k = int(rng.integers(1, 5000))
        r, t = s.feed(text[pos : pos + k])
        pos += k
        if r is not None and r.shape[0]:
            rots.append(r)
            trs.append(t)
    r, t = s.finish()
    if r is not None and r.shape[0]:
        rots.append(r)
        trs.append(t)
    rot, tr = np.concatenate(rots), np.concatenate(trs)
    assert s.first.skeleton.names == whole.skeleton.names and s.first.frame_time == whole.frame_time
    # the same rotations (the file reader picks each quaternion's sign for continuity over the
    # whole clip, a stream per piece; the online encoder makes them continuous again)
    assert np.abs(np.abs(np.einsum("tjk,tjk->tj", rot, whole.rotations)) - 1).max() < 1e-12
    np.testing.assert_allclose(tr, whole.translations, atol=1e-12)


@needs_data
@pytest.mark.parametrize("value, match", [("nan", "NaN or infinity"), ("1.5x", "is not a number"), ("", "too few")])
def test_bvh_stream_names_a_bad_line_and_keeps_the_frames_before(value, match):
    lines = CMU.read_text().splitlines()
    motion = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frame Time"))
    bad = motion + 6  # the sixth frame
    toks = lines[bad].split()
    toks[2] = value
    lines[bad] = " ".join(t for t in toks if t)
    s = BVHStream("cap.bvh")
    r, _ = s.feed("\n".join(lines[: motion + 11]) + "\n")
    assert r.shape[0] == 5 and isinstance(s.error, ParseError)
    assert match in str(s.error) and f"line {bad + 1}" in str(s.error) and "cap.bvh" in str(s.error)
    with pytest.raises(ParseError):
        s.feed("more\n")
