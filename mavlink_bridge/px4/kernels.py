"""Compiled kernels of PX4's inner loop (Numba): the one implementation the classes of
:mod:`mavlink_bridge.px4.inner_loop` call, and the loop that runs it between the physics steps.

The classes keep the protocol, the parameters and the docs (what each stage follows in PX4);
these functions hold the arithmetic:

* :func:`attitude_rates` - ``AttitudeControl.update``;
* :func:`rate_torque` - ``RateControl.update`` (its state in one array, :data:`RATE_STATE`);
* :func:`allocate`, :func:`saturation` and :func:`thrust_output` - the same methods of
  ``ControlAllocator``;
* :func:`inner_update` - ``InnerLoop.update``: the three in a row, rotor commands [Hz^2];
* :func:`inner_plant_steps` - ``n`` physics steps of the compiled plant
  (:func:`dynamics.kernels.plant_step`) with the inner loop run every ``every`` steps from the
  plant's own state, as the simulated vehicle and the in-process PX4 path fly it: one call per
  control period instead of a Python loop over the physics steps.

A test holds every kernel to an independent NumPy copy of the laws
(``tests/reference/px4_inner_numpy.py``) at random inputs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from dynamics.kernels import plant_step
from dynamics.kernels import qmul as _qmul

Vec = NDArray[Any]

RATE_I_FACTOR_RAD_S = math.radians(400.0)  # rate_control.cpp: integrator shrinks for big errors
SQRT1_2 = math.sqrt(0.5)

# the rate controller's state vector: integral (3), last raw gyro rate (3), filtered angular
# acceleration (3), whether a last rate exists (1), the gyro low-pass' two delay elements (3 each)
RATE_STATE = 16
# the setpoint vector: mode (0 attitude, 1 body rates), q_sp [w, x, y, z] (4), rates_sp (3),
# yaw-rate feed-forward, thrust (3)
SETPOINT = 12
# the gains vector: attitude k (3), yaw weight, rate limits (3), rate P, I, D, FF (3 each),
# integral limits (3), derivative cut-off [Hz], THR_MDL_FAC, gyro low-pass cut-off [Hz]
GAINS = 25


@njit(cache=True)
def _z_axis(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The body z axis in the world frame, for the body -> world quaternion ``q``."""
    return 2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z


