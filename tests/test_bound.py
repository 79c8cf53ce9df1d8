"""The bound holds on what a user measures (`metrics.bound_errors`): ACL's shell and the world
position of every joint and end site, on real clips and on a skeleton whose end sites reach far
beyond the shell."""

import numpy as np
import pytest

from mocodec.codec import quat
from mocodec.codec.clip import Clip
from mocodec.codec.decoder import ClipDecoder
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.metrics import bound_errors, world_points
from mocodec.codec.skeleton import Skeleton
from mocodec.formats.load import load_clip

# one clip of each source with end sites: HDM05 (ASF/AMC), Bandai (BVH, zero-length end sites),
# CMU (BVH, end sites up to 9 cm)
CLIPS = ["hdm05/amc/HDM_bd_depositFloorR_001_120.amc", "bandai_namco/dataset-1_walk_normal_001.bvh", "cmu_bvh/131_01.bvh"]


def decoded(clip, settings):
    enc = encode(clip, settings)
    back = ClipDecoder(enc.frames[0]).decode(enc.frames[1:])
    return enc, back


@pytest.mark.parametrize("settings", [EncoderSettings(), EncoderSettings(max_error_mm=1.0),
                                      EncoderSettings(max_error_mm=1.0, residuals=False)], ids=["0.1mm", "1mm", "1mm-keys-only"])
@pytest.mark.parametrize("path", CLIPS)
def test_shell_and_every_joint_and_end_site_within_the_bound(data_dir, path, settings):
    clip = load_clip(data_dir / path)
    enc, back = decoded(clip, settings)
    err = bound_errors(clip, back)
    bound = settings.max_error_mm
    assert err.shell_mm.max() <= bound, err.worst()
    assert err.position_mm.max() <= bound, err.worst()
    assert err.position_mm.shape[1] == clip.joint_count + clip.skeleton.end_site_parents.size > clip.joint_count
    # the figure the file records is the one a user measures
    assert enc.meta["max_error_mm"] == pytest.approx(err.max_mm, rel=1e-7)


def test_bound_errors_measures_end_sites_as_points():
    sk = Skeleton(names=("root", "tip"), parents=np.array([-1, 0]), offsets=np.array([[0, 0, 0], [0, 10.0, 0]]),
                  end_site_parents=np.array([1]), end_site_offsets=np.array([[0, 100.0, 0]]))
    turn = np.array([0, 0, np.sin(0.005), np.cos(0.005)])  # 0.01 rad about z at the root
    rot = np.tile([0, 0, 0, 1.0], (3, 2, 1))
    tr = np.tile(sk.offsets, (3, 1, 1))
    clip = Clip(sk, rot, tr, 1 / 30, name="t")
    moved = rot.copy()
    moved[1, 0] = turn
    err = bound_errors(clip, (moved, tr), shell_mm=1.0)  # a metre unit: 1 mm shell = 0.001 units
    mm = clip.unit.mm
    want = np.linalg.norm(world_points(sk, rot, tr) - world_points(sk, moved, tr), axis=-1) * mm
    np.testing.assert_allclose(err.position_mm, want)
    assert err.position_mm[1, 2] == pytest.approx(110 * 2 * np.sin(0.005) * mm)  # the end site, 110 units out
    assert err.worst()[:3] == ("position", "tip/end", 1) and err.shell_mm[[0, 2]].max() == 0.0


def test_a_long_end_site_is_held_to_the_bound(data_dir):
    """End sites 12 times longer than CMU's (up to a metre from their joint): without them in
    the encoder's check and levers, their positions come out several times over the bound."""
    clip = load_clip(data_dir / "cmu_bvh/131_01.bvh").frames(0, 300)
    sk = clip.skeleton
    long = Skeleton(sk.names, sk.parents, sk.offsets, sk.end_site_parents, sk.end_site_offsets * 12.0, sk.channels)
    clip = Clip(long, clip.rotations, clip.translations, clip.frame_time, clip.unit, clip.name)
    for bound in (0.1, 1.0):
        _, back = decoded(clip, EncoderSettings(max_error_mm=bound))
        err = bound_errors(clip, back)
        assert err.position_mm.max() <= bound and err.shell_mm.max() <= bound, err.worst()


def turned(clip, degrees):
    """The clip with its performer turned about the vertical (Y: up in BVH and in these ASFs):
    the root's local rotation pre-multiplied, its translation rotated."""
    q = np.array([0.0, np.sin(np.radians(degrees) / 2), 0.0, np.cos(np.radians(degrees) / 2)])
    roots = np.nonzero(clip.skeleton.parents < 0)[0]
    rot, tr = clip.rotations.copy(), clip.translations.copy()
    q = np.broadcast_to(q, rot[:, roots].shape)
    rot[:, roots] = quat.mul(q, rot[:, roots])
    tr[:, roots] = quat.rotate(q, tr[:, roots])
    return clip.with_motion(rot, tr)


@pytest.mark.parametrize("path", ["cmu_bvh/131_01.bvh", "cmu_bvh/scaled_131_03.bvh", "hdm05/amc/HDM_bd_depositFloorR_001_120.amc",
                                  "bandai_namco/dataset-1_walk_normal_001.bvh"])
def test_size_does_not_depend_on_the_heading(data_dir, path):
    """Turning the performer changes every rounding of the lattice; the file stays within 1 %
    (it was up to 16 % larger: CMU 131_01 at 90 and 180 degrees, where a near tie of keyframe
    densities flipped)."""
    clip = load_clip(data_dir / path)
    lowest = world_points(clip.skeleton, clip.rotations, clip.translations).min(axis=1)  # (T, 3)
    assert np.argmin(lowest.std(axis=0)) == 1  # Y is up: the feet stay on the floor
    base = encode(clip).size
    for degrees in (90, 180, 137):
        size = encode(turned(clip, degrees)).size
        assert abs(size / base - 1) <= 0.01, f"{degrees} degrees: {size:,} bytes against {base:,}"
