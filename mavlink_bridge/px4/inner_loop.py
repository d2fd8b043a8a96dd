"""PX4's multicopter inner loop, as the simulated vehicle runs it on the attitude path.

Three pure stages, each following one PX4 source file (v1.14, read on GitHub; not copied):

* :class:`AttitudeControl` - ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``:
  the tilt is corrected first (a "reduced" attitude that turns the body z axis onto the
  setpoint's), the yaw error is then scaled by MC_YAW_WEIGHT, the quaternion error
  ``2 imag(q^-1 q_d)`` (canonical sign) times the gains MC_ROLL_P/MC_PITCH_P/MC_YAW_P (yaw
  divided by its weight) gives the body-rate setpoint, limited to MC_*RATE_MAX;
* :class:`RateControl` - ``src/lib/rate_control/rate_control.cpp``: per axis
  ``P e + I_int - D d(omega)/dt + FF omega_sp`` with the integral grown by
  ``max(0, 1 - (e / 400 deg/s)^2) I e dt``, clamped to MC_*R_INT_LIM and held while the
  allocator saturates in the error's direction (the saturation feedback PX4 uses);
* :class:`ControlAllocator` - ``src/modules/control_allocator/ControlAllocation/
  ControlAllocationPseudoInverse.cpp`` with ``ActuatorEffectivenessRotors.cpp``: the 6 x n
  effectiveness (rows roll, pitch, yaw torque, then thrust x, y, z; FRD) from the CA_*
  parameters, its pseudo-inverse, the normalisation (roll and pitch columns by one shared
  scale, yaw by its largest entry, thrust by the mean norm of the actuators' thrust rows),
  entries below 1e-3 set to 0, and the outputs clipped to [0, 1] (CA_METHOD 0, no
  desaturation); then PX4's thrust model with THR_MDL_FAC: ``output = sqrt(x)`` for factor 1,
  the motor speed ``w = output w_max``.

Normalised torque and thrust are the allocator's inputs (what vehicle_torque_setpoint and
vehicle_thrust_setpoint carry); :meth:`ControlAllocator.thrust_scale` converts Newtons.  All
vectors are in PX4's FRD body frame; quaternions ``[w, x, y, z]`` body -> NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frames import quat_mul

Vec = NDArray[Any]
RATE_I_FACTOR_RAD_S = math.radians(400.0)  # rate_control.cpp: integrator shrinks for big errors


def _conj(q: Vec) -> Vec:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _canonical(q: Vec) -> Vec:
    return -q if q[0] < 0.0 else q


def _z_axis(q: Vec) -> Vec:
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z])


def _quat_between(a: Vec, b: Vec) -> Vec:
    """The shortest rotation taking unit vector ``a`` to unit vector ``b``."""
    c = np.cross(a, b)
    d = float(np.dot(a, b))
    q = np.array([1.0 + d, c[0], c[1], c[2]])
    n = float(np.linalg.norm(q))
    if n < 1e-9:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        return np.array([0.0, *axis])
    return q / n


@dataclass(frozen=True)
class AttitudeGains:
    """MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s], MC_YAW_WEIGHT, MC_*RATE_MAX [rad/s]."""

    roll_p: float = 6.5
    pitch_p: float = 6.5
    yaw_p: float = 2.8
    yaw_weight: float = 0.4
    rate_max_rad_s: tuple[float, float, float] = (
        math.radians(220.0),
        math.radians(220.0),
        math.radians(200.0),
    )


class AttitudeControl:
    """Body-rate setpoint from attitude and attitude setpoint (see the module docstring)."""

    def __init__(self, gains: AttitudeGains) -> None:
        self.gains = gains
        yaw_w = min(max(gains.yaw_weight, 0.0), 1.0)
        self.yaw_w = yaw_w
        self.k = np.array(
            [gains.roll_p, gains.pitch_p, gains.yaw_p / yaw_w if yaw_w > 1e-4 else gains.yaw_p]
        )
        self.limit = np.array(gains.rate_max_rad_s, dtype=float)

    def update(self, q: Vec, q_sp: Vec, yawspeed_ff_rad_s: float = 0.0) -> Vec:
        q = np.asarray(q, dtype=float)
        qd = np.asarray(q_sp, dtype=float) / float(np.linalg.norm(q_sp))
        e_z, e_z_d = _z_axis(q), _z_axis(qd)
        qd_red = _quat_between(e_z, e_z_d)
        if abs(qd_red[1]) > 1 - 1e-5 or abs(qd_red[2]) > 1 - 1e-5:
            qd_red = qd  # thrust axes opposite: full attitude control
        else:
            qd_red = quat_mul(qd_red, q)  # world-frame tilt correction applied to q
        qd_dyaw = _canonical(quat_mul(_conj(qd_red), qd))
        w = min(max(qd_dyaw[0], -1.0), 1.0)
        z = min(max(qd_dyaw[3], -1.0), 1.0)
        yw = self.yaw_w
        qd = quat_mul(
            qd_red, np.array([math.cos(yw * math.acos(w)), 0.0, 0.0, math.sin(yw * math.asin(z))])
        )
        qe = _canonical(quat_mul(_conj(q), qd))
        rate_sp = 2.0 * qe[1:] * self.k
        if yawspeed_ff_rad_s:
            # the world yaw axis in the body frame, times the feed-forward yaw rate
            rate_sp = rate_sp + _z_axis(_conj(q)) * yawspeed_ff_rad_s
        return np.clip(rate_sp, -self.limit, self.limit)


@dataclass(frozen=True)
class RateGains:
    """MC_ROLLRATE_P/I/D/FF, MC_PITCHRATE_*, MC_YAWRATE_* and MC_*R_INT_LIM (PX4's defaults)."""

    p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    i: tuple[float, float, float] = (0.2, 0.2, 0.1)
    d: tuple[float, float, float] = (0.003, 0.003, 0.0)
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)
    d_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF: the derivative's low-pass filter


