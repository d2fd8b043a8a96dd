"""PX4's inner loop (attitude, rate, allocation, thrust model) as pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.allocation import Allocation
from dynamics.frames import flu_to_frd, quat_from_axis_angle, quat_mul
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.inner_loop import (
    AttitudeControl,
    AttitudeGains,
    ControlAllocator,
    RateControl,
    RateGains,
)

X, Y, Z = np.eye(3)


def test_attitude_control_rates_point_along_the_error_with_prs_gains():
    att = AttitudeControl(AttitudeGains())
    q = np.array([1.0, 0, 0, 0])
    assert np.allclose(att.update(q, q), 0.0)
    small = math.radians(2.0)
    r = att.update(q, quat_from_axis_angle(X, small))
    assert r[0] == pytest.approx(6.5 * 2 * math.sin(small / 2), rel=1e-9) and abs(r[1]) < 1e-12
    r = att.update(q, quat_from_axis_angle(Y, -small))
    assert r[1] == pytest.approx(-6.5 * 2 * math.sin(small / 2), rel=1e-9)
    # yaw: the error is scaled by the weight and the gain divided by it: yaw_p for small angles
    r = att.update(q, quat_from_axis_angle(Z, small))
    assert r[2] == pytest.approx(2.8 * small, rel=1e-3) and abs(r[0]) < 1e-12
    # big errors hit MC_*RATE_MAX
    r = att.update(q, quat_from_axis_angle(X, 2.0))
    assert r[0] == pytest.approx(math.radians(220.0))


def test_tilt_comes_before_yaw():
    att = AttitudeControl(AttitudeGains())
    q = np.array([1.0, 0, 0, 0])
    tilt = quat_from_axis_angle(X, 0.1)
    both = quat_mul(quat_from_axis_angle(Z, 1.5), tilt)  # a large yaw error on top of the tilt
    r_tilt, r_both = att.update(q, tilt), att.update(q, both)
    # the roll/pitch demand keeps (nearly) its size; the yaw share is reduced by the weight
    assert np.linalg.norm(r_both[:2]) == pytest.approx(np.linalg.norm(r_tilt[:2]), rel=0.05)
    assert abs(r_both[2]) < 2.8 * 1.5 * 1.01


def test_rate_control_pid_integral_limit_and_saturation_hold():
    rc = RateControl(RateGains())
    dt = 0.002
    t = rc.update(np.zeros(3), np.array([1.0, 0, 0]), dt)
    assert t[0] == pytest.approx(0.15)  # P only on the first step (the integral starts at 0)
    for _ in range(5000):  # 10 s of a constant 1 rad/s error
        rc.update(np.zeros(3), np.array([1.0, -1.0, 0.5]), dt)
    assert rc.integral == pytest.approx([0.3, -0.3, 0.3])  # MC_*R_INT_LIM
    rc.reset()
    sat = np.array([True, False, False])
    for _ in range(100):
        rc.update(np.zeros(3), np.array([1.0, 1.0, 0]), dt, saturated_positive=sat)
    assert rc.integral[0] == 0.0 and rc.integral[1] > 0.0  # held in the saturated direction
    rc.reset()
    rc.update(np.zeros(3), np.zeros(3), dt, landed=True)
    rc.update(np.zeros(3), np.ones(3), dt, landed=True)
    assert np.all(rc.integral == 0.0)  # no integration on the ground
    # the derivative acts on the measured rate's change: a rising roll rate brakes
    rc.reset()
    rc.update(np.zeros(3), np.zeros(3), dt)
    t = rc.update(np.array([0.01, 0, 0]), np.zeros(3), dt)
    assert t[0] < -0.15 * 0.01  # P plus a D term of the same sign


@pytest.fixture(scope="module")
def alloc(hr01):
    return ControlAllocator(airframe_values(hr01))


def test_allocation_inverts_the_effectiveness_and_recovers_our_hover(hr01, alloc):
    g = 9.80665
    ours = Allocation(hr01)
    u_hover = ours.hover_u(hr01.mass_kg, g)
    # the hover wrench in FRD: thrust up (-z), no torque
    tau_n, f_n = alloc.normalise(np.zeros(3), flu_to_frd(np.array([0.0, 0.0, hr01.mass_kg * g])))
    x, hi, lo = alloc.allocate(tau_n, f_n)
    assert not hi.any() and not lo.any()
    u_max = np.array([r.max_u_hz2 for r in hr01.rotors])
    np.testing.assert_allclose(x * u_max, u_hover, rtol=2e-3)  # within the 1e-3 zeroing
    # through the thrust model: the motor speed of our own hover solution
    w = alloc.output(x) * np.array([r.max_speed_hz for r in hr01.rotors])
    np.testing.assert_allclose(w**2, u_hover, rtol=2e-3)
    # a feasible random wrench is met: E x = [tau; f]
    rng = np.random.default_rng(3)
    for _ in range(20):
        tau = rng.normal(0, 0.3, 3)
        f = flu_to_frd(np.array([*rng.normal(0, 3, 2), hr01.mass_kg * g]))
        x, hi, lo = alloc.allocate(*alloc.normalise(tau, f))
        if hi.any() or lo.any():
            continue
        np.testing.assert_allclose(alloc.E @ x, np.concatenate([tau, f]), atol=0.05)


def test_outputs_are_clipped_and_saturation_is_reported(alloc):
    x, hi, lo = alloc.allocate(np.zeros(3), np.array([0.0, 0.0, -50.0]))  # far beyond full
    assert np.all(x <= 1.0) and hi.any()
    pos, neg = alloc.saturation(hi, lo)
    assert pos.any() or neg.any()
    assert alloc.output(np.array([0.25]))[0] == pytest.approx(0.5)  # THR_MDL_FAC 1: sqrt
