"""Stability margins of PX4's inner loop on a vehicle, from its linearised loops.

Per body axis, the loops :mod:`mavlink_bridge.px4.inner_loop` runs, linearised about hover:

* the plant: a normalised torque ``t`` gives the angular acceleration ``t / (scale J)``
  (``scale`` the allocator's torque normalisation, ``J`` the axis' inertia), through the
  rotors' first-order lag ``1 / (tau s + 1)``; the command is held between the loop's
  updates, half a period of delay (``exp(-s T / 2)``);
* the rate controller, v1.14's ``RateControl`` after ``VehicleAngularVelocity``: P and I on
  the gyro low-passed by IMU_GYRO_CUTOFF (the second-order Butterworth ``F_g``), D on the raw
  gyro's derivative low-passed by IMU_DGYRO_CUTOFF (first order ``F_d``), all times K;
  its open loop, broken at the plant's input, is
  ``L_r = ((KP + KI / s) F_g + KD s F_d) exp(-s T / 2) M G``;
* the attitude controller: ``rate_sp = MC_*_P e``; its open loop is ``L_a = P T_r / s`` with
  ``T_r`` the closed rate loop from rate setpoint to rate.  On yaw a small error is scaled by
  MC_YAW_WEIGHT and the gain divided by it (``AttitudeControl::setProportionalGain``): the
  small-signal gain is MC_YAW_P itself.

The filters are taken in continuous time (their cut-offs are a tenth of the loop's rate and
less); the margins are read off a logarithmic frequency grid: the phase margin at the first
crossing of ``|L| = 1``, the gain margin where the phase first reaches -180 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Margins:
    """One loop's margins: crossover [rad/s], phase margin [deg], gain margin [dB] (inf when
    the phase never reaches -180 deg on the grid) and the frequency of that phase [rad/s]."""

    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin_db: float
    phase_crossover_rad_s: float


def butterworth2_s(s: Vec, cutoff_hz: float) -> Vec:
    """The second-order Butterworth low-pass at ``s`` (1 where the cut-off is 0: no filter)."""
    if cutoff_hz <= 0.0:
        return np.ones_like(s)
    wc = 2.0 * math.pi * cutoff_hz
    return wc**2 / (s**2 + math.sqrt(2.0) * wc * s + wc**2)


def first_order_s(s: Vec, cutoff_hz: float) -> Vec:
    """The first-order low-pass at ``s`` (1 where the cut-off is 0: no filter)."""
    if cutoff_hz <= 0.0:
        return np.ones_like(s)
    wc = 2.0 * math.pi * cutoff_hz
    return wc / (s + wc)


def margins(w: Vec, L: Vec) -> Margins:
    """Phase and gain margins of the open loop ``L`` sampled at the frequencies ``w``."""
    mag = np.abs(L)
    phase = np.unwrap(np.angle(L))
    below = np.nonzero(mag < 1.0)[0]
    if below.size == 0 or below[0] == 0:
        raise ValueError("the loop's gain does not cross 1 on the frequency grid")
    i = int(below[0])
    # interpolate in log frequency between the samples around the crossing
    f = math.log(mag[i - 1]) / (math.log(mag[i - 1]) - math.log(mag[i]))
    wc = math.exp(math.log(w[i - 1]) + f * (math.log(w[i]) - math.log(w[i - 1])))
    pc = phase[i - 1] + f * (phase[i] - phase[i - 1])
    pm = 180.0 + math.degrees(pc)
    over = np.nonzero(phase <= -math.pi)[0]
    if over.size == 0:
        return Margins(wc, pm, math.inf, math.nan)
    j = int(over[0])
    g = (phase[j - 1] + math.pi) / (phase[j - 1] - phase[j])
    w180 = math.exp(math.log(w[j - 1]) + g * (math.log(w[j]) - math.log(w[j - 1])))
    m180 = math.exp(math.log(mag[j - 1]) + g * (math.log(mag[j]) - math.log(mag[j - 1])))
    return Margins(wc, pm, -20.0 * math.log10(m180), w180)


@dataclass(frozen=True)
class AxisLoops:
    """The linear loops of one axis (module docstring), evaluated at ``s``."""

    kp: float
    ki: float
    kd: float
    att_p: float
    inertia_kg_m2: float
    torque_scale: float
    motor_tau_s: float
    period_s: float
    gyro_cutoff_hz: float
    d_cutoff_hz: float

    def plant(self, s: Vec) -> Vec:
        lag = 1.0 / (self.motor_tau_s * s + 1.0)
        hold = np.exp(-s * self.period_s / 2.0)
        return hold * lag / (self.torque_scale * self.inertia_kg_m2 * s)

    def rate_open(self, s: Vec) -> Vec:
        c = (self.kp + self.ki / s) * butterworth2_s(s, self.gyro_cutoff_hz)
        c = c + self.kd * s * first_order_s(s, self.d_cutoff_hz)
        return c * self.plant(s)

    def rate_closed(self, s: Vec) -> Vec:
        """Rate setpoint -> rate (the setpoint enters through P and I, unfiltered)."""
        return (self.kp + self.ki / s) * self.plant(s) / (1.0 + self.rate_open(s))

    def attitude_open(self, s: Vec) -> Vec:
        return self.att_p * self.rate_closed(s) / s


def inner_loop_margins(
    values: dict[str, float],
    inertia_kg_m2: Vec,
    att: Any,
    rate: Any,
    motor_tau_s: float,
    loop_hz: float,
) -> dict[str, dict[str, Margins]]:
    """The margins of the loops PX4 runs, ``{axis: {"rate": Margins, "attitude": Margins}}``.

    ``att`` and ``rate`` are the gains (:class:`~.inner_loop.AttitudeGains`,
    :class:`~.inner_loop.RateGains`), ``values`` the airframe (CA_*), ``motor_tau_s`` the
    rotors' lag and ``loop_hz`` IMU_GYRO_RATEMAX."""
    from mavlink_bridge.px4.inner_loop import ControlAllocator

    scale = ControlAllocator(values).scale[:3]
    J = np.diag(np.asarray(inertia_kg_m2, dtype=float))
    kp, ki, kd = rate.effective
    k_att = (att.roll_p, att.pitch_p, att.yaw_p)
    w = np.logspace(-1, 4, 20000)
    s = 1j * w
    out: dict[str, dict[str, Margins]] = {}
    for a, name in enumerate(AXES):
        loops = AxisLoops(
            float(kp[a]), float(ki[a]), float(kd[a]), float(k_att[a]), float(J[a]),
            float(scale[a]), motor_tau_s, 1.0 / loop_hz, rate.gyro_cutoff_hz, rate.d_cutoff_hz,
        )  # fmt: skip
        out[name] = {
            "rate": margins(w, loops.rate_open(s)),
            "attitude": margins(w, loops.attitude_open(s)),
        }
    return out


def hr01_motor_tau_s(vehicle: Any) -> float:
    """The rotors' small-signal lag: the mean of the spin-up and spin-down time constants (the
    model's speed follows its command with the one or the other as it rises or falls)."""
    taus = [(r.time_constant_up_s + r.time_constant_down_s) / 2.0 for r in vehicle.rotors]
    return float(np.mean(taus))
