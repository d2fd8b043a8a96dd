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


def _collinear_quad(ct: float = 8.0) -> dict[str, float]:
    """CA_* values of a quadrotor in X with every rotor pushing along -z (FRD)."""
    v: dict[str, float] = {"CA_ROTOR_COUNT": 4}
    for i, (x, y, km) in enumerate([(0.2, 0.2, 0.05), (-0.2, -0.2, 0.05), (0.2, -0.2, -0.05),
                                    (-0.2, 0.2, -0.05)]):  # fmt: skip
        v.update({f"CA_ROTOR{i}_PX": x, f"CA_ROTOR{i}_PY": y, f"CA_ROTOR{i}_PZ": 0.0,
                  f"CA_ROTOR{i}_AX": 0.0, f"CA_ROTOR{i}_AY": 0.0, f"CA_ROTOR{i}_AZ": -1.0,
                  f"CA_ROTOR{i}_CT": ct, f"CA_ROTOR{i}_KM": km})  # fmt: skip
    return v


def test_thrust_is_normalised_per_axis_as_v1_14_does():
    """v1.14.3's updateControlAllocationMatrixScale: each thrust column of the mix by the mean
    absolute entry over the actuators acting on it, an axis none acts on by z's scale.  Its
    meaning: on a collinear vehicle a normalised z-thrust t puts every rotor at thrust
    fraction t (PX4's "thrust 0.5 is half thrust on each motor")."""
    quad = ControlAllocator(_collinear_quad(ct=8.0))
    mix = np.linalg.pinv(quad.E)
    assert quad.scale[5] == pytest.approx(np.abs(mix[:, 5]).mean(), rel=1e-12)
    assert quad.scale[3] == quad.scale[4] == quad.scale[5]  # no actuator acts on x, y
    for t in (0.1, 0.5, 0.9):
        x, hi, lo = quad.allocate(np.zeros(3), np.array([0.0, 0.0, -t]))
        np.testing.assert_allclose(x, t, rtol=1e-12)
    # the normalised mix: every thrust column has mean absolute entry 1 where it acts
    m = quad.mix
    assert np.abs(m[:, 5]).mean() == pytest.approx(1.0, rel=1e-12)


def test_hr01_hovers_inside_the_thrust_range_with_per_axis_scaling(hr01, alloc):
    """HR01's rotors are tilted: x and y get scales of their own, and the hover z-thrust is
    each rotor's thrust fraction at hover (well inside [0, 1]); the 2021 rule, one scale from
    the mean norm of the rotors' thrust rows, asked for 1.6 (and clipped)."""
    g = 9.80665
    _, f_n = alloc.normalise(np.zeros(3), flu_to_frd(np.array([0.0, 0.0, hr01.mass_kg * g])))
    x, hi, lo = alloc.allocate(np.zeros(3), f_n)
    assert 0.2 < -f_n[2] < 0.6 and not hi.any() and not lo.any()
    np.testing.assert_allclose(x, -f_n[2], rtol=1e-9)  # a symmetric star: all rotors alike
    mix = np.linalg.pinv(alloc.E)
    for axis in (3, 4, 5):
        col = np.abs(mix[:, axis])
        assert alloc.scale[axis] == pytest.approx(col[col > 1e-7].mean(), rel=1e-12)
    old = float(np.linalg.norm(mix[:, 3:6], axis=1).mean())
    assert hr01.mass_kg * g * old > 1.0  # the old rule: out of range
    # a lateral force keeps its newtons: E x returns the wrench asked for
    f = flu_to_frd(np.array([3.0, -2.0, hr01.mass_kg * g]))
    x, hi, lo = alloc.allocate(*alloc.normalise(np.zeros(3), f))
    np.testing.assert_allclose(alloc.E @ x, np.concatenate([np.zeros(3), f]), atol=0.05)


