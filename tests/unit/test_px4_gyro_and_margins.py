"""PX4 v1.14's gyro filters and rate gain K in the emulated inner loop; the loop's stability
margins and HR01's gains inside PX4's ranges."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.polynomial import polynomial as poly

from mavlink_bridge.px4 import kernels as kern
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.inner_loop import (
    ATTITUDE_P_MAX,
    RATE_P_MAX,
    ROLLRATE_D_MAX,
    RateControl,
    RateGains,
    tuned_gains,
)
from mavlink_bridge.px4.margins import AxisLoops, hr01_motor_tau_s, inner_loop_margins
from mavlink_bridge.px4.param_files import margins_report, px4_param_table

FS = 500.0  # the inner loop's rate (IMU_GYRO_RATEMAX of the files)


def _sine_gain(fc: float, f: float, fs: float = FS) -> float:
    """The kernel's gyro low-pass' steady amplitude for a sine of ``f`` Hz."""
    state = np.zeros(kern.RATE_STATE)
    n = int(fs * 4)
    t = np.arange(n) / fs
    out = np.empty(n)
    for k in range(n):
        x = math.sin(2 * math.pi * f * t[k])
        out[k] = kern.gyro_lowpass(np.array([x, 0.0, 0.0]), 1.0 / fs, fc, state)[0]
        state[9] = 1.0  # past the first sample, as rate_torque marks it
    # the amplitude by least squares on sin and cos over the settled second half (the samples'
    # own maximum misses the peak between them)
    tt, yy = t[n // 2 :], out[n // 2 :]
    basis = np.column_stack([np.sin(2 * math.pi * f * tt), np.cos(2 * math.pi * f * tt)])
    c = np.linalg.lstsq(basis, yy, rcond=None)[0]
    return float(np.hypot(*c))


def test_the_gyro_low_pass_is_a_second_order_butterworth():
    # a Butterworth's magnitude is 1 / sqrt(1 + (w'/wc')^4), the frequencies pre-warped by the
    # bilinear transform (tan(pi f / fs)): -3 dB at the cut-off, -12 dB an octave above
    def want(f, fc=40.0):
        r = math.tan(math.pi * f / FS) / math.tan(math.pi * fc / FS)
        return 1.0 / math.sqrt(1.0 + r**4)

    for f in (5.0, 40.0, 80.0, 150.0):
        assert _sine_gain(40.0, f) == pytest.approx(want(f), rel=2e-3), f
    assert _sine_gain(40.0, 40.0) == pytest.approx(1 / math.sqrt(2), rel=2e-3)
    # a steady rate passes as it is from the first sample (the filter resets to it)
    state = np.zeros(kern.RATE_STATE)
    first = kern.gyro_lowpass(np.array([0.3, -1.2, 2.0]), 1.0 / FS, 40.0, state)
    np.testing.assert_allclose(first, [0.3, -1.2, 2.0], rtol=1e-12)
    # no filter at 0 Hz or at half the sample rate and past it, as PX4 disables it there
    assert _sine_gain(0.0, 150.0) == pytest.approx(1.0, abs=1e-9)
    assert _sine_gain(250.0, 150.0) == pytest.approx(1.0, abs=1e-9)


def test_the_rate_loop_acts_on_the_filtered_gyro_and_differentiates_the_raw_one():
    # a 150 Hz ripple on the gyro: P sees it through the low-pass, attenuated about 0.08;
    # the derivative is of the raw rate, filtered only by IMU_DGYRO_CUTOFF
    g = RateGains(p=(0.2, 0.2, 0.2), i=(0.0, 0.0, 0.0), d=(0.0, 0.0, 0.0))
    rc = RateControl(g)
    t = np.arange(2000) / FS
    out = np.array(
        [rc.update(np.array([math.sin(2 * math.pi * 150.0 * tk), 0, 0]), np.zeros(3), 1 / FS)[0]
         for tk in t]
    )  # fmt: skip
    basis = np.column_stack([np.sin(2 * math.pi * 150.0 * t), np.cos(2 * math.pi * 150.0 * t)])
    c = np.linalg.lstsq(basis[1000:], out[1000:] / -0.2, rcond=None)[0]
    assert np.hypot(*c) == pytest.approx(_sine_gain(40.0, 150.0), rel=1e-6)
    assert np.hypot(*c) < 0.1
    # D only: a unit ramp of the rate (1 rad/s per s) gives D x 1 once the filter settled,
    # whatever IMU_GYRO_CUTOFF is
    for cutoff in (0.0, 40.0):
        rc = RateControl(replace(g, p=(0.0,) * 3, d=(0.01, 0.0, 0.0), gyro_cutoff_hz=cutoff))
        for k in range(500):
            torque = rc.update(np.array([k / FS, 0.0, 0.0]), np.zeros(3), 1.0 / FS)
        assert torque[0] == pytest.approx(-0.01, rel=1e-6)


def test_k_multiplies_p_i_and_d_but_not_the_feed_forward():
    base = RateGains(p=(0.1, 0.2, 0.3), i=(0.4, 0.5, 0.6), d=(0.001, 0.002, 0.0),
                     ff=(0.05, 0.05, 0.05), gyro_cutoff_hz=0.0)  # fmt: skip
    scaled = replace(base, k=(2.0, 0.5, 3.0))
    rate, sp = np.array([0.1, -0.2, 0.3]), np.array([1.0, 1.0, -1.0])
    a, b = RateControl(base), RateControl(scaled)
    ta, tb = a.update(rate, sp, 0.002), b.update(rate, sp, 0.002)
    ff = np.array(base.ff) * sp
    np.testing.assert_allclose(tb - ff, np.array(scaled.k) * (ta - ff), rtol=1e-12)
    np.testing.assert_allclose(b.integral, np.array(scaled.k) * a.integral, rtol=1e-12)


def _rate_loop_polynomials(x: AxisLoops) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the rate loop (module :mod:`.margins`) as polynomials
    in s (rising powers), the held command's half-period delay by its first Pade form."""
    wg, wd, h = 2 * math.pi * x.gyro_cutoff_hz, 2 * math.pi * x.d_cutoff_hz, x.period_s / 2
    ng, dg = [wg**2], [wg**2, math.sqrt(2) * wg, 1.0]
    nd, dd = [wd], [wd, 1.0]
    npade, dpade = [1.0, -h / 2], [1.0, h / 2]
    c = poly.polyadd(
        poly.polymul(poly.polymul([x.ki, x.kp], ng), dd), poly.polymul(poly.polymul([0, 0, x.kd], nd), dg)
    )
    num = poly.polymul(c, npade)
    den = poly.polymul(poly.polymul(poly.polymul([0.0, 1.0], dg), dd), dpade)
    den = poly.polymul(den, poly.polymul([1.0, x.motor_tau_s], [0.0, x.torque_scale * x.inertia_kg_m2]))
    return num, den


