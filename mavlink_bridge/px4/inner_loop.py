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
  allocator saturates in the error's direction (the saturation feedback PX4 uses); P, I
  and D times MC_*RATE_K; the rates low-passed by IMU_GYRO_CUTOFF (second-order
  Butterworth) and the raw rates' derivative by IMU_DGYRO_CUTOFF (first order), as
  ``src/modules/sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp`` filters them;
* :class:`ControlAllocator` - ``src/modules/control_allocator/ControlAllocation/
  ControlAllocationPseudoInverse.cpp`` with ``ActuatorEffectivenessRotors.cpp``: the 6 x n
  effectiveness (rows roll, pitch, yaw torque, then thrust x, y, z; FRD) from the CA_*
  parameters, its pseudo-inverse, the normalisation of v1.14.3's
  ``updateControlAllocationMatrixScale`` (roll and pitch columns by one shared scale, yaw by
  its largest entry, each thrust axis by the mean absolute entry of its own column),
  entries below 1e-3 set to 0, and the outputs clipped to [0, 1] (CA_METHOD 0, no
  desaturation); then PX4's thrust model with THR_MDL_FAC: ``output = sqrt(x)`` for factor 1,
  the motor speed ``w = output w_max``.

The arithmetic of every stage is a compiled kernel (:mod:`mavlink_bridge.px4.kernels`); the
classes hold the parameters and the state and call it.  :meth:`InnerLoop.fly` runs the loop
between the compiled plant's physics steps in one kernel call.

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

from mavlink_bridge.px4 import kernels as kern

Vec = NDArray[Any]
# rate_control.cpp: the integrator shrinks for big errors
RATE_I_FACTOR_RAD_S = kern.RATE_I_FACTOR_RAD_S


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
        return kern.attitude_rates(
            np.asarray(q, dtype=float),
            np.asarray(q_sp, dtype=float),
            self.k,
            self.yaw_w,
            self.limit,
            float(yawspeed_ff_rad_s),
        )


@dataclass(frozen=True)
class RateGains:
    """MC_ROLLRATE_P/I/D/FF/K, MC_PITCHRATE_*, MC_YAWRATE_*, MC_*R_INT_LIM and the gyro's
    filters (PX4 v1.14's defaults).  ``k`` multiplies P, I and D, not FF
    (``MulticopterRateControl::parameters_updated``: ``rate_k.emult(...)``), so that a
    vehicle needing more gain than P's range keeps P, I and D in theirs."""

    p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    i: tuple[float, float, float] = (0.2, 0.2, 0.1)
    d: tuple[float, float, float] = (0.003, 0.003, 0.0)
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)
    d_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF: the derivative's low-pass filter
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gyro_cutoff_hz: float = 40.0  # IMU_GYRO_CUTOFF: the rates' low-pass filter

    @property
    def effective(self) -> tuple[Vec, Vec, Vec]:
        """The gains the controller applies: ``(K P, K I, K D)``."""
        k = np.array(self.k, dtype=float)
        return k * np.array(self.p), k * np.array(self.i), k * np.array(self.d)


class RateControl:
    """Normalised torque from body-rate setpoint and rates (see the module docstring)."""

    def __init__(self, gains: RateGains) -> None:
        self.g = gains
        self.p, self.i, self.d = gains.effective
        self.ff, self.lim = np.array(gains.ff, dtype=float), np.array(gains.int_lim, dtype=float)
        self.state = np.zeros(kern.RATE_STATE)
        # the kernels' packed gains (kernels.GAINS), the attitude stage's entries left 0
        self._g = np.zeros(kern.GAINS)
        self._g[7:10], self._g[10:13], self._g[13:16] = self.p, self.i, self.d
        self._g[16:19], self._g[19:22], self._g[22] = self.ff, self.lim, gains.d_cutoff_hz
        self._g[24] = gains.gyro_cutoff_hz

    def gains_vector(self, att: AttitudeControl) -> Vec:
        """The packed gains of :func:`~mavlink_bridge.px4.kernels.inner_update`, with the
        attitude stage's; THR_MDL_FAC (entry 23) left 0."""
        g = self._g.copy()
        g[0:3], g[3], g[4:7] = att.k, att.yaw_w, att.limit
        return g

    @property
    def integral(self) -> Vec:
        return self.state[0:3]

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(
        self,
        rate: Vec,
        rate_sp: Vec,
        dt_s: float,
        landed: bool = False,
        saturated_positive: Vec | None = None,
        saturated_negative: Vec | None = None,
    ) -> Vec:
        none = np.zeros(3)
        return kern.rate_torque(
            np.asarray(rate, dtype=float),
            np.asarray(rate_sp, dtype=float),
            float(dt_s),
            bool(landed),
            none if saturated_positive is None else np.asarray(saturated_positive, dtype=float),
            none if saturated_negative is None else np.asarray(saturated_negative, dtype=float),
            self._g,
            self.state,
        )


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


