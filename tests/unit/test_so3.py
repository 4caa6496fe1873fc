"""SO(3) identities of serow_lcd.geometry (exp/log, plus/minus, right Jacobians, quaternions)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from serow_lcd.geometry import so3

vec = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=3, max_size=3).map(np.array)
small = st.lists(st.floats(-0.3, 0.3, allow_nan=False), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None)
@given(vec)
def test_exp_matches_scipy_and_log_inverts(phi):
    R = so3.exp(phi)
    assert np.allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    if np.linalg.norm(phi) < np.pi - 1e-6:
        assert np.allclose(so3.log(R), phi, atol=1e-9)
    assert np.allclose(so3.exp(so3.log(R)), R, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(vec, small)
def test_plus_minus_identities(phi, d):
    R = so3.exp(phi)
    assert np.allclose(so3.minus(so3.plus(R, d), R), d, atol=1e-9)
    R2 = so3.exp(phi + 0.1)
    assert np.allclose(so3.plus(R2, so3.minus(R, R2)), R, atol=1e-9)


def test_log_near_pi_and_zero():
    for axis in (np.array([1.0, 0, 0]), np.array([0, 1.0, 1.0]) / np.sqrt(2), np.array([1.0, -2.0, 0.5]) / np.sqrt(5.25)):
        for ang in (np.pi - 1e-9, np.pi - 1e-4, 1e-12, 1e-6):
            R = Rotation.from_rotvec(axis * ang).as_matrix()
            assert np.allclose(so3.exp(so3.log(R)), R, atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(vec)
def test_right_jacobian_by_finite_differences(phi):
    Jr, Jri = so3.right_jacobian(phi), so3.right_jacobian_inv(phi)
    assert np.allclose(Jr @ Jri, np.eye(3), atol=1e-8)
    eps = 1e-6
    R = so3.exp(phi)
    num = np.column_stack([so3.log(R.T @ so3.exp(phi + eps * e)) / eps for e in np.eye(3)])
    assert np.allclose(num, Jr, atol=1e-5)


@settings(max_examples=100, deadline=None)
@given(vec)
def test_quaternion_round_trip_and_vectorised(phi):
    R = so3.exp(phi)
    q = so3.R_to_quat_xyzw(R)
    assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(so3.quat_xyzw_to_R(q), R, atol=1e-12)
    ref = Rotation.from_matrix(R).as_quat()
    assert np.allclose(q, ref if ref[3] >= 0 else -ref, atol=1e-9)
    assert np.allclose(so3.Rs_to_quats_xyzw(R[None])[0], q, atol=1e-12)
    assert np.allclose(so3.quats_xyzw_to_Rs(q[None])[0], R, atol=1e-12)


def test_rpy_matches_scipy():
    R = Rotation.random(50, random_state=2).as_matrix()
    ref = Rotation.from_matrix(R).as_euler("ZYX")[:, ::-1]
    assert np.allclose(so3.rpy(R), ref, atol=1e-9)
    assert np.allclose(so3.exp([0, 0, 0.3]) @ so3.exp([0, 0.2, 0]) @ so3.exp([0.1, 0, 0]),
                       Rotation.from_euler("ZYX", [0.3, 0.2, 0.1]).as_matrix())
    assert np.allclose(so3.rpy(Rotation.from_euler("ZYX", [0.3, 0.2, 0.1]).as_matrix()), [0.1, 0.2, 0.3])


def test_cross_and_skew():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=3), rng.normal(size=3)
    assert np.allclose(so3.cross(a, b), np.cross(a, b))
    assert np.allclose(so3.skew(a) @ b, np.cross(a, b))
    assert np.allclose(so3.vee(so3.skew(a)), a)
    assert np.allclose(so3.skews(np.stack([a, b]))[1], so3.skew(b))


def test_quat_to_R_rejects_zero():
    with pytest.raises(ValueError):
        so3.quat_xyzw_to_R([0, 0, 0, 0])


def test_vectorised_forms_match_the_scalar_ones():
    """exps / logs / rotate_by_quats_xyzw (the batch forms used by the simulator, the bag reader and the metrics)
    agree with exp / log / quat_xyzw_to_R, small angles and angles near pi included."""
    rng = np.random.default_rng(7)
    phi = rng.normal(0.0, 1.0, (300, 3))
    phi[:10] *= 1e-9
    phi[10] = [np.pi - 1e-5, 0.0, 0.0]
    phi[11] = [0.0, -(np.pi - 1e-3), 0.0]
    Rs = so3.exps(phi)
    assert np.allclose(Rs, [so3.exp(p) for p in phi], atol=1e-14)
    assert np.allclose(so3.logs(Rs), [so3.log(R) for R in Rs], atol=1e-10)
    q = so3.Rs_to_quats_xyzw(Rs)
    v = rng.normal(0.0, 1.0, (300, 3))
    assert np.allclose(so3.rotate_by_quats_xyzw(q, v), np.einsum("nij,nj->ni", Rs, v), atol=1e-12)


def test_quats_to_Rs_is_the_entrywise_formula_bit_for_bit():
    """quats_xyzw_to_Rs (each product once, each entry written once) against the entry-by-entry formula on
    normalised quaternions: the same numbers, bit for bit, on contiguous and strided input."""
    def reference(q):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                         2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                         2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1).reshape(-1, 3, 3)

    rng = np.random.default_rng(3)
    for n in (0, 1, 7, 5000):
        q = rng.normal(size=(n, 4)) * rng.uniform(0.2, 3.0, size=(n, 1))  # not unit
        strided = rng.normal(size=(n, 11))[:, 3:7]  # a view into a log's wider buffer
        for a in (q, strided):
            got = so3.quats_xyzw_to_Rs(a)
            assert got.shape == (n, 3, 3) and got.flags.c_contiguous
            assert np.array_equal(got, reference(a))
