import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from locmap.errors import InputError
from locmap.geometry import (
    apply_transform,
    quat_from_rpy,
    rpy_from_matrix,
    rpy_from_quat,
    se2_compose,
    se2_compose_jacobians,
    se2_from_matrix,
    se2_inverse,
    se2_relative,
    se2_to_matrix,
    se3_from_se2,
    se3_from_xyz_quat,
    se3_from_xyz_rpy,
    se3_inverse,
    se3_to_xyz_quat,
    wrap_angle,
    yaw_from_quat,
)

coord = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-50.0, 50.0, allow_nan=False)
se2 = st.tuples(coord, coord, angle).map(np.array)


def test_wrap_angle_half_open_interval():
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(-np.pi)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(0.25) == 0.25
    assert isinstance(wrap_angle(1.0), float)
    a = wrap_angle(np.array([-1e-18, 7.0, -7.0, 2 * np.pi]))
    assert np.all((a >= -np.pi) & (a < np.pi))
    np.testing.assert_allclose(a, [-1e-18, 7.0 - 2 * np.pi, -7.0 + 2 * np.pi, 0.0], atol=1e-12)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_property(x):
    w = wrap_angle(x)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(x), atol=1e-9) and np.isclose(
        np.sin(w), np.sin(x), atol=1e-9
    )


@given(se2)
def test_se2_inverse_compose_is_identity(a):
    np.testing.assert_allclose(se2_compose(se2_inverse(a), a), [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(se2_compose(a, se2_inverse(a)), [0, 0, 0], atol=1e-9)


@given(se2, se2)
def test_se2_relative_round_trip(a, b):
    rel = se2_relative(a, b)
    back = se2_compose(a, rel)
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-7)
    assert abs(wrap_angle(back[2] - b[2])) < 1e-9


@given(se2, se2)
def test_se2_compose_matches_matrices(a, b):
    M = se2_to_matrix(a) @ se2_to_matrix(b)
    c = se2_compose(a, b)
    np.testing.assert_allclose(se2_to_matrix(c), M, atol=1e-7)
    np.testing.assert_allclose(se2_from_matrix(M)[:2], c[:2], atol=1e-7)


def test_se2_broadcasting_and_shape_errors():
    a = np.zeros((5, 3))
    b = np.array([1.0, 2.0, 0.5])
    assert se2_compose(a, b).shape == (5, 3)
    with pytest.raises(InputError, match=r"\(\.\.\., 3\)"):
        se2_compose(np.zeros(2), b)


def test_se2_compose_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(20):
        a = rng.uniform(-3, 3, 3)
        b = rng.uniform(-3, 3, 3)
        J_a, J_b = se2_compose_jacobians(a, b)
        for J, which in ((J_a, 0), (J_b, 1)):
            num = np.zeros((3, 3))
            for k in range(3):
                d = np.zeros(3)
                d[k] = eps
                args_p = [a + d, b] if which == 0 else [a, b + d]
                args_m = [a - d, b] if which == 0 else [a, b - d]
                diff = se2_compose(*args_p) - se2_compose(*args_m)
                diff[2] = wrap_angle(diff[2])
                num[:, k] = diff / (2 * eps)
            np.testing.assert_allclose(J, num, atol=1e-6, rtol=1e-6)


quat = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
    lambda q: np.linalg.norm(q) > 1e-3
)


@given(st.tuples(coord, coord, coord), quat)
def test_se3_round_trip_and_inverse(xyz, q):
    q = np.array(q) / np.linalg.norm(q)
    T = se3_from_xyz_quat(xyz, q)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(se3_inverse(T) @ T, np.eye(4), atol=1e-8)
    np.testing.assert_allclose(se3_inverse(T), np.linalg.inv(T), atol=1e-7)
    xyz2, q2 = se3_to_xyz_quat(T)
    np.testing.assert_allclose(xyz2, xyz, atol=1e-12)
    assert q2[3] >= 0
    # the same rotation: q and -q
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-7


@settings(max_examples=50)
@given(
    st.floats(-1.5, 1.5, allow_nan=False),
    st.floats(-1.5, 1.5, allow_nan=False),
    st.floats(-3.1, 3.1, allow_nan=False),
)
def test_rpy_round_trip_and_rep103_convention(roll, pitch, yaw):
    q = quat_from_rpy(roll, pitch, yaw)
    np.testing.assert_allclose(rpy_from_quat(q), [roll, pitch, yaw], atol=1e-9)
    assert yaw_from_quat(q) == pytest.approx(yaw, abs=1e-9)

    # REP-103: R = Rz(yaw) Ry(pitch) Rx(roll)
    def Rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def Ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def Rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    R = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(R, Rz(yaw) @ Ry(pitch) @ Rx(roll), atol=1e-12)
    T = se3_from_xyz_rpy([1, 2, 3], roll, pitch, yaw)
    np.testing.assert_allclose(rpy_from_matrix(T), [roll, pitch, yaw], atol=1e-9)


def test_se3_from_se2_and_apply_transform():
    T = se3_from_se2([1.0, 2.0, np.pi / 2], z=0.5)
    p = apply_transform(T, np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(p, [[1.0, 3.0, 0.5]], atol=1e-12)
    T2 = se2_to_matrix([1.0, 2.0, np.pi / 2])
    np.testing.assert_allclose(apply_transform(T2, [[1.0, 0.0]]), [[1.0, 3.0]], atol=1e-12)
    with pytest.raises(InputError):
        apply_transform(T, np.zeros((4, 2)))
    with pytest.raises(InputError):
        se3_from_xyz_quat([0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(InputError):
        se3_inverse(np.eye(3))
    with pytest.raises(InputError):
        se2_from_matrix(np.eye(4))
