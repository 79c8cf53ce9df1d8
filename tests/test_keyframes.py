"""LRI features, keyframe selectors and the spline, on real clips and on known curves."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocodec.codec.clip import Clip
from mocodec.codec.errors import InvalidParameterError
from mocodec.codec.keyframes import METHODS, _cosine_ranking, insertion_order, pca_reduce, select_keyframes
from mocodec.codec.kinematics import world_positions
from mocodec.codec.lri import lri_features
from mocodec.codec.metrics import pose_error
from mocodec.codec.skeleton import Skeleton
from mocodec.codec.spline import bessel_tangents, interpolate_keys, reconstruct
from mocodec.formats.load import load_clip

from conftest import clip_params

SOME = ["hdm05/amc/HDM_bd_squat1Reps_001_120.amc", "bandai_namco/dataset-1_kick_normal_001.bvh",
        "cmu_bvh/131_01.bvh", "xia_style/angry_13_000.bvh"]


@pytest.mark.parametrize("row", clip_params())
def test_lri_features_are_rigid_invariant_on_real_clips(row):
    clip = load_clip(row["file"])
    clip = clip.frames(0, min(clip.frame_count, 60))
    pos = world_positions(clip, end_sites=True)
    feats = lri_features(pos, clip.skeleton)
    assert feats.shape == (clip.frame_count, 9 * clip.joint_count) and np.isfinite(feats).all()
    rng = np.random.default_rng(int(clip.frame_count))
    for seed in range(2):
        r = Rotation.random(random_state=seed)
        moved = r.apply(pos.reshape(-1, 3)).reshape(pos.shape) + rng.normal(scale=1000.0, size=3)
        diff = np.abs(lri_features(moved, clip.skeleton) - feats).max()
        assert diff <= 1e-9 * max(1.0, np.abs(feats).max())


def test_lri_features_change_with_the_pose(data_dir):
    clip = load_clip(data_dir / SOME[0])
    pos = world_positions(clip, end_sites=True)
    feats = lri_features(pos, clip.skeleton)
    assert np.abs(feats[70] - feats[0]).max() > 1e-3  # mid-squat differs from standing
    # bend one knee only: that joint's coefficients move, not everybody's
    rot = clip.rotations.copy()
    knee = clip.skeleton.index("ltibia")
    rot[:, knee] = (Rotation.from_quat(rot[:, knee]) * Rotation.from_euler("x", 40, degrees=True)).as_quat()
    bent = lri_features(world_positions(clip.with_motion(rot, clip.translations), end_sites=True), clip.skeleton)
    changed = np.abs(bent - feats).reshape(clip.frame_count, -1, 9).max(axis=(0, 2)) > 1e-6
    assert changed[knee] and changed.sum() < clip.joint_count // 2


def test_degenerate_rings_straight_chain_needs_no_world_axis():
    # a straight chain with one side branch: most rings are collinear
    names = ("a", "b", "c", "d", "e")
    sk = Skeleton(names=names, parents=np.array([-1, 0, 1, 2, 1]),
                  offsets=np.array([[0, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0.0]]),
                  end_site_parents=np.array([3]), end_site_offsets=np.array([[0, 1, 0.0]]))
    rot = np.tile([0, 0, 0, 1.0], (4, 5, 1))
    rot[2:, 4] = Rotation.from_euler("z", 30, degrees=True).as_quat()
    clip = Clip(sk, rot, np.broadcast_to(sk.offsets, (4, 5, 3)), 1 / 30)
    pos = world_positions(clip, end_sites=True)
    feats = lri_features(pos, sk)
    assert np.isfinite(feats).all()
    for seed in range(3):
        r = Rotation.random(random_state=seed)
        moved = r.apply(pos.reshape(-1, 3)).reshape(pos.shape)
        np.testing.assert_allclose(lri_features(moved, sk), feats, atol=1e-9)


def test_cosine_rule_picks_the_sharpest_turn_and_later_on_ties():
    members = np.array([3, 4, 5, 6, 7])
    vecs = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2.0]])  # straight, then a right angle at member 5
    assert _cosine_ranking(members, vecs, vecs.mean(0))[0] == 5
    straight = np.array([[0, 0], [1, 0], [2, 0], [3, 0.0]])  # all S = 1: the later one wins
    assert _cosine_ranking(np.array([1, 2, 3, 4]), straight, straight.mean(0))[0] == 3
    repeated = np.zeros((4, 2))  # zero vectors count as S = 1
    assert _cosine_ranking(np.array([1, 2, 3, 4]), repeated, repeated.mean(0))[0] == 3
    two = np.array([[0, 0], [5, 5.0]])
    assert _cosine_ranking(np.array([8, 9]), two, np.array([4, 4.0]))[0] == 9  # n <= 2: nearest centroid


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("path", SOME)
def test_every_method_returns_sorted_keys_with_both_ends(data_dir, method, path):
    clip = load_clip(data_dir / path)
    for count in (2, 5, max(3, clip.frame_count // 20)):
        details = {}
        keys = select_keyframes(clip, count, method, details=details)
        assert keys.dtype.kind == "i" and keys.size == count
        assert keys[0] == 0 and keys[-1] == clip.frame_count - 1 and (np.diff(keys) > 0).all()
        if method in ("lri", "cartesian", "lri-greedy") and count > 2:
            assert 1 <= details["pca_dims"] <= 9 * clip.joint_count


def test_paper_method_is_deterministic(data_dir):
    clip = load_clip(data_dir / SOME[0])
    np.testing.assert_array_equal(select_keyframes(clip, 7, "lri"), select_keyframes(clip, 7, "lri"))


@pytest.mark.parametrize("method", ["greedy", "lri-greedy"])
def test_greedy_keys_for_fewer_frames_are_the_first_of_the_insertion_order(data_dir, method):
    clip = load_clip(data_dir / SOME[0])
    order = insertion_order(clip, 60, method)
    assert list(order[:2]) == [0, clip.frame_count - 1] and np.unique(order).size == 60
    for count in (2, 3, 17, 60):
        np.testing.assert_array_equal(np.sort(order[:count]), select_keyframes(clip, count, method))
    with pytest.raises(InvalidParameterError, match="greedy method"):
        insertion_order(clip, 10, "uniform")


def test_error_driven_methods_beat_the_paper_on_reconstruction(data_dir):
    # the paper's K-means ignores time; error-driven insertion targets the error directly
    clip = load_clip(data_dir / SOME[0])
    errs = {}
    for m in ("lri", "greedy", "optimal"):
        rot, tr = reconstruct(clip.rotations, clip.translations, select_keyframes(clip, 14, m))
        errs[m] = pose_error(clip, rot, tr).max_mm
    assert errs["greedy"] < errs["lri"] and errs["optimal"] < errs["lri"]


def test_spline_is_exact_on_quadratics_and_through_keys():
    t = np.array([0.0, 2.0, 3.0, 7.0, 8.0])
    f = lambda x: 3 * x**2 - 2 * x + 1
    np.testing.assert_allclose(bessel_tangents(t, f(t)), 6 * t - 2, atol=1e-12)
    q = np.linspace(0, 8, 33)
    np.testing.assert_allclose(interpolate_keys(t, f(t), q), f(q), atol=1e-12)
    v = np.random.default_rng(1).normal(size=(5, 2, 3))
    np.testing.assert_allclose(interpolate_keys(t, v, t), v, atol=1e-12)


def test_reconstruct_from_every_frame_is_exact(data_dir):
    clip = load_clip(data_dir / SOME[1])
    rot, tr = reconstruct(clip.rotations, clip.translations, np.arange(clip.frame_count))
    e = pose_error(clip, rot, tr)
    assert e.max_mm < 1e-9 and e.max_rotation_deg < 1e-6


def _clip(frames, motion=True):
    sk = Skeleton(names=("a", "b"), parents=np.array([-1, 0]), offsets=np.array([[0, 0, 0], [0, 1.0, 0]]))
    ang = np.linspace(0, 90, frames) if motion else np.zeros(frames)
    rot = np.tile([0, 0, 0, 1.0], (frames, 2, 1))
    rot[:, 1] = Rotation.from_euler("z", ang[:, None], degrees=True).as_quat()
    return Clip(sk, rot, np.broadcast_to(sk.offsets, (frames, 2, 3)), 1 / 30)


@pytest.mark.parametrize("method", METHODS)
def test_bad_counts_and_tiny_clips(method):
    clip = _clip(10)
    for bad in (1, 0, -3, 11):
        with pytest.raises(InvalidParameterError):
            select_keyframes(clip, bad, method)
    with pytest.raises(InvalidParameterError):
        select_keyframes(clip, 2.5, method)
    with pytest.raises(InvalidParameterError, match="at least 2"):
        select_keyframes(_clip(1), 2, method)
    np.testing.assert_array_equal(select_keyframes(_clip(2), 2, method), [0, 1])
    np.testing.assert_array_equal(select_keyframes(clip, 10, method), np.arange(10))
    with pytest.raises(InvalidParameterError, match="unknown keyframe method"):
        select_keyframes(clip, 3, "magic")


@pytest.mark.parametrize("method", METHODS)
def test_all_frames_identical(method):
    clip = _clip(50, motion=False)
    details = {}
    keys = select_keyframes(clip, 6, method, details=details)
    assert keys.size == 6 and keys[0] == 0 and keys[-1] == 49 and (np.diff(keys) > 0).all()


def test_pca_keeps_95_percent():
    rng = np.random.default_rng(0)
    data = rng.normal(size=(500, 3)) * [10.0, 3.0, 0.1]
    d = {}
    z = pca_reduce(data, d)
    assert d["pca_dims"] == 2 and z.shape == (500, 2)
    assert pca_reduce(np.ones((20, 4))) is None
