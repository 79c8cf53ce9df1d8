"""Quaternion helpers against scipy, and forward kinematics on known values."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocodec.codec import quat
from mocodec.codec.kinematics import forward_kinematics, skeleton_height
from mocodec.codec.skeleton import Skeleton


def test_mul_rotate_match_scipy():
    rng = np.random.default_rng(0)
    a, b = Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(
        np.abs(np.einsum("ij,ij->i", quat.mul(a.as_quat(), b.as_quat()), (a * b).as_quat())), 1.0, atol=1e-12
    )
    np.testing.assert_allclose(quat.rotate(a.as_quat(), v), a.apply(v), atol=1e-12)


def test_log_exp_inverse_and_match_scipy():
    r = Rotation.random(200, random_state=3)
    v = quat.log(r.as_quat())
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), r.magnitude(), atol=1e-12)
    back = quat.exp(v)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", back, r.as_quat())), 1.0, atol=1e-12)
    # near identity and at exactly zero
    tiny = np.array([[0.0, 0.0, 0.0], [1e-12, -2e-12, 0.0]])
    np.testing.assert_allclose(quat.log(quat.exp(tiny)), tiny, atol=1e-20)


def test_continuous_flips_signs_over_time():
    q = Rotation.from_euler("z", np.linspace(0, 720, 50)[:, None], degrees=True).as_quat()
    q[::3] *= -1
    c = quat.continuous(q[:, None, :], axis=0)[:, 0]
    assert (np.einsum("ij,ij->i", c[1:], c[:-1]) >= 0).all()
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", c, q)), 1.0, atol=1e-12)


def test_fk_two_bone_chain_known_values():
    sk = Skeleton(names=("a", "b", "c"), parents=np.array([-1, 0, 1]),
                  offsets=np.array([[0, 0, 0], [1.0, 0, 0], [0, 2.0, 0]]))
    rot = np.zeros((2, 3, 4)); rot[..., 3] = 1
    rot[1, 0] = Rotation.from_euler("z", 90, degrees=True).as_quat()  # root turns 90 deg about z
    tr = np.broadcast_to(sk.offsets, (2, 3, 3)).copy()
    tr[1, 0] = [5, 0, 0]
    _, pos = forward_kinematics(sk, rot, tr)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[5, 0, 0], [5, 1, 0], [3, 1, 0]], atol=1e-12)
    assert skeleton_height(sk) == pytest.approx(2.0)


def test_fk_branching_tree_matches_per_joint_loop():
    rng = np.random.default_rng(5)
    parents = np.array([-1, 0, 1, 2, 1, 4, 0, 6, -1, 8])
    sk = Skeleton(names=tuple("abcdefghij"), parents=parents, offsets=rng.normal(size=(10, 3)))
    rot = Rotation.random(7 * 10, random_state=6).as_quat().reshape(7, 10, 4)
    tr = rng.normal(size=(7, 10, 3))
    wr, wp = forward_kinematics(sk, rot, tr)
    for t in range(7):
        R = [None] * 10; P = [None] * 10
        for j, p in enumerate(parents):
            local = Rotation.from_quat(rot[t, j])
            if p < 0:
                R[j], P[j] = local, tr[t, j]
            else:
                R[j], P[j] = R[p] * local, P[p] + R[p].apply(tr[t, j])
            np.testing.assert_allclose(wp[t, j], P[j], atol=1e-12)
            assert abs(abs(np.dot(wr[t, j], R[j].as_quat())) - 1) < 1e-12


@pytest.mark.parametrize("axes", ["ZXY", "ZYX", "XYZ", "XYX", "zyx", "xyz", "Z", "xy"])
def test_from_euler_matches_scipy(axes):
    ang = np.random.default_rng(7).uniform(-400, 400, size=(20, 3, len(axes)))
    ours = quat.from_euler(ang, axes)
    ref = Rotation.from_euler(axes, ang.reshape(-1, len(axes)), degrees=True).as_quat().reshape(20, 3, 4)
    np.testing.assert_allclose(np.abs(np.einsum("...k,...k->...", ours, ref)), 1.0, atol=1e-12)


def test_points_worst_finds_the_exact_maximum():
    """The encoder's fast check: exact at the maximum, an upper bound elsewhere, over joints
    with and without end sites (one far beyond the shell)."""
    from mocodec.codec.metrics import JointPoints, point_errors, points_worst
    from mocodec.codec.skeleton import Skeleton

    sk = Skeleton(names=tuple(f"j{i}" for i in range(100)), parents=np.arange(-1, 99), offsets=np.ones((100, 3)),
                  end_site_parents=np.array([5, 5, 40, 99]), end_site_offsets=np.array([[0, 0, 90.0], [1, 2, 3], [5, 0, 0], [0, 200, 0]]))
    points = JointPoints.of(sk, 30.0)
    assert points.reach[99] == 200.0 and points.reach[0] == 30.0 and points.ends.shape == (100, 2, 3)
    joints = np.arange(100)[None]
    rng = np.random.default_rng(0)
    for trial in range(10):
        qa = Rotation.random(2000, random_state=trial).as_quat().reshape(20, 100, 4)
        noise = Rotation.from_rotvec(rng.normal(scale=10 ** rng.uniform(-5, -1), size=(2000, 3))).as_quat()
        qb = quat.mul(qa, noise.reshape(20, 100, 4))
        pa = rng.normal(size=(20, 100, 3))
        pb = pa + rng.normal(scale=10 ** rng.uniform(-4, -1), size=pa.shape)
        exact = point_errors(qa, pa, qb, pb, points, joints)
        # by hand: the origin, the three shell vertices and the joint's end sites
        local = np.concatenate([np.zeros((1, 3)), 30.0 * np.eye(3)])
        want = np.linalg.norm(quat.rotate(qa[..., None, :], local) + pa[..., None, :]
                              - quat.rotate(qb[..., None, :], local) - pb[..., None, :], axis=-1).max(axis=-1)
        for e, j in enumerate(sk.end_site_parents):
            o = sk.end_site_offsets[e]
            tip = np.linalg.norm(quat.rotate(qa[:, j], o) + pa[:, j] - quat.rotate(qb[:, j], o) - pb[:, j], axis=-1)
            want[:, j] = np.maximum(want[:, j], tip)
        np.testing.assert_allclose(exact, want, rtol=1e-9, atol=1e-12)
        fast = points_worst(qa, pa, qb, pb, points, joints)
        assert fast.max() == pytest.approx(exact.max(), rel=1e-12) and np.argmax(fast) == np.argmax(exact)
        assert (fast >= exact - 1e-12).all()  # elsewhere an upper bound


def test_left_matrix_is_the_hamilton_product():
    a, b = Rotation.random(50, random_state=3).as_quat(), Rotation.random(50, random_state=4).as_quat()
    np.testing.assert_allclose((quat.left_matrix(a) @ b[..., None])[..., 0], quat.mul(a, b), atol=1e-15)


def test_joint_major_dequantize_is_the_formulas_with_continuous_signs():
    from mocodec.codec.lattice import dequantize, dequantize_joint_major

    rng = np.random.default_rng(5)
    R, L = 4, 200
    steps = np.array([1e-3, 2e-3, 5e-4, 1e-3])
    bases = np.broadcast_to(np.eye(3), (R, 3, 3)).copy()
    bases[1] = Rotation.random(random_state=6).as_matrix()
    refs = rng.integers(-300, 300, (R, 3))
    n = rng.integers(-200, 200, (R, 3, L))
    # joint 3 turns about x through 180 degrees from its reference, where |p| passes 1 and the
    # integers jump to the other side (the encoder codes the shorter of q, -q)
    angle = np.linspace(0.0, 1.9 * np.pi, L)
    p = np.tan(angle / 4)
    p = np.where(p > 1, -1 / np.maximum(p, 1), p)  # the shadow MRP: the same rotation, the other sign
    n[3] = 0
    n[3, 0] = np.round(p / steps[3])
    got = dequantize_joint_major(steps, refs, n, bases)  # (R, 4, L)
    want, _ = dequantize(steps, refs[None], np.moveaxis(n, 2, 0), np.zeros(0), np.zeros((L, 0, 3)),
                         np.array([0]), bases)  # (L, R, 4)
    got_t = got.transpose(2, 0, 1)
    np.testing.assert_allclose(np.abs(np.einsum("lrk,lrk->lr", got_t, want)), 1.0, atol=1e-14)  # same rotations
    np.testing.assert_allclose(np.abs(got_t), np.abs(want), atol=1e-15)
    dots = np.einsum("kl,kl->l", got[3, :, 1:], got[3, :, :-1])
    assert dots.min() > 0.99  # continuous signs, across the jump too
    assert (np.einsum("lk,lk->l", want[1:, 3], want[:-1, 3]) < 0).any()  # where the formulas alone flip


def test_chart_bases_of_many_quaternions_are_each_ones_bits():
    from mocodec.codec.decoder import basis_matrix

    q = np.random.default_rng(1).normal(size=(300, 4)).astype(np.float32)
    np.testing.assert_array_equal(basis_matrix(q), np.stack([basis_matrix(x) for x in q]))