class RateControl:
    """Normalised torque from body-rate setpoint and rates (see the module docstring)."""

    def __init__(self, gains: RateGains) -> None:
        self.g = gains
        self.p, self.i, self.d = (np.array(x, dtype=float) for x in (gains.p, gains.i, gains.d))
        self.ff, self.lim = np.array(gains.ff, dtype=float), np.array(gains.int_lim, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self._last_rate: Vec | None = None
        self._accel = np.zeros(3)

    def update(
        self,
        rate: Vec,
        rate_sp: Vec,
        dt_s: float,
        landed: bool = False,
        saturated_positive: Vec | None = None,
        saturated_negative: Vec | None = None,
    ) -> Vec:
        rate = np.asarray(rate, dtype=float)
        if self._last_rate is not None and dt_s > 0:
            raw = (rate - self._last_rate) / dt_s
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.g.d_cutoff_hz * dt_s)
            self._accel = self._accel + alpha * (raw - self._accel)
        self._last_rate = rate
        e = np.asarray(rate_sp, dtype=float) - rate
        torque = self.p * e + self.integral - self.d * self._accel + self.ff * rate_sp
        if not landed:
            e_i = e.copy()
            if saturated_positive is not None:
                e_i = np.where(saturated_positive, np.minimum(e_i, 0.0), e_i)
            if saturated_negative is not None:
                e_i = np.where(saturated_negative, np.maximum(e_i, 0.0), e_i)
            factor = np.maximum(0.0, 1.0 - (e_i / RATE_I_FACTOR_RAD_S) ** 2)
            grown = self.integral + factor * self.i * e_i * dt_s
            if np.all(np.isfinite(grown)):
                self.integral = np.clip(grown, -self.lim, self.lim)
        return torque


def effectiveness(values: dict[str, float]) -> Vec:
    """PX4's 6 x n rotor effectiveness (rows: roll, pitch, yaw torque, thrust x, y, z; FRD)."""
    n = int(values["CA_ROTOR_COUNT"])
    E = np.zeros((6, n))
    for i in range(n):
        p = np.array([values[f"CA_ROTOR{i}_P{c}"] for c in "XYZ"], dtype=float)
        a = np.array([values[f"CA_ROTOR{i}_A{c}"] for c in "XYZ"], dtype=float)
        a = a / float(np.linalg.norm(a))
        ct, km = float(values[f"CA_ROTOR{i}_CT"]), float(values[f"CA_ROTOR{i}_KM"])
        E[:3, i] = ct * np.cross(p, a) - ct * km * a
        E[3:, i] = ct * a
    return E