def _weak_rows_zeroed(E: Vec) -> Vec:
    """Rows with no entry above 0.05 set to zero (``update_effectiveness_matrix_if_needed``:
    an axis with marginal authority is not controlled, so that it does not degrade the others)."""
    out = np.array(E, dtype=float)
    out[np.all(np.abs(out) <= 0.05, axis=1)] = 0.0
    return out


class ControlAllocator:
    """Normalised [torque; thrust] -> rotor outputs in [0, 1] and rotor speeds (module doc)."""

    def __init__(self, values: dict[str, float]) -> None:
        self.E = effectiveness(values)
        n = self.E.shape[1]
        self.failed = 0  # motors removed after a failure (CA_FAILURE_MODE 1), bit i: motor i+1
        mix = np.linalg.pinv(_weak_rows_zeroed(self.E))  # n x 6
        rp = []
        for col in (0, 1):
            k = int(np.sum(np.abs(mix[:, col]) > 1e-3))
            rp.append(math.sqrt(float(np.sum(mix[:, col] ** 2)) / (k / 2.0)) if k else 1.0)
        scale = np.ones(6)
        scale[0] = scale[1] = max(rp)
        scale[2] = float(mix[:, 2].max())
        # v1.14.3 ControlAllocationPseudoInverse::updateControlAllocationMatrixScale: each
        # thrust axis by the mean absolute entry of its own column over the actuators that
        # act on it (z first; an axis no actuator acts on takes z's scale), "for tilted
        # actuators"; the 2021 form shared one scale, the mean norm of the thrust rows
        eps = float(np.finfo(np.float32).eps)
        for axis in (5, 4, 3):
            entries = np.abs(mix[:, axis])
            k = int(np.sum(entries > eps))
            scale[axis] = float(entries.sum()) / k if k else scale[5]
        self.scale = scale
        mix_n = mix / scale
        mix_n[np.abs(mix_n) < 1e-3] = 0.0
        self.mix = mix_n
        self.n = n
        self.thr_mdl_fac = float(values.get("THR_MDL_FAC", 1.0))

    def remove_motors(self, mask: int) -> None:
        """The allocation without the motors of ``mask`` (0: every motor back), as v1.14's
        ``update_effectiveness_matrix_if_needed`` rebuilds it after a failure: their columns
        of the effectiveness zeroed, the pseudo-inverse recomputed, the normalisation of the
        whole vehicle kept (``updatePseudoInverse`` skips it after an actuator failure), so a
        setpoint means the same newtons; a removed motor's output is then 0 (stopped)."""
        E = self.E.copy()
        for i in range(self.n):
            if mask & (1 << i):
                E[:, i] = 0.0
        mix_n = np.linalg.pinv(_weak_rows_zeroed(E)) / self.scale
        mix_n[np.abs(mix_n) < 1e-3] = 0.0
        self.mix = mix_n
        self.failed = mask

    def normalise(self, torque_nm: Vec, thrust_n: Vec) -> tuple[Vec, Vec]:
        """Newtons and newton-metres (FRD) -> the allocator's normalised inputs."""
        return np.asarray(torque_nm) * self.scale[:3], np.asarray(thrust_n) * self.scale[3:]

    def allocate(self, torque_n: Vec, thrust_n: Vec) -> tuple[Vec, Vec, Vec]:
        """Outputs in [0, 1] (the thrust fraction x of each rotor) and where they clipped.

        Returns ``(x, clipped_high, clipped_low)``.
        """
        n = self.n
        x, hi, lo = np.empty(n), np.empty(n), np.empty(n)
        kern.allocate(
            self.mix,
            np.asarray(torque_n, dtype=float),
            np.asarray(thrust_n, dtype=float),
            x,
            hi,
            lo,
        )
        return x, hi != 0.0, lo != 0.0

    def saturation(self, clipped_high: Vec, clipped_low: Vec) -> tuple[Vec, Vec]:
        """Torque axes saturated positive / negative: an actuator at a limit that the axis'
        positive (negative) command pushes further (PX4's setSaturationStatus, simplified)."""
        pos, neg = np.empty(3), np.empty(3)
        hi, lo = (np.asarray(c, dtype=float) for c in (clipped_high, clipped_low))
        kern.saturation(self.mix, hi, lo, pos, neg)
        return pos != 0.0, neg != 0.0

    def output(self, x: Vec) -> Vec:
        """PX4's thrust model: the motor output for thrust fraction ``x`` (THR_MDL_FAC)."""
        return np.array([kern.thrust_output(float(v), self.thr_mdl_fac) for v in np.ravel(x)])