def test_the_gain_margin_is_where_the_closed_rate_loop_turns_unstable(hr01):
    # independent of the frequency grid: the closed loop's poles (roots of den + k num) cross
    # into the right half-plane at k = the gain margin, at the phase-crossover frequency
    values = airframe_values(hr01)
    att, rate = tuned_gains(values, hr01.inertia_kg_m2)
    tau = hr01_motor_tau_s(hr01)
    got = inner_loop_margins(values, hr01.inertia_kg_m2, att, rate, tau, FS)
    from mavlink_bridge.px4.inner_loop import ControlAllocator

    scale = ControlAllocator(values).scale
    kp, ki, kd = rate.effective
    for a, axis in enumerate(("roll", "pitch", "yaw")):
        m = got[axis]["rate"]
        x = AxisLoops(kp[a], ki[a], kd[a], 1.0, float(np.diag(hr01.inertia_kg_m2)[a]),
                      float(scale[a]), tau, 1 / FS, rate.gyro_cutoff_hz, rate.d_cutoff_hz)  # fmt: skip
        num, den = _rate_loop_polynomials(x)
        k_gm = 10 ** (m.gain_margin_db / 20)

        def most_unstable(k, num=num, den=den):
            return max(np.roots(poly.polyadd(den, k * num)[::-1]), key=lambda r: r.real)

        assert most_unstable(0.95 * k_gm).real < 0 < most_unstable(1.05 * k_gm).real, axis
        # Pade's phase is within a degree of the delay's below 300 rad/s
        assert abs(most_unstable(k_gm).imag) == pytest.approx(m.phase_crossover_rad_s, rel=0.03)
        # at the crossover |L| = 1 and the phase is the margin's
        s = np.array([1j * m.crossover_rad_s])
        assert abs(x.rate_open(s)[0]) == pytest.approx(1.0, rel=1e-3)
        assert 180 + math.degrees(np.angle(x.rate_open(s)[0])) == pytest.approx(
            m.phase_margin_deg, abs=0.1
        )