class ControlAllocator:
    """Normalised [torque; thrust] -> rotor outputs in [0, 1] and rotor speeds (module doc)."""

    def __init__(self, values: dict[str, float]) -> None:
        self.E = effectiveness(values)
        n = self.E.shape[1]
        mix = np.linalg.pinv(self.E)  # n x 6
        rp = []
        for col in (0, 1):
            k = int(np.sum(np.abs(mix[:, col]) > 1e-3))
            rp.append(math.sqrt(float(np.sum(mix[:, col] ** 2)) / (k / 2.0)) if k else 1.0)
        scale = np.ones(6)
        scale[0] = scale[1] = max(rp)
        scale[2] = float(mix[:, 2].max())
        norms = np.linalg.norm(mix[:, 3:6], axis=1)
        k = int(np.sum(norms > np.finfo(np.float32).eps))
        if k:
            scale[3:] = float(norms.sum()) / k
        self.scale = scale
        mix_n = mix / scale
        mix_n[np.abs(mix_n) < 1e-3] = 0.0
        self.mix = mix_n
        self.n = n
        self.thr_mdl_fac = float(values.get("THR_MDL_FAC", 1.0))

    def normalise(self, torque_nm: Vec, thrust_n: Vec) -> tuple[Vec, Vec]:
        """Newtons and newton-metres (FRD) -> the allocator's normalised inputs."""
        return np.asarray(torque_nm) * self.scale[:3], np.asarray(thrust_n) * self.scale[3:]

    def allocate(self, torque_n: Vec, thrust_n: Vec) -> tuple[Vec, Vec, Vec]:
        """Outputs in [0, 1] (the thrust fraction x of each rotor) and where they clipped.

        Returns ``(x, clipped_high, clipped_low)``.
        """
        c = np.concatenate([np.asarray(torque_n, dtype=float), np.asarray(thrust_n, dtype=float)])
        x = self.mix @ c
        return np.clip(x, 0.0, 1.0), x > 1.0, x < 0.0

    def saturation(self, clipped_high: Vec, clipped_low: Vec) -> tuple[Vec, Vec]:
        """Torque axes saturated positive / negative: an actuator at a limit that the axis'
        positive (negative) command pushes further (PX4's setSaturationStatus, simplified)."""
        pos = np.zeros(3, dtype=bool)
        neg = np.zeros(3, dtype=bool)
        for axis in range(3):
            col = self.mix[:, axis]
            pos[axis] = bool(np.any((col > 0) & clipped_high) or np.any((col < 0) & clipped_low))
            neg[axis] = bool(np.any((col < 0) & clipped_high) or np.any((col > 0) & clipped_low))
        return pos, neg

    def output(self, x: Vec) -> Vec:
        """PX4's thrust model: the motor output for thrust fraction ``x`` (THR_MDL_FAC)."""
        f = self.thr_mdl_fac
        x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        if f <= 1e-6:
            return x
        return (-(1.0 - f) + np.sqrt((1.0 - f) ** 2 + 4.0 * f * x)) / (2.0 * f)