def test_outputs_are_clipped_and_saturation_is_reported(alloc):
    x, hi, lo = alloc.allocate(np.zeros(3), np.array([0.0, 0.0, -50.0]))  # far beyond full
    assert np.all(x <= 1.0) and hi.any()
    pos, neg = alloc.saturation(hi, lo)
    assert pos.any() or neg.any()
    assert alloc.output(np.array([0.25]))[0] == pytest.approx(0.5)  # THR_MDL_FAC 1: sqrt


# --- the kernels against the independent NumPy copy (tests/reference/px4_inner_numpy.py) ---


def _random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


@pytest.fixture(scope="module")
def tuned_loop(hr01):
    from mavlink_bridge.px4.inner_loop import InnerLoop, tuned_gains

    values = airframe_values(hr01)
    att, rate = tuned_gains(values, hr01.inertia_kg_m2)
    return lambda: InnerLoop(values, hr01.max_speed_hz, att, rate)


def test_attitude_kernel_matches_the_numpy_law_everywhere():
    from tests.reference.px4_inner_numpy import attitude_rates

    rng = np.random.default_rng(11)
    att = AttitudeControl(AttitudeGains())
    cases = [(_random_quat(rng), _random_quat(rng), rng.normal(0, 2)) for _ in range(300)]
    q0 = np.array([1.0, 0, 0, 0])
    flip = quat_from_axis_angle(X, math.pi)  # thrust axes opposite: the full-attitude branch
    cases += [(q0, flip, 0.0), (q0, quat_mul(quat_from_axis_angle(Z, 0.7), flip), 0.3)]
    cases += [(q0, 3.0 * _random_quat(rng), 0.0)]  # an unnormalised setpoint is normalised
    big = 0
    for q, q_sp, ff in cases:
        got = att.update(q, q_sp, ff)
        want = attitude_rates(q, q_sp, att.k, att.yaw_w, att.limit, ff)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        big += bool(np.any(np.abs(want) >= att.limit))
    assert 20 < big < len(cases)  # the rate limits were exercised, not only met


def test_rate_kernel_matches_the_numpy_law_through_saturation_and_landing():
    from tests.reference.px4_inner_numpy import RateControl as Ref

    rng = np.random.default_rng(12)
    gains = RateGains(p=(0.3, 0.25, 0.2), i=(0.6, 0.5, 0.1), d=(0.005, 0.004, 0.001),
                      ff=(0.01, 0.02, 0.03), int_lim=(0.3, 0.2, 0.1), k=(1.5, 0.8, 1.0))  # fmt: skip
    rc = RateControl(gains)
    kp, ki, kd = (np.array(gains.k) * np.array(x) for x in (gains.p, gains.i, gains.d))
    ref = Ref(kp, ki, kd, np.array(gains.ff), np.array(gains.int_lim), gains.d_cutoff_hz,
              gains.gyro_cutoff_hz)  # fmt: skip
    clamped = 0
    for k in range(2000):
        rate = rng.normal(0, 3, 3)
        sp = rate + rng.normal(1.5 if k < 1000 else -1.5, 3, 3)  # biased; some beyond 400 deg/s
        pos, neg = rng.random(3) < 0.2, rng.random(3) < 0.2
        landed = k % 97 == 0
        got = rc.update(rate, sp, 0.002, landed, pos, neg)
        want = ref.update(rate, sp, 0.002, landed, pos, neg)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(rc.integral, ref.integral, rtol=1e-12, atol=1e-15)
        clamped += int(np.sum(np.abs(ref.integral) == np.array(gains.int_lim)))
    assert clamped > 100  # the integral limits were reached


