"""PX4's inner loop in vector NumPy: the independent copy the kernels of
:mod:`mavlink_bridge.px4.kernels` are tested against.  It was the vehicle's implementation
before the kernels; only the per-update arithmetic is here (the gains, the effectiveness and
its normalisation come from the product's classes).  The gyro's low-pass is SciPy's
Butterworth design (``scipy.signal.butter``) run as ``lfilter`` from its steady state
(``lfilter_zi``), not PX4's formula.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from dynamics.frames import quat_mul

Vec = NDArray[Any]
RATE_I_FACTOR_RAD_S = math.radians(400.0)


def _conj(q: Vec) -> Vec:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _canonical(q: Vec) -> Vec:
    return -q if q[0] < 0.0 else q


def _z_axis(q: Vec) -> Vec:
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z])


def _quat_between(a: Vec, b: Vec) -> Vec:
    c = np.cross(a, b)
    q = np.array([1.0 + float(np.dot(a, b)), *c])
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        return np.array([0.0, *(axis / np.linalg.norm(axis))])
    return q / n


def attitude_rates(q: Vec, q_sp: Vec, k: Vec, yaw_w: float, limit: Vec, ff: float = 0.0) -> Vec:
    qd = np.asarray(q_sp, dtype=float) / float(np.linalg.norm(q_sp))
    red = _quat_between(_z_axis(q), _z_axis(qd))
    red = qd if abs(red[1]) > 1 - 1e-5 or abs(red[2]) > 1 - 1e-5 else quat_mul(red, q)
    dyaw = _canonical(quat_mul(_conj(red), qd))
    w, z = np.clip([dyaw[0], dyaw[3]], -1.0, 1.0)
    qd = quat_mul(
        red, np.array([math.cos(yaw_w * math.acos(w)), 0, 0, math.sin(yaw_w * math.asin(z))])
    )
    rate_sp = 2.0 * _canonical(quat_mul(_conj(q), qd))[1:] * k
    if ff:
        rate_sp = rate_sp + _z_axis(_conj(q)) * ff
    return np.clip(rate_sp, -limit, limit)


class GyroLowPass:
    """IMU_GYRO_CUTOFF's second-order Butterworth on three axes (none at a cut-off of 0 or
    of half the sample rate and more)."""

    def __init__(self, cutoff_hz: float) -> None:
        self.cutoff, self.zi, self.ba = cutoff_hz, None, None

    def __call__(self, x: Vec, dt: float) -> Vec:
        fs = 1.0 / dt
        if not (0.0 < self.cutoff < fs / 2.0):
            return x
        if self.ba is None or self.ba[2] != fs:
            b, a = signal.butter(2, self.cutoff, fs=fs)
            self.ba = (b, a, fs)
        b, a, _ = self.ba
        if self.zi is None:  # from rest at the first sample
            self.zi = np.outer(signal.lfilter_zi(b, a), x)
        y, self.zi = signal.lfilter(b, a, x[None, :], axis=0, zi=self.zi)
        return y[0]


class RateControl:
    def __init__(self, p: Vec, i: Vec, d: Vec, ff: Vec, lim: Vec, cutoff_hz: float,
                 gyro_cutoff_hz: float = 0.0) -> None:  # fmt: skip
        self.p, self.i, self.d, self.ff, self.lim, self.cutoff = p, i, d, ff, lim, cutoff_hz
        self.integral, self.last, self.accel = np.zeros(3), None, np.zeros(3)
        self.lowpass = GyroLowPass(gyro_cutoff_hz)

    def update(self, rate: Vec, rate_sp: Vec, dt: float, landed: bool, pos: Vec, neg: Vec) -> Vec:
        if self.last is not None and dt > 0:
            tau = 1.0 / (2.0 * math.pi * self.cutoff) if self.cutoff > 0 else 0.0
            alpha = dt / (dt + tau) if 0 < self.cutoff < 0.5 / dt else 1.0  # PX4's AlphaFilter
            self.accel = self.accel + alpha * ((rate - self.last) / dt - self.accel)
        self.last = rate
        rate = self.lowpass(np.asarray(rate, dtype=float), dt)
        e = rate_sp - rate
        torque = self.p * e + self.integral - self.d * self.accel + self.ff * rate_sp
        if not landed:
            e_i = np.where(pos, np.minimum(e, 0.0), e)  # held in a saturated direction
            e_i = np.where(neg, np.maximum(e_i, 0.0), e_i)
            grown = (
                self.integral
                + np.maximum(0.0, 1.0 - (e_i / RATE_I_FACTOR_RAD_S) ** 2) * self.i * e_i * dt
            )
            if np.all(np.isfinite(grown)):
                self.integral = np.clip(grown, -self.lim, self.lim)
        return torque


def allocate(mix: Vec, torque: Vec, thrust: Vec) -> tuple[Vec, Vec, Vec]:
    x = mix @ np.concatenate([torque, thrust])
    hi, lo = x > 1.0, x < 0.0
    pos = np.array([np.any((mix[:, a] > 0) & hi) or np.any((mix[:, a] < 0) & lo) for a in range(3)])
    neg = np.array([np.any((mix[:, a] < 0) & hi) or np.any((mix[:, a] > 0) & lo) for a in range(3)])
    return np.clip(x, 0.0, 1.0), pos, neg


def output(x: Vec, f: float) -> Vec:
    x = np.clip(x, 0.0, 1.0)
    return x if f <= 1e-6 else (-(1.0 - f) + np.sqrt((1.0 - f) ** 2 + 4.0 * f * x)) / (2.0 * f)


class InnerLoop:
    """The chain, with the parameters of a product :class:`~mavlink_bridge.px4.inner_loop.
    InnerLoop` ``loop``; ``update`` takes an attitude or a body-rate setpoint."""

    def __init__(self, loop: Any) -> None:
        a, r = loop.att.gains, loop.rate.g
        self.k = np.array([a.roll_p, a.pitch_p, a.yaw_p / min(max(a.yaw_weight, 0.0), 1.0)])
        self.yaw_w = min(max(a.yaw_weight, 0.0), 1.0)
        self.limit = np.array(a.rate_max_rad_s)
        kp, ki, kd = (np.array(r.k) * np.array(x, dtype=float) for x in (r.p, r.i, r.d))
        self.rate = RateControl(
            kp, ki, kd, np.array(r.ff, dtype=float), np.array(r.int_lim, dtype=float),
            r.d_cutoff_hz, r.gyro_cutoff_hz,
        )  # fmt: skip
        self.mix, self.f = loop.alloc.mix, loop.alloc.thr_mdl_fac
        self.w_max = np.asarray(loop.w_max, dtype=float)
        self.sat = (np.zeros(3, bool), np.zeros(3, bool))

    def update(self, q: Vec, rates: Vec, dt: float, landed: bool, q_sp: Vec | None,
               rates_sp: Vec, ff: float, thrust: Vec) -> Vec:  # fmt: skip
        if q_sp is not None:
            sp = attitude_rates(q, q_sp, self.k, self.yaw_w, self.limit, ff)
        else:
            sp = np.clip(rates_sp, -self.limit, self.limit)
        torque = self.rate.update(rates, sp, dt, landed, *self.sat)
        x, pos, neg = allocate(self.mix, torque, thrust)
        self.sat = (pos, neg)
        w = output(x, self.f) * self.w_max
        return w * w