def tuned_gains(values: dict[str, float], inertia_kg_m2: Vec, rate_bandwidth_rad_s: float = 60.0):
    """Attitude and rate gains for a vehicle, by a stated rule (PX4's defaults fit a typical
    quadrotor, not a 3.5 kg tilted hexarotor).

    The rate loop is made a first-order loop of bandwidth ``w_r`` on each axis: a normalised
    torque ``t_n`` gives the angular acceleration ``t_n / (scale J)``, so ``P = w_r J scale``
    (``scale`` the allocator's torque normalisation of these CA_* values).  ``I = 2 P`` (an
    integrator corner well below ``w_r``, as in PX4's defaults), ``D = P / 60`` on roll and
    pitch (the derivative's share in PX4's defaults), none on yaw; PX4's integral limit 0.3.
    The attitude loop sits a factor of three below: MC_ROLL_P = MC_PITCH_P = w_r / 3,
    MC_YAW_P = w_r / 4.5, with PX4's yaw weight 0.4 (tilt first).

    ``w_r = 60 rad/s`` was chosen by flying NT03 in-process through this loop (physics mode:
    motor lag, saturation, aerodynamics) for w_r in {25, 40, 50, 60, 80} and attitude
    divisors {3, 4}: the HC, whose desired attitude PX4 must now track, needs w_r >= 50 to
    keep e_a under 1 deg (25: 11 deg, 40: 1.6 deg, 50: 0.87 deg, 60: 0.78 deg, 80: 0.78 deg);
    60 stays below the rotors' lag pole (1 / 12.5 ms = 80 rad/s).  FC and GC fly every one
    of them within 0.05 deg.  A real vehicle's noise and delays will want a check on the
    bench before flight.
    """
    alloc = ControlAllocator(values)
    J = np.diag(np.asarray(inertia_kg_m2, dtype=float))
    p = rate_bandwidth_rad_s * J * alloc.scale[:3]
    rate = RateGains(
        p=(float(p[0]), float(p[1]), float(p[2])),
        i=(float(2 * p[0]), float(2 * p[1]), float(2 * p[2])),
        d=(float(p[0] / 60.0), float(p[1] / 60.0), 0.0),
    )
    att = AttitudeGains(
        roll_p=rate_bandwidth_rad_s / 3.0,
        pitch_p=rate_bandwidth_rad_s / 3.0,
        yaw_p=rate_bandwidth_rad_s / 4.5,
    )
    return att, rate


class InnerLoop:
    """The whole chain: attitude (or body-rate) setpoint and thrust -> rotor commands [Hz^2].

    ``update`` takes the attitude ``q`` (body -> NED) and body rates (FRD) of the vehicle and
    returns ``u = (output * w_max)^2`` per rotor, the command the simulator applies.
    """

    def __init__(
        self,
        values: dict[str, float],
        max_speed_hz: Vec,
        att: AttitudeGains | None = None,
        rate: RateGains | None = None,
    ) -> None:
        self.alloc = ControlAllocator(values)
        self.att = AttitudeControl(att or AttitudeGains())
        self.rate = RateControl(rate or RateGains())
        self.w_max = np.asarray(max_speed_hz, dtype=float)
        self.q_sp: Vec | None = np.array([1.0, 0.0, 0.0, 0.0])
        self.rates_sp = np.zeros(3)
        self.yawspeed_ff = 0.0
        self.thrust_n = np.zeros(3)
        self._sat = (np.zeros(3, dtype=bool), np.zeros(3, dtype=bool))
        self.last_x = np.zeros(self.alloc.n)

    def set_attitude(self, q_sp: Vec, thrust_n: Vec, yawspeed_ff_rad_s: float = 0.0) -> None:
        self.q_sp = np.asarray(q_sp, dtype=float)
        self.thrust_n = np.asarray(thrust_n, dtype=float)
        self.yawspeed_ff = yawspeed_ff_rad_s

    def set_rates(self, rates_sp: Vec, thrust_n: Vec) -> None:
        self.q_sp = None
        self.rates_sp = np.asarray(rates_sp, dtype=float)
        self.thrust_n = np.asarray(thrust_n, dtype=float)

    def update(self, q: Vec, rates: Vec, dt_s: float, landed: bool = False) -> Vec:
        if self.q_sp is not None:
            rates_sp = self.att.update(q, self.q_sp, self.yawspeed_ff)
        else:
            rates_sp = np.clip(self.rates_sp, -self.att.limit, self.att.limit)
        torque = self.rate.update(rates, rates_sp, dt_s, landed, *self._sat)
        x, hi, lo = self.alloc.allocate(torque, self.thrust_n)
        self._sat = self.alloc.saturation(hi, lo)
        self.last_x = x
        w = self.alloc.output(x) * self.w_max
        return w * w