def hover_thrust(values: dict[str, float], mass_kg: float, g_m_s2: float = 9.80665) -> float:
    """The normalised collective thrust that holds the vehicle up (MPC_THR_HOVER): the weight
    in newtons through the allocator's z normalisation (on HR01, each rotor's thrust fraction)."""
    return float(mass_kg * g_m_s2 * ControlAllocator(values).scale[5])


# v1.14's metadata maxima of the gains tuned_gains sets (mc_att_control_params.c,
# mc_rate_control_params.c): MC_ROLL_P, MC_PITCH_P, MC_YAW_P; MC_*RATE_P; MC_ROLLRATE_D
ATTITUDE_P_MAX = (12.0, 12.0, 5.0)
RATE_P_MAX = (0.5, 0.6, 0.6)
ROLLRATE_D_MAX = 0.01


def tuned_gains(
    values: dict[str, float],
    inertia_kg_m2: Vec,
    rate_bandwidth_rad_s: float = 60.0,
    yaw_rate_bandwidth_rad_s: float = 30.0,
) -> tuple[AttitudeGains, RateGains]:
    """Attitude and rate gains for a vehicle, by a stated rule, inside PX4 v1.14's ranges
    (PX4's defaults fit a typical quadrotor, not a 3.5 kg tilted hexarotor).

    The rate loop is made a first-order loop of bandwidth ``w_r`` on roll and pitch and
    ``w_y`` on yaw: a normalised torque ``t_n`` gives the angular acceleration
    ``t_n / (scale J)``, so the loop's gain is ``w J scale`` (``scale`` the allocator's torque
    normalisation of these CA_* values).  ``I = 2 P`` (an integrator corner well below the
    bandwidth, as in PX4's defaults), ``D = P / 60`` on roll and pitch (the derivative's
    share in PX4's defaults), none on yaw; PX4's integral limit 0.3.  Where that gain is past
    MC_*RATE_P's range, MC_*RATE_K carries it (K multiplies P, I and D): K is the gain over
    half the range's maximum, rounded up to a tenth, so that P sits near the middle of its
    range.  The attitude gains are the ranges' maxima, MC_ROLL_P = MC_PITCH_P = 12 and
    MC_YAW_P = 5, with PX4's yaw weight 0.4.

    With the rotors' lag and IMU_GYRO_CUTOFF's and IMU_DGYRO_CUTOFF's filters, HR01's margins
    (:func:`mavlink_bridge.px4.margins.inner_loop_margins`, ``flightstack px4-params``) are
    about 64 deg and 28 dB on the roll and pitch rate loops, 49 deg and 14 dB on yaw's, and
    70 / 83 deg on the attitude loops.  ``w_r = 60 rad/s`` was first chosen by flying NT03
    through this loop without the filters (the HC needs a fast rate loop to track its
    attitude); ``w_y = 30`` keeps yaw's phase margin above 45 deg once the gyro filter's
    lag is in (at 60 it is 30 deg).  A real vehicle's noise and delays want a check on the
    bench before flight.
    """
    alloc = ControlAllocator(values)
    J = np.diag(np.asarray(inertia_kg_m2, dtype=float))
    band = np.array([rate_bandwidth_rad_s, rate_bandwidth_rad_s, yaw_rate_bandwidth_rad_s])
    gain = band * J * alloc.scale[:3]
    k = np.ones(3)
    for a in range(3):
        if gain[a] > RATE_P_MAX[a]:
            k[a] = math.ceil(10.0 * gain[a] / (RATE_P_MAX[a] / 2.0)) / 10.0
    p = gain / k
    rate = RateGains(
        p=(float(p[0]), float(p[1]), float(p[2])),
        i=(float(2 * p[0]), float(2 * p[1]), float(2 * p[2])),
        d=(float(p[0] / 60.0), float(p[1] / 60.0), 0.0),
        k=(float(k[0]), float(k[1]), float(k[2])),
    )
    att = AttitudeGains(
        roll_p=ATTITUDE_P_MAX[0], pitch_p=ATTITUDE_P_MAX[1], yaw_p=ATTITUDE_P_MAX[2]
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
        self.gains = self.rate.gains_vector(self.att)
        self.gains[23] = self.alloc.thr_mdl_fac
        # the setpoint (kernels.SETPOINT): mode 0 attitude / 1 rates, q_sp, rates_sp, yaw-rate
        # feed-forward, thrust; level attitude and no thrust until one is set
        self.sp = np.zeros(kern.SETPOINT)
        self.sp[1] = 1.0
        self.sat = np.zeros(6)  # the last allocation's saturated axes: positive, negative
        self.last_x = np.zeros(self.alloc.n)
        self.u_hold = np.zeros(self.alloc.n)  # the last command, held between updates [Hz^2]

    def set_attitude(self, q_sp: Vec, thrust_n: Vec, yawspeed_ff_rad_s: float = 0.0) -> None:
        self.sp[0] = 0.0
        self.sp[1:5] = q_sp
        self.sp[8] = yawspeed_ff_rad_s
        self.sp[9:12] = thrust_n

    def set_rates(self, rates_sp: Vec, thrust_n: Vec) -> None:
        self.sp[0] = 1.0
        self.sp[5:8] = rates_sp
        self.sp[9:12] = thrust_n

    def update(self, q: Vec, rates: Vec, dt_s: float, landed: bool = False) -> Vec:
        self.u_hold = kern.inner_update(
            np.asarray(q, dtype=float),
            np.asarray(rates, dtype=float),
            float(dt_s),
            bool(landed),
            self.sp,
            self.gains,
            self.alloc.mix,
            self.w_max,
            self.rate.state,
            self.sat,
            self.last_x,
        )
        return self.u_hold

    def fly(self, sim: Any, n: int, phase: int, every: int, dt_s: float) -> None:
        """``n`` physics steps of ``sim`` (a compiled-engine :class:`dynamics.simulator.
        Simulator`) with this loop run before step ``i`` whenever ``(phase + i) % every == 0``
        from the plant's own attitude and rates (``dt_s`` its period), its command held in
        between: one kernel call, the same numbers as a Python loop of :meth:`update` and
        ``sim.step``."""
        k = sim.kernel_args
        k["flags"][5] = sim.on_ground
        winds = sim.winds(n)
        speed = sim.motors.speed_hz = np.array(sim.motors.speed_hz, dtype=float)
        q, v, u, touch, at = kern.inner_plant_steps(
            n, phase, every, dt_s, sim.q, sim.v, self.u_hold, speed, k["motors"], k["A"],
            k["aero"], winds, k["torque_B"], k["body"], k["J"], k["J_inv"], k["g_W"], k["flags"],
            self.sp, self.gains, self.alloc.mix, self.w_max, self.rate.state, self.sat,
            self.last_x,
        )  # fmt: skip
        sim.after_steps(q, v, u, touch, at, n)