@njit(cache=True)
def _quat_between(
    ax: float, ay: float, az: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    """The shortest rotation taking unit vector ``a`` to unit vector ``b``."""
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    qw = 1.0 + (ax * bx + ay * by + az * bz)
    n = math.sqrt(qw * qw + cx * cx + cy * cy + cz * cz)
    if n < 1e-9:  # opposite: any perpendicular axis (a x X, else a x Y)
        px, py, pz = 0.0, az, -ay
        if math.sqrt(py * py + pz * pz) < 1e-6:
            px, py, pz = -az, 0.0, ax
        m = math.sqrt(px * px + py * py + pz * pz)
        return 0.0, px / m, py / m, pz / m
    return qw / n, cx / n, cy / n, cz / n


@njit(cache=True)
def attitude_rates(q: Vec, q_sp: Vec, k: Vec, yaw_w: float, limit: Vec, yawspeed_ff: float) -> Vec:
    """Body-rate setpoint [rad/s, FRD] from attitude ``q`` and setpoint ``q_sp`` (body -> NED,
    ``[w, x, y, z]``): tilt first, the yaw error scaled by ``yaw_w``, ``2 imag(q^-1 q_d)``
    times ``k`` (canonical sign), plus the world yaw axis times the feed-forward, limited."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    n = math.sqrt(q_sp[0] * q_sp[0] + q_sp[1] * q_sp[1] + q_sp[2] * q_sp[2] + q_sp[3] * q_sp[3])
    dw, dx, dy, dz = q_sp[0] / n, q_sp[1] / n, q_sp[2] / n, q_sp[3] / n
    ex, ey, ez = _z_axis(qw, qx, qy, qz)
    fx, fy, fz = _z_axis(dw, dx, dy, dz)
    rw, rx, ry, rz = _quat_between(ex, ey, ez, fx, fy, fz)
    if abs(rx) > 1 - 1e-5 or abs(ry) > 1 - 1e-5:
        rw, rx, ry, rz = dw, dx, dy, dz  # thrust axes opposite: full attitude control
    else:
        rw, rx, ry, rz = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)  # tilt correction applied to q
    yw_, yx, yy, yz = _qmul(rw, -rx, -ry, -rz, dw, dx, dy, dz)
    if yw_ < 0.0:
        yw_, yz = -yw_, -yz
    c = min(max(yw_, -1.0), 1.0)
    s = min(max(yz, -1.0), 1.0)
    dw, dx, dy, dz = _qmul(
        rw, rx, ry, rz, math.cos(yaw_w * math.acos(c)), 0.0, 0.0, math.sin(yaw_w * math.asin(s))
    )
    ew, ex, ey, ez = _qmul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
    if ew < 0.0:
        ex, ey, ez = -ex, -ey, -ez
    out = np.empty(3)
    out[0], out[1], out[2] = 2.0 * ex * k[0], 2.0 * ey * k[1], 2.0 * ez * k[2]
    if yawspeed_ff != 0.0:
        zx, zy, zz = _z_axis(qw, -qx, -qy, -qz)
        out[0] += zx * yawspeed_ff
        out[1] += zy * yawspeed_ff
        out[2] += zz * yawspeed_ff
    for i in range(3):
        out[i] = min(max(out[i], -limit[i]), limit[i])
    return out


@njit(cache=True)
def butterworth2(fs: float, fc: float) -> tuple[float, float, float, float, float]:
    """``(b0, b1, b2, a1, a2)`` of PX4's ``LowPassFilter2p::set_cutoff_frequency``: the
    second-order Butterworth low-pass of cut-off ``fc`` at sample rate ``fs`` (the bilinear
    transform, pre-warped); ``(1, 0, 0, 0, 0)``, no filter, at a cut-off of 0 or of half the
    sample rate and more, as PX4 disables it there."""
    if fs <= 0.0 or fc <= 0.0 or fc >= fs / 2.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    ohm = math.tan(math.pi / (fs / max(fc, fs * 0.001)))
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    return b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, a2


@njit(cache=True)
def gyro_lowpass(rate: Vec, dt: float, fc: float, state: Vec) -> Vec:
    """The gyro rates through IMU_GYRO_CUTOFF's low-pass (:func:`butterworth2` at the loop's
    rate ``1 / dt``, direct form II as ``LowPassFilter2p::apply``; its delay elements in
    ``state[10:16]``).  The first sample (``state[9]`` 0) resets the filter to itself
    (``reset``: the delay elements at ``x / (1 + a1 + a2)``), so a steady rate passes as it
    is."""
    b0, b1, b2, a1, a2 = butterworth2(1.0 / dt if dt > 0 else 0.0, fc)
    out = np.empty(3)
    for i in range(3):
        x = rate[i]
        if state[9] == 0.0:
            d = x / (1.0 + a1 + a2) if abs(1.0 + a1 + a2) > 1.1920929e-07 else x
            state[10 + i] = d
            state[13 + i] = d
        d0 = x - state[10 + i] * a1 - state[13 + i] * a2
        out[i] = d0 * b0 + state[10 + i] * b1 + state[13 + i] * b2
        state[13 + i] = state[10 + i]
        state[10 + i] = d0
    return out


@njit(cache=True)
def rate_torque(
    rate: Vec,
    rate_sp: Vec,
    dt: float,
    landed: bool,
    sat_pos: Vec,
    sat_neg: Vec,
    g: Vec,
    state: Vec,
) -> Vec:
    """Normalised torque ``P e + I_int - D d(omega)/dt + FF omega_sp`` per axis from the raw
    gyro rates ``rate``, filtered first as v1.14's ``VehicleAngularVelocity`` does:

    * the rates by IMU_GYRO_CUTOFF's second-order Butterworth low-pass (``g[24]``,
      :func:`gyro_lowpass`), which the error ``e`` and the integral see;
    * the derivative of the *raw* rates (``FilterAngularAcceleration``) by IMU_DGYRO_CUTOFF's
      first-order ``AlphaFilter`` (``alpha = dt / (dt + 1 / (2 pi f))``; no filter at a cut-off
      of 0 or past half the sample rate, as ``setCutoffFreq`` refuses those).

    ``state`` (:data:`RATE_STATE`) is advanced in place: the filters, the integral grown by
    ``max(0, 1 - (e / 400 deg/s)^2) I e dt`` (the error cut to 0 in an axis' saturated
    direction, nothing on the ground, nothing if not finite) and clamped to its limit.
    ``g`` is the gains vector (:data:`GAINS`)."""
    raw_rate = rate
    rate = gyro_lowpass(raw_rate, dt, g[24], state)
    if state[9] != 0.0 and dt > 0:
        fc = g[22]
        alpha = 1.0
        if 0.0 < fc < 0.5 / dt:
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * fc))
        for i in range(3):
            raw = (raw_rate[i] - state[3 + i]) / dt
            state[6 + i] = state[6 + i] + alpha * (raw - state[6 + i])
    for i in range(3):
        state[3 + i] = raw_rate[i]
    state[9] = 1.0
    torque = np.empty(3)
    e = np.empty(3)
    for i in range(3):
        e[i] = rate_sp[i] - rate[i]
        torque[i] = g[7 + i] * e[i] + state[i] - g[13 + i] * state[6 + i] + g[16 + i] * rate_sp[i]
    if not landed:
        grown = np.empty(3)
        finite = True
        for i in range(3):
            ei = e[i]
            if sat_pos[i] != 0.0:
                ei = min(ei, 0.0)
            if sat_neg[i] != 0.0:
                ei = max(ei, 0.0)
            r = ei / RATE_I_FACTOR_RAD_S
            factor = max(0.0, 1.0 - r * r)
            grown[i] = state[i] + factor * g[10 + i] * ei * dt
            finite = finite and math.isfinite(grown[i])
        if finite:
            for i in range(3):
                state[i] = min(max(grown[i], -g[19 + i]), g[19 + i])
    return torque


@njit(cache=True)
def allocate(mix: Vec, torque: Vec, thrust: Vec, x: Vec, hi: Vec, lo: Vec) -> None:
    """``x = clip(mix [torque; thrust], 0, 1)`` written to ``x``; ``hi`` / ``lo`` get 1 where
    an output was clipped at 1 / 0."""
    for r in range(mix.shape[0]):
        s = 0.0
        for c in range(3):
            s += mix[r, c] * torque[c]
        for c in range(3):
            s += mix[r, 3 + c] * thrust[c]
        hi[r] = 1.0 if s > 1.0 else 0.0
        lo[r] = 1.0 if s < 0.0 else 0.0
        x[r] = min(max(s, 0.0), 1.0)


@njit(cache=True)
def saturation(mix: Vec, hi: Vec, lo: Vec, sat_pos: Vec, sat_neg: Vec) -> None:
    """The torque axes an actuator at a limit keeps from growing further in their positive
    (``sat_pos``) / negative (``sat_neg``) direction, written as 1 or 0 (PX4's
    setSaturationStatus, simplified)."""
    for a in range(3):
        sat_pos[a] = 0.0
        sat_neg[a] = 0.0
        for r in range(mix.shape[0]):
            m, h, low = mix[r, a], hi[r] != 0.0, lo[r] != 0.0
            if (m > 0 and h) or (m < 0 and low):
                sat_pos[a] = 1.0
            if (m < 0 and h) or (m > 0 and low):
                sat_neg[a] = 1.0


@njit(cache=True)
def thrust_output(x: float, f: float) -> float:
    """PX4's thrust model: the motor output for thrust fraction ``x`` (THR_MDL_FAC ``f``)."""
    x = min(max(x, 0.0), 1.0)
    if f <= 1e-6:
        return x
    return (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * x)) / (2.0 * f)


