"""Bolder lattices mended by moving single integers: the spliced re-quantization is the whole
clip's, the mended lattice holds the bound, and the encoder's files get smaller for it."""

import numpy as np
import pytest

from mocodec.codec import encoder as E
from mocodec.codec.kinematics import forward_kinematics
from mocodec.codec.lattice import Quantized, quantize, splice
from mocodec.codec.metrics import JointPoints
from mocodec.codec.repair import exact_errors, repair
from mocodec.codec.encoder import encode
from mocodec.formats.load import load_clip


def _setup(clip, bold: float):
    """The encoder's inputs to `quantize` at ``bold`` times the bound, 64-frame chunks, and a
    quantizer of any frames of the clip with them."""
    s = E.EncoderSettings()
    mm = clip.unit.mm
    bound, shell = s.max_error_mm / mm, s.shell_mm / mm
    W, P = forward_kinematics(clip.skeleton, clip.rotations, clip.translations)
    world = (W, P, np.ascontiguousarray(np.swapaxes(W, 0, 1)), np.ascontiguousarray(np.swapaxes(P, 0, 1)))
    lever = E.levers(clip.skeleton, shell)
    rj, tj = E._coded_tracks(clip, 0.01 * bound, lever)
    const_tr = E._snapped_translations(clip, tj, 0.01 * bound)
    starts = E._chunk_starts(clip.frame_count, 64)
    bases, _ = E.chart_bases(clip.rotations, rj)
    rs, ts = E._steps(bold * bound, lever, rj, tj)

    def frames_of(rows, sub_starts, force=None):
        return quantize(clip.skeleton, W[rows], P[rows], clip.rotations[rows], const_tr[None], rj, rs, tj, ts, sub_starts,
                        bases, force)

    def full(force=None):
        return frames_of(np.arange(clip.frame_count), starts, force)

    return world, bound, JointPoints.of(clip.skeleton, shell), starts, full, frames_of


@pytest.fixture(scope="module")
def hdm(data_dir):
    return load_clip(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")


def test_a_frame_subset_requantized_and_spliced_is_the_whole_clip_requantized(hdm):
    world, bound, points, starts, full, frames_of = _setup(hdm, 0.7)
    base = full()
    frames = np.array([3, 70, 128, 129, 200])  # 128 starts a chunk: that chunk comes whole
    cols = np.array([2, 5, 0, 7, 3])
    moves = np.array([[1, 0, -1], [0, 1, 0], [1, 1, 1], [-1, 0, 0], [0, 0, 1]])
    force = (frames, cols, base.rot_ints[frames, cols] + moves)
    want = full(force)
    np.testing.assert_array_equal(want.rot_ints[frames, cols], force[2])  # each lands on its own joint and frame
    chunks = np.unique(np.searchsorted(starts, frames, side="right") - 1)
    rows = np.unique(np.concatenate([starts[chunks], frames, np.arange(128, 192)]))
    part = frames_of(rows, np.searchsorted(rows, starts[chunks]), (np.searchsorted(rows, frames), cols, force[2]))
    got = splice(base, part, rows, chunks)
    for name in Quantized._TIME_MAJOR:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert not np.array_equal(want.rot_ints, full().rot_ints)  # the forced integers changed something


def test_repair_mends_a_bolder_lattice(hdm):
    world, bound, points, starts, full, _ = _setup(hdm, 0.7)  # about 1.3 times the scale that holds
    trial = full()
    before = exact_errors(world, trial, points, bound)
    assert (before > bound).sum() > 0  # the bolder lattice breaks the bound somewhere...
    calls = []

    def requantize(force):
        calls.append(force[0].size)
        return full(force), np.arange(hdm.frame_count)

    mended = repair(hdm.skeleton, world, trial, requantize, bound, points, starts)
    assert mended is not None
    lat, moved, err = mended
    assert 0 < moved <= 3 * (before > bound).sum() and calls  # ...and a few moved integers mend it
    truth = exact_errors(world, lat, points, bound)
    assert truth.max() <= bound and np.isclose(err.max(), truth.max())


def test_repair_gives_up_on_a_lattice_far_too_coarse(hdm):
    world, bound, points, starts, full, _ = _setup(hdm, 2.0)
    assert repair(hdm.skeleton, world, full(), lambda f: (full(f), np.arange(hdm.frame_count)), bound, points, starts) is None


def test_the_encoder_writes_fewer_bytes_with_mended_lattices(hdm, monkeypatch):
    mended = encode(hdm)
    assert mended.meta["max_error_mm"] <= 0.1
    monkeypatch.setattr(E, "_bolder", lambda *a, **k: None)  # as if nothing could be mended: the plain search
    plain = encode(hdm)
    assert mended.size < 0.97 * plain.size and plain.meta["max_error_mm"] <= 0.1
