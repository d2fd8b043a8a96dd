"""Every convention change round-trips; the SPEC quaternion formula agrees with rotation algebra."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dynamics import frames as fr

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3).map(np.array)
quat = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
# ENU -> NED as a rotation of world axes, FLU -> FRD of body axes (both proper rotations)
R_NED_ENU = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
R_FRD_FLU = np.diag([1.0, -1, -1])


@settings(max_examples=200)
@given(vec3)
def test_vector_maps_are_involutions(v):
    np.testing.assert_allclose(fr.ned_to_enu(fr.enu_to_ned(v)), v)
    np.testing.assert_allclose(fr.frd_to_flu(fr.flu_to_frd(v)), v)
    np.testing.assert_allclose(fr.enu_to_ned(v), R_NED_ENU @ v)


@settings(max_examples=200)
@given(quat)
def test_spec_quaternion_formula_is_the_frame_change(q):
    R_enu_flu = fr.quat_to_rot(q)
    R_ned_frd = R_NED_ENU @ R_enu_flu @ R_FRD_FLU.T
    q_ned = fr.q_enu_flu_to_ned_frd(q)
    np.testing.assert_allclose(np.linalg.norm(q_ned), 1.0, atol=1e-12)
    np.testing.assert_allclose(fr.quat_to_rot(q_ned), R_ned_frd, atol=1e-12)
    np.testing.assert_allclose(fr.q_ned_frd_to_enu_flu(q_ned), q, atol=1e-12)


@settings(max_examples=200)
@given(st.floats(-math.pi, math.pi))
def test_yaw_conversion_matches_the_quaternion_map(yaw):
    q = fr.quat_from_euler_zyx(np.array([0.0, 0.0, yaw]))
    yaw_ned = fr.euler_zyx_from_quat(fr.q_enu_flu_to_ned_frd(q))[2]
    assert abs(fr.wrap_angle_rad(yaw_ned - fr.yaw_enu_to_ned_rad(yaw))) < 1e-9
    assert abs(fr.wrap_angle_rad(fr.yaw_ned_to_enu_rad(fr.yaw_enu_to_ned_rad(yaw)) - yaw)) < 1e-9


@settings(max_examples=200)
@given(quat)
def test_storage_order_and_scipy_cross_check(q):
    np.testing.assert_allclose(fr.xyzw_to_wxyz(fr.wxyz_to_xyzw(q)), q)
    R_scipy = Rotation.from_quat(fr.wxyz_to_xyzw(q)).as_matrix()
    np.testing.assert_allclose(fr.quat_to_rot(q), R_scipy, atol=1e-12)
    q2 = fr.rot_to_quat(R_scipy)
    assert fr.quat_angle_rad(q2, q) < 1e-6


@settings(max_examples=200)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_zyx_round_trip_and_scipy(phi, theta, psi):
    rpy = np.array([phi, theta, psi])
    R = fr.rot_from_euler_zyx(rpy)
    np.testing.assert_allclose(
        R, Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(fr.euler_zyx_from_rot(R), rpy, atol=1e-7)
    np.testing.assert_allclose(fr.quat_to_rot(fr.quat_from_euler_zyx(rpy)), R, atol=1e-12)


@settings(max_examples=50)
@given(st.lists(quat, min_size=1, max_size=20))
def test_vectorised_euler_matches_the_scalar_one(qs):
    arr = np.array(qs)
    np.testing.assert_allclose(
        fr.euler_zyx_from_quats(arr), [fr.euler_zyx_from_quat(q) for q in qs], atol=1e-9
    )


@settings(max_examples=100)
@given(quat, quat)
def test_quaternion_product_is_rotation_composition(p, q):
    np.testing.assert_allclose(
        fr.quat_to_rot(fr.quat_mul(p, q)), fr.quat_to_rot(p) @ fr.quat_to_rot(q), atol=1e-12
    )
    np.testing.assert_allclose(fr.quat_mul(q, fr.quat_conj(q)), [1, 0, 0, 0], atol=1e-12)


def test_double_cover_distance_and_wrap():
    q = fr.quat_from_axis_angle(np.array([0, 0, 1.0]), 0.3)
    assert fr.quat_angle_rad(q, -q) < 1e-7  # acos near 1: ~sqrt(eps) resolution
    assert abs(fr.quat_angle_rad(q, np.array([1.0, 0, 0, 0])) - 0.3) < 1e-12
    assert fr.wrap_angle_rad(-math.pi) == math.pi
    assert abs(fr.wrap_angle_rad(3 * math.pi / 2) + math.pi / 2) < 1e-12


@given(vec3, vec3)
def test_skew_vee_and_cross(a, b):
    np.testing.assert_allclose(fr.skew(a) @ b, np.cross(a, b), atol=1e-6)
    np.testing.assert_allclose(fr.cross(a, b), np.cross(a, b), atol=1e-6)
    np.testing.assert_allclose(fr.vee(fr.skew(a)), a)


def test_mirroring_the_body_frame_swaps_motor_handedness(hr01):
    """A rotor's spin vector keeps its physical direction; its sign about body z flips."""
    for r in hr01.rotors:
        spin_sign_about_axis = 1 if r.turning_direction == "ccw" else -1
        spin_flu = spin_sign_about_axis * r.axis
        sign_z_flu = int(np.sign(spin_flu[2]))
        spin_frd = fr.flu_to_frd(spin_flu)
        assert int(np.sign(spin_frd[2])) == fr.spin_sign_flu_to_frd(sign_z_flu)
        # the reaction torque is the same physical vector in both frames
        tau_flu = r.torque_coeff_nm_per_hz2 * r.axis
        np.testing.assert_allclose(
            fr.flu_to_frd(tau_flu), r.torque_coeff_nm_per_hz2 * fr.flu_to_frd(r.axis)
        )
        assert np.dot(tau_flu, spin_flu) < 0  # drag opposes spin