@njit(cache=True)
def inner_update(
    q: Vec,
    rates: Vec,
    dt: float,
    landed: bool,
    sp: Vec,
    g: Vec,
    mix: Vec,
    w_max: Vec,
    state: Vec,
    sat: Vec,
    x: Vec,
) -> Vec:
    """One pass of the inner loop: attitude (``sp[0] == 0``) or body-rate setpoint, rates,
    allocation, thrust model; returns ``u = (output w_max)^2`` [Hz^2].  ``state`` (rate
    controller), ``sat`` (the last saturation, positive then negative axes, 6) and ``x``
    (the thrust fractions) are updated in place."""
    limit = g[4:7]
    if sp[0] == 0.0:
        rates_sp = attitude_rates(q, sp[1:5], g[0:3], g[3], limit, sp[8])
    else:
        rates_sp = np.empty(3)
        for i in range(3):
            rates_sp[i] = min(max(sp[5 + i], -limit[i]), limit[i])
    torque = rate_torque(rates, rates_sp, dt, landed, sat[0:3], sat[3:6], g, state)
    n = mix.shape[0]
    hi, lo = np.empty(n), np.empty(n)
    allocate(mix, torque, sp[9:12], x, hi, lo)
    saturation(mix, hi, lo, sat[0:3], sat[3:6])
    u = np.empty(n)
    for r in range(n):
        w = thrust_output(x[r], g[23]) * w_max[r]
        u[r] = w * w
    return u