def test_inner_loop_kernel_matches_the_numpy_chain_with_clipping(hr01, tuned_loop):
    from tests.reference.px4_inner_numpy import InnerLoop as Ref

    rng = np.random.default_rng(13)
    loop = tuned_loop()
    ref = Ref(loop)
    m_g = hr01.mass_kg * 9.80665
    clipped = 0
    for k in range(1500):
        near = k % 2 == 0  # half of them small errors: unclipped allocations
        q, rates = _random_quat(rng), rng.normal(0, 0.05 if near else 2, 3)
        thrust = np.array([*rng.normal(0, 0.2 * m_g, 2), -rng.uniform(0.2, 2.0) * m_g])
        if near:
            thrust = np.array([0.0, 0.0, -m_g])
        _, thrust_n = loop.alloc.normalise(np.zeros(3), thrust)
        if k % 3 == 2:  # body-rate setpoints
            rates_sp = rates + rng.normal(0, 0.05 if near else 5, 3)
            loop.set_rates(rates_sp, thrust_n)
            want = ref.update(q, rates, 0.002, False, None, rates_sp, 0.0, thrust_n)
        else:
            axis = rng.normal(size=3)
            small = quat_mul(q, quat_from_axis_angle(axis / np.linalg.norm(axis), 0.01))
            q_sp, ff = (small, 0.0) if near else (_random_quat(rng), rng.normal(0, 0.5))
            loop.set_attitude(q_sp, thrust_n, ff)
            want = ref.update(q, rates, 0.002, k % 50 == 0, q_sp, None, ff, thrust_n)
        got = loop.update(q, rates, 0.002, landed=k % 50 == 0 and k % 3 != 2)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-6)
        np.testing.assert_array_equal(loop.sat[:3] != 0, ref.sat[0])
        np.testing.assert_array_equal(loop.sat[3:] != 0, ref.sat[1])
        clipped += int(ref.sat[0].any() or ref.sat[1].any())
    assert 100 < clipped < 1500  # both clipped and unclipped allocations were compared


@pytest.mark.parametrize("aero", [False, True])
def test_fly_is_the_python_loop_of_update_and_step(hr01, tuned_loop, aero):
    """One kernel call per period flies what a Python loop of InnerLoop.update and
    Simulator.step flies, to the last bit (the same kernels in the same order), through a
    take-off from the ground, wind and a phase that does not start a period."""
    from dynamics.frames import q_enu_flu_to_ned_frd
    from dynamics.motors import MotorConfig
    from dynamics.simulator import Simulator, SimulatorConfig
    from dynamics.state import State
    from dynamics.wind import WindConfig

    cfg = SimulatorConfig(dt_s=1e-3, motors=MotorConfig(lag=True, saturate=True), ground=True,
                          aero=aero, wind=WindConfig((2.0, -1.0, 0.0) if aero else (0.0, 0.0, 0.0),
                                                    "light" if aero else "none"),
                          engine="compiled")  # fmt: skip
    sims = [Simulator(hr01, cfg, rng=np.random.default_rng(5)) for _ in range(2)]
    for s in sims:
        s.reset(State.at_rest(np.zeros(3), np.array([1.0, 0, 0, 0])))
    loops = [tuned_loop(), tuned_loop()]
    a, b = loops
    _, up = a.alloc.normalise(np.zeros(3), np.array([0.0, 0.0, -1.3 * hr01.mass_kg * 9.80665]))
    tilt = quat_from_axis_angle(np.array([1.0, 1.0, 0.0]) / math.sqrt(2), 0.2)
    i = 3  # the inner loop's phase: starts mid-period
    for period in range(300):
        q_sp = tilt if period > 100 else np.array([1.0, 0, 0, 0])
        for lp in loops:
            lp.set_attitude(q_sp, up, 0.2)
        a.fly(sims[0], 10, i, 2, 0.002)
        for j in range(10):
            if (i + j) % 2 == 0:
                s = sims[1].state
                b.update(q_enu_flu_to_ned_frd(s.q_WB), flu_to_frd(s.w_B), 0.002, sims[1].on_ground)
            sims[1].step(b.u_hold)
        i += 10
    assert not sims[0].on_ground and sims[0].q[2] > 1.0  # it took off and flew
    np.testing.assert_array_equal(sims[0].q, sims[1].q)
    np.testing.assert_array_equal(sims[0].v, sims[1].v)
    np.testing.assert_array_equal(a.rate.state, b.rate.state)
    np.testing.assert_array_equal(sims[0].u_applied_hz2, sims[1].u_applied_hz2)
    assert sims[0].t_s == sims[1].t_s