def test_hr01_s_gains_are_inside_px4_s_ranges_with_margins(hr01):
    table = px4_param_table(hr01, 100.0, 10.0)
    for a, name in enumerate(("ROLL", "PITCH", "YAW")):
        assert 0 < table[f"MC_{name}_P"] <= ATTITUDE_P_MAX[a]
        assert 0.01 <= table[f"MC_{name}RATE_P"] <= RATE_P_MAX[a]
        assert 0.01 <= table[f"MC_{name}RATE_K"] <= 5.0
    assert table["MC_ROLLRATE_D"] <= ROLLRATE_D_MAX
    assert (table["IMU_GYRO_CUTOFF"], table["IMU_DGYRO_CUTOFF"]) == (40.0, 30.0)  # v1.14's
    # the effective rate gain is the design's, whichever way K and P share it
    values = airframe_values(hr01)
    att, rate = tuned_gains(values, hr01.inertia_kg_m2)
    from mavlink_bridge.px4.inner_loop import ControlAllocator

    want = np.array([60.0, 60.0, 30.0]) * np.diag(hr01.inertia_kg_m2)
    np.testing.assert_allclose(rate.effective[0], want * ControlAllocator(values).scale[:3])
    # the margins usually asked of a flight controller: 45 deg and 6 dB on every loop
    got = inner_loop_margins(values, hr01.inertia_kg_m2, att, rate, hr01_motor_tau_s(hr01), FS)
    for axis, loops in got.items():
        for loop, m in loops.items():
            assert m.phase_margin_deg > 45 and m.gain_margin_db > 6, (axis, loop, m)
    # the filters cost phase: without them the rate loops have more
    bare = replace(rate, gyro_cutoff_hz=0.0, d_cutoff_hz=0.0)
    plain = inner_loop_margins(values, hr01.inertia_kg_m2, att, bare, hr01_motor_tau_s(hr01), FS)
    for axis in got:
        assert plain[axis]["rate"].phase_margin_deg > got[axis]["rate"].phase_margin_deg + 5
    lines = margins_report(table, hr01)
    assert [x.split(":")[0] for x in lines] == ["roll", "pitch", "yaw"]
    assert "phase margin" in lines[0] and "gain margin" in lines[0]


def test_the_attitude_setpoint_leads_by_the_rate_over_px4_s_gain(hr01):
    # PX4's proportional attitude law asks for P x error: a setpoint rotated on by w / P makes
    # it ask for w when the vehicle is at the controller's attitude
    from dynamics.frames import quat_angle_rad
    from flightstack.runtime.setpoints import AttitudePath
    from mavlink_bridge.px4.inner_loop import AttitudeControl

    path = AttitudePath(hr01)
    att, _ = tuned_gains(airframe_values(hr01), hr01.inertia_kg_m2)
    np.testing.assert_allclose(path.lead_s, 1 / np.array([att.roll_p, att.pitch_p, att.yaw_p]))
    q = np.array([math.cos(0.2), 0.0, 0.0, math.sin(0.2)])  # yawed 23 deg (ENU/FLU)
    assert np.array_equal(path.lead(q, np.zeros(3)), q)
    w = np.array([0.3, -0.2, 0.0])  # roll and pitch rates, FLU
    led = path.lead(q, w)
    assert quat_angle_rad(led, q) == pytest.approx(np.linalg.norm(w / 12.0), rel=1e-9)
    # PX4's law (FRD, NED) at the controller's attitude asks for the rate w (FLU -> FRD)
    from dynamics.frames import flu_to_frd, q_enu_flu_to_ned_frd

    rates = AttitudeControl(att).update(q_enu_flu_to_ned_frd(q), q_enu_flu_to_ned_frd(led))
    np.testing.assert_allclose(rates, flu_to_frd(w), rtol=2e-3, atol=1e-5)
    assert not AttitudePath(hr01, lead=False).lead_s.any()