@njit(cache=True)
def _ned_frd(q: Vec, v: Vec) -> tuple[Vec, Vec]:
    """The plant's configuration (x, y, z, qx, qy, qz, qw; ENU, FLU body) and velocity to the
    attitude (body -> NED, FRD) and body rates (FRD) the inner loop takes."""
    w, x, y, z = q[6], q[3], q[4], q[5]
    a = np.empty(4)
    a[0], a[1], a[2], a[3] = (
        SQRT1_2 * (w + z),
        SQRT1_2 * (x + y),
        SQRT1_2 * (x - y),
        SQRT1_2 * (w - z),
    )
    r = np.empty(3)
    r[0], r[1], r[2] = v[3], -v[4], -v[5]
    return a, r


@njit(cache=True)
def inner_plant_steps(
    n: int,
    phase: int,
    every: int,
    dt_inner: float,
    q: Vec,
    v: Vec,
    u_hold: Vec,
    speed: Vec,
    motors: Vec,
    A: Vec,
    aero: Vec,
    winds: Vec,
    torque_B: Vec,
    body: Vec,
    J: Vec,
    J_inv: Vec,
    g_W: Vec,
    flags: Vec,
    sp: Vec,
    g: Vec,
    mix: Vec,
    w_max: Vec,
    state: Vec,
    sat: Vec,
    x: Vec,
) -> tuple[Vec, Vec, Vec, float, int]:
    """``n`` plant steps; before step ``i`` the inner loop runs if ``(phase + i) % every ==
    0`` (its command, ``u_hold``, is held in between and kept in place).  The wind of step i
    is ``winds[i]`` (one row: the same throughout); ``flags[5]`` (on the ground) is kept in
    place.  Returns ``(q, v, u applied at the last step, touchdown speed or -1, the step it
    happened in or -1)``."""
    u_applied = np.empty(u_hold.shape[0])
    touch, touch_at = -1.0, -1
    for i in range(n):
        if (phase + i) % every == 0:
            att, rates = _ned_frd(q, v)
            u_new = inner_update(
                att, rates, dt_inner, flags[5] != 0.0, sp, g, mix, w_max, state, sat, x
            )
            for r in range(u_hold.shape[0]):
                u_hold[r] = u_new[r]
        wind_W = winds[i] if winds.shape[0] > 1 else winds[0]
        u_applied = np.empty(u_hold.shape[0])
        q, v, on_ground, t = plant_step(
            q, v, u_hold, speed, u_applied, motors, A, aero, wind_W, torque_B, body, J, J_inv,
            g_W, flags,
        )  # fmt: skip
        flags[5] = 1.0 if on_ground else 0.0
        if t >= 0.0:
            touch, touch_at = t, i
    return q, v, u_applied, touch, touch_at


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module."""
    from dynamics.kernels import warm_up as plant_warm_up

    plant_warm_up()
    q = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    v = np.zeros(6)
    n1 = np.ones(1)
    g = np.ones(GAINS)
    sp = np.zeros(SETPOINT)
    sp[1] = 1.0
    inner_plant_steps(
        2, 0, 1, 1e-3, q, v, n1.copy(), n1.copy(), np.ones((3, 1)), np.ones((6, 1)),
        np.ones((1, 10)), np.zeros((1, 3)), v[:3], np.ones(5), np.eye(3), np.eye(3),
        np.array([0.0, 0.0, -9.81]), np.zeros(7), sp, g, np.ones((1, 6)), n1,
        np.zeros(RATE_STATE), np.zeros(6), np.zeros(1),
    )  # fmt: skip
    inner_update(
        np.array([1.0, 0.0, 0.0, 0.0]), v[:3], 1e-3, False, sp, g, np.ones((1, 6)), n1,
        np.zeros(RATE_STATE), np.zeros(6), np.zeros(1),
    )  # fmt: skip
