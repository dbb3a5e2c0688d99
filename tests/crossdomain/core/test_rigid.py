"""Rigid3: construction, views, algebra, calibration-file tolerance and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import ORTHONORMAL_TOLERANCE, Rigid3

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def quaternions(draw):
    q = np.array([draw(unit) for _ in range(4)])
    n = np.linalg.norm(q)
    if n < 1e-3:
        q, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    return q / n


@st.composite
def rigids(draw):
    t = [draw(finite) for _ in range(3)]
    return Rigid3.from_quaternion(draw(quaternions()), translation=t)


points = st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=8).map(np.array)


# construction -------------------------------------------------------------------------------
def test_identity_and_matrix_round_trip():
    assert np.array_equal(Rigid3.identity().matrix(), np.eye(4))
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    m[:3, 3] = [1.0, 2.0, 3.0]
    r = Rigid3.from_matrix(m)
    np.testing.assert_allclose(r.matrix(), m, atol=1e-15)
    np.testing.assert_allclose(Rigid3.from_matrix(m[:3]).matrix(), m, atol=1e-15)


def test_arrays_are_frozen_copies():
    rot = np.eye(3)
    r = Rigid3(rot, [1.0, 2.0, 3.0])
    rot[0, 0] = 5.0
    assert r.rotation[0, 0] == 1.0
    with pytest.raises(ValueError):
        r.translation[0] = 7.0


def test_quaternion_matches_scipy_and_colmap_order():
    q_wxyz = np.array([0.9, 0.1, -0.3, 0.2])
    q_wxyz /= np.linalg.norm(q_wxyz)
    r = Rigid3.from_quaternion(q_wxyz)
    ref = Rotation.from_quat(np.roll(q_wxyz, -1)).as_matrix()  # scipy takes (x, y, z, w)
    np.testing.assert_allclose(r.rotation, ref, atol=1e-15)
    np.testing.assert_allclose(r.quaternion_wxyz(), q_wxyz, atol=1e-15)


def test_quaternion_is_normalised_and_sign_fixed():
    r = Rigid3.from_quaternion([-2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(r.rotation, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(r.quaternion_wxyz(), [1.0, 0.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("rotvec", [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, np.pi, 0.0],
                                    [np.pi / np.sqrt(2), np.pi / np.sqrt(2), 0.0], [0.0, 0.0, 3.0]])
def test_rotvec_matches_scipy(rotvec):
    r = Rigid3.from_rotvec(rotvec)
    np.testing.assert_allclose(r.rotation, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-14)
    # pi rotations have two rotation vectors: compare the rotations they give
    np.testing.assert_allclose(Rigid3.from_rotvec(r.rotvec()).rotation, r.rotation, atol=1e-12)


def test_euler_zyx_is_the_gpcp_chain():
    z, y, x = 0.4, -0.3, 0.2
    rz = np.array([[np.cos(z), -np.sin(z), 0], [np.sin(z), np.cos(z), 0], [0, 0, 1]])
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])
    r = Rigid3.from_euler_zyx(z, y, x, translation=[1.0, 0.0, 0.0])
    np.testing.assert_allclose(r.rotation, rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(r.rotation, Rotation.from_euler("ZYX", [z, y, x]).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(r.euler_zyx(), [z, y, x], atol=1e-14)


def test_euler_zyx_at_gimbal_lock_round_trips_the_rotation():
    r = Rigid3.from_euler_zyx(0.3, np.pi / 2, 0.1)
    np.testing.assert_allclose(Rigid3.from_euler_zyx(*r.euler_zyx()).rotation, r.rotation, atol=1e-7)


def test_center_is_camera_position():
    world_from_cam = Rigid3.from_rotvec([0.1, 0.2, 0.3], translation=[4.0, 5.0, 6.0])
    cam_from_world = world_from_cam.inverse()
    np.testing.assert_allclose(cam_from_world.center, [4.0, 5.0, 6.0], atol=1e-14)
    np.testing.assert_allclose(cam_from_world.apply(cam_from_world.center[None]), [[0.0, 0.0, 0.0]], atol=1e-14)


def test_apply_direction_ignores_translation():
    r = Rigid3.from_rotvec([0.0, 0.0, np.pi / 2], translation=[10.0, 0.0, 0.0])
    np.testing.assert_allclose(r.apply_direction([[1.0, 0.0, 0.0]]), [[0.0, 1.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(r.apply([[1.0, 0.0, 0.0]]), [[10.0, 1.0, 0.0]], atol=1e-15)


def test_composition_order_is_matrix_order():
    a_from_b = Rigid3.from_rotvec([0.0, 0.0, np.pi / 2], translation=[1.0, 0.0, 0.0])
    b_from_c = Rigid3(np.eye(3), [0.0, 2.0, 0.0])
    a_from_c = a_from_b @ b_from_c
    np.testing.assert_allclose(a_from_c.matrix(), a_from_b.matrix() @ b_from_c.matrix(), atol=1e-15)
    p = np.array([[1.0, 1.0, 1.0]])
    np.testing.assert_allclose(a_from_c.apply(p), a_from_b.apply(b_from_c.apply(p)), atol=1e-15)


def test_dict_round_trip():
    r = Rigid3.from_rotvec([0.1, 0.2, 0.3], translation=[1.0, 2.0, 3.0])
    assert Rigid3.from_dict(r.to_dict()).allclose(r, atol=1e-15)
    assert Rigid3.from_dict({"matrix": r.matrix().tolist()}).allclose(r, atol=1e-15)
    with pytest.raises(ValidationError, match="missing key 'translation'"):
        Rigid3.from_dict({"rotation": np.eye(3).tolist()})


def test_repr_names_rotvec_and_translation():
    assert repr(Rigid3(np.eye(3), [1.0, 0.0, 0.0])) == "Rigid3(rotvec=[0.0, 0.0, 0.0], translation=[1.0, 0.0, 0.0])"


def test_matmul_with_an_array_says_what_to_use():
    r = Rigid3.identity()
    with pytest.raises(TypeError, match=r"rigid.apply\(points\)"):
        r @ np.zeros((2, 3))
    with pytest.raises(TypeError):
        np.zeros((4, 4)) @ r


# calibration-file tolerance -----------------------------------------------------------------
def test_seven_digit_rotation_is_accepted_and_reorthonormalised():
    # KITTI object 000008 Tr_velo_to_cam rotation as printed in calib/*.txt (7 significant digits)
    r7 = np.array([[7.533745e-03, -9.999714e-01, -6.166020e-04],
                   [1.480249e-02, 7.280733e-04, -9.998902e-01],
                   [9.998621e-01, 7.523790e-03, 1.480755e-02]])
    deviation = np.abs(r7.T @ r7 - np.eye(3)).max()
    assert 1e-8 < deviation < ORTHONORMAL_TOLERANCE
    r = Rigid3(r7, [-4.069766e-03, -7.631618e-02, -2.717806e-01])
    assert np.abs(r.rotation.T @ r.rotation - np.eye(3)).max() < 1e-15
    np.testing.assert_allclose(r.rotation, r7, atol=1e-6)  # the nearest rotation is the same one


def test_scaled_rotation_is_rejected():
    with pytest.raises(ValidationError, match=r"rotation: not orthonormal \(max \|R\^T R - I\| = 0.0002"):
        Rigid3(np.eye(3) * 1.0001, np.zeros(3))


def test_sheared_rotation_is_rejected():
    m = np.eye(3)
    m[0, 1] = 0.01
    with pytest.raises(ValidationError, match="not orthonormal"):
        Rigid3(m, np.zeros(3))


def test_reflection_is_rejected():
    with pytest.raises(ValidationError, match=r"rotation: a reflection \(det = -1"):
        Rigid3(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValidationError, match=r"T rotation: a reflection"):
        Rigid3.from_matrix(np.diag([-1.0, 1.0, 1.0, 1.0]), name="T")


@pytest.mark.parametrize("rotation, translation, match", [
    (np.eye(3)[:2], np.zeros(3), r"rotation: expected shape \(3, 3\), got shape \(2, 3\)"),
    (np.eye(3), np.zeros(4), r"translation: expected shape \(3,\), got shape \(4,\)"),
    (np.full((3, 3), np.nan), np.zeros(3), "rotation: contains NaN or inf"),
    (np.eye(3), [0.0, np.inf, 0.0], "translation: contains NaN or inf"),
    (np.eye(3), ["a", "b", "c"], "translation: cannot convert"),
])
def test_bad_components_name_the_argument(rotation, translation, match):
    with pytest.raises(ValidationError, match=match):
        Rigid3(rotation, translation)


@pytest.mark.parametrize("matrix, match", [
    (np.eye(3), r"cam_from_world: expected shape \(4, 4\) or \(3, 4\), got \(3, 3\)"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "cam_from_world: last row"),
    (np.where(np.eye(4) > 0, np.nan, 0.0), "cam_from_world: contains NaN or inf"),
])
def test_bad_matrix_names_the_argument(matrix, match):
    with pytest.raises(ValidationError, match=match):
        Rigid3.from_matrix(matrix, name="cam_from_world")


def test_bad_quaternion_and_points():
    with pytest.raises(ValidationError, match="quaternion_wxyz: zero quaternion"):
        Rigid3.from_quaternion([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValidationError, match=r"quaternion_wxyz: expected shape \(4,\)"):
        Rigid3.from_quaternion([1.0, 0.0, 0.0])
    with pytest.raises(ValidationError, match="angle_y_rad: expected a finite angle"):
        Rigid3.from_euler_zyx(0.0, np.nan, 0.0)
    r = Rigid3.identity()
    with pytest.raises(ValidationError, match=r"points: expected shape \(N, 3\), got shape \(3,\)"):
        r.apply(np.zeros(3))
    with pytest.raises(ValidationError, match="points: 1 of 2 points have NaN or inf coordinates"):
        r.apply([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    with pytest.raises(ValidationError, match="vectors: .*NaN or inf"):
        r.apply_direction([[np.inf, 0.0, 0.0]])


# properties ---------------------------------------------------------------------------------
@given(rigids(), points)
def test_pose_times_inverse_is_identity(r, p):
    np.testing.assert_allclose((r @ r.inverse()).matrix(), np.eye(4), atol=1e-12)
    np.testing.assert_allclose((r.inverse() @ r).matrix(), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(r.inverse().apply(r.apply(p)), p, atol=1e-12)


@given(rigids(), rigids(), rigids())
def test_composition_is_associative(a, b, c):
    np.testing.assert_allclose(((a @ b) @ c).matrix(), (a @ (b @ c)).matrix(), atol=1e-12)


@given(quaternions())
def test_quaternion_round_trip(q):
    r = Rigid3.from_quaternion(q)
    q2 = r.quaternion_wxyz()
    assert q2[0] >= 0
    np.testing.assert_allclose(Rigid3.from_quaternion(q2).rotation, r.rotation, atol=1e-12)
    if abs(q[0]) > 1e-6:  # q and -q are the same rotation; w >= 0 picks one
        np.testing.assert_allclose(q2, np.sign(q[0]) * q, atol=1e-12)


@settings(max_examples=200)
@given(st.tuples(finite, finite, finite).map(np.array))
def test_rotvec_round_trip(v):
    r = Rigid3.from_rotvec(v)
    back = r.rotvec()
    assert np.linalg.norm(back) <= np.pi + 1e-12
    np.testing.assert_allclose(Rigid3.from_rotvec(back).rotation, r.rotation, atol=1e-12)
    angle = np.linalg.norm(v) % (2 * np.pi)
    if 1e-6 < angle < np.pi - 1e-6:  # unique rotation vector with angle in (0, pi)
        np.testing.assert_allclose(back, v / np.linalg.norm(v) * angle, atol=1e-9)


@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_euler_zyx_round_trip(z, y, x):
    r = Rigid3.from_euler_zyx(z, y, x)
    np.testing.assert_allclose(Rigid3.from_euler_zyx(*r.euler_zyx()).rotation, r.rotation, atol=1e-12)
    np.testing.assert_allclose(r.rotation, Rotation.from_euler("ZYX", [z, y, x]).as_matrix(), atol=1e-14)
