"""The estimator stand-in: what PX4's EKF2 hands the rest of PX4, from an IMU and external vision.

This is not EKF2.  It is a small, documented filter with EKF2's interface and its handling of
time, so that the vehicle's ODOMETRY, its position controller and its commander see what they
would see on a Pixhawk flying on motion capture:

* **The IMU** (:class:`Imu`) integrates the true motion over each sample interval into a delta
  angle and a delta velocity in the body frame (FRD), as PX4's ``vehicle_imu`` publishes them
  at IMU_INTEG_RATE, with white noise of the Pixhawk 4's ICM-20689 (typical values of its
  datasheet DS-000143: rate noise 0.008 deg/s/sqrt(Hz), acceleration noise 100 ug/sqrt(Hz)).
  Bias, vibration and clipping are not modelled.
* **The delayed horizon.**  EKF2 fuses each measurement at the time it was taken: its state runs
  behind the present by the largest sensor delay, and an output predictor carries it forward
  to the present with the buffered IMU samples.  A vision sample's time is the time the
  companion stamped it with, less EKF2_EV_DELAY and half a filter period
  (``EstimatorInterface::setExtVisionData``, estimator_interface.cpp of v1.14); it is fused
  when the delayed state reaches that time (``Ekf::controlExternalVisionFusion``,
  ev_control.cpp: ``pop_first_older_than(_time_delayed_us)``).  The horizon is EKF2's
  (``initialise_interface``): the largest delay of the sensors in use (10 ms at least, the
  sensor interval; EKF2_EV_DELAY with vision; EKF2_GPS_DELAY when EKF2_GPS_CTRL enables a GPS),
  plus half a filter period and one IMU interval here for the sample boundaries.  A sample
  that comes later than the horizon is fused at once, late, as EKF2 fuses it.  The output is
  the delayed state propagated again through the buffered samples (EKF2 tracks it with a
  complementary filter instead).
* **The filter.**  Position and velocity: one linear Kalman filter per NED axis, driven by the
  IMU's acceleration (rotated by the estimated attitude, gravity removed), process noise
  EKF2_ACC_NOISE, corrected by vision positions with the variance the message gives or
  EKF2_EVP_NOISE squared when it gives none, innovations beyond EKF2_EV_POS_GATE standard
  deviations refused.  Attitude: the gyro's delta angles, corrected towards the vision
  attitude by a scalar Kalman gain (EKF2_GYR_NOISE against EKF2_EVA_NOISE).  EKF2 observes
  tilt through its velocity and position innovations and takes only yaw from vision; this
  filter takes the whole attitude from vision, which indoors on motion capture differs by
  less than the motion capture's own noise.
* **Which vision is used** follows EKF2_EV_CTRL (bit 0 horizontal position, bit 1 vertical
  position, bit 3 yaw; bit 2, velocity, is not used: the stack forwards poses).  Fusion starts
  only when two samples arrive less than EV_MAX_INTERVAL (0.2 s, ev_control.cpp) apart; the
  position then resets to the vision position (``reset_counter`` counts it, as ODOMETRY's).
* **Validity**: the local position is valid while horizontal vision was fused within
  EKF2_NOAID_TOUT (``Ekf::isHorizontalAidingActive`` and the dead-reckoning timeout); without
  aiding the filter dead-reckons on the IMU and reports it invalid, with the position variance
  it would have under EKF2's fake-position fusion (EKF2_NOAID_NOISE squared).

Everything is in PX4's frames: NED positions and velocities, body FRD rates, quaternions
body -> NED.  Times are vehicle time in microseconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frames import quat_conj, quat_mul, quat_to_rot

Vec = NDArray[Any]
G_NED = np.array([0.0, 0.0, 9.80665])
EV_MAX_INTERVAL_US = 200_000  # ev_control.cpp: samples further apart do not start fusion
EV_CTRL_HPOS, EV_CTRL_VPOS, EV_CTRL_VEL, EV_CTRL_YAW = 1, 2, 4, 8
SENSOR_INTERVAL_MAX_MS = 10.0  # EKF2's least horizon (its sensor_interval_max_ms)


# EKF2_PREDICT_US as ImuDownSampler::reset constrains it (imu_down_sampler.cpp, v1.14)
PREDICT_US_MIN, PREDICT_US_MAX = 1_000, 100_000


def _roundf(x: float) -> int:
    """C's roundf for the positive ratios here: halves away from zero."""
    return int(math.floor(x + 0.5))


def ekf2_samples_per_update(imu_integ_rate_hz: float, predict_us: float) -> int:
    """How many ``vehicle_imu`` samples (one per 1/IMU_INTEG_RATE) EKF2 sums into one filter
    update: v1.14's ``ImuDownSampler::reset`` (src/modules/ekf2/EKF/imu_down_sampler.cpp),
    ``_required_samples = max((int)roundf(target_dt_s / _delta_ang_dt_avg), 1)`` in float32,
    the target EKF2_PREDICT_US constrained to 1-100 ms and the average interval that of a
    steady IMU.  At IMU_INTEG_RATE 250 the default 10 ms is 2.4999998 samples: 2, so 125 Hz."""
    f = np.float32
    target_dt_s = f(min(max(int(predict_us), PREDICT_US_MIN), PREDICT_US_MAX)) * f(1e-6)
    dt_avg = f(1.0) / f(imu_integ_rate_hz)
    return max(_roundf(float(f(target_dt_s / dt_avg))), 1)


def ekf2_update_hz(imu_integ_rate_hz: float, predict_us: float) -> float:
    """The rate EKF2 updates, and so publishes ``vehicle_odometry`` (``EKF2::Run``: after each
    ``_ekf.update()`` that ran a filter step, ``PublishOdometry``), for a steady IMU: the
    fastest PX4 can send ODOMETRY, whatever SET_MESSAGE_INTERVAL asked.  ``ImuDownSampler::
    update`` returns a sample once the required count is summed (its other condition, the
    summed time past ``_target_dt_s``, is reached at the same sample for a steady IMU)."""
    return imu_integ_rate_hz / ekf2_samples_per_update(imu_integ_rate_hz, predict_us)


@dataclass(frozen=True)
class ImuNoise:
    """White noise densities of the Pixhawk 4's IMU (ICM-20689, typical datasheet values)."""

    gyro_rad_s_rthz: float = math.radians(0.008)
    accel_m_s2_rthz: float = 100e-6 * 9.80665

    def __post_init__(self) -> None:
        for name in ("gyro_rad_s_rthz", "accel_m_s2_rthz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a non-negative density, got {v!r}")


@dataclass(frozen=True)
class ImuSample:
    """One integrated IMU sample: over ``dt_s`` ending at ``t_us``, the delta angle [rad] and
    delta velocity [m/s] in body FRD (the specific force integrated: gravity not in it)."""

    t_us: int
    dt_s: float
    delta_angle: Vec
    delta_velocity: Vec


class Imu:
    """The simulated IMU: true motion between two instants -> an :class:`ImuSample`."""

    def __init__(self, noise: ImuNoise | None, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng

    def sample(
        self, t_us: int, dt_s: float, q0: Vec, q1: Vec, v0_ned: Vec, v1_ned: Vec
    ) -> ImuSample:
        """``q0``, ``q1`` (body FRD -> NED) and ``v0``, ``v1`` (NED) at the interval's ends."""
        dq = quat_mul(quat_conj(q0), q1)
        if dq[0] < 0.0:
            dq = -dq
        s = float(np.linalg.norm(dq[1:]))
        angle = 2.0 * math.atan2(s, float(dq[0]))
        dang = dq[1:] * (angle / s) if s > 1e-12 else 2.0 * dq[1:]
        # the specific force integrated, in the body frame at the interval's middle
        q_mid = quat_mul(q0, _quat_exp(0.5 * dang))
        dvel = quat_to_rot(q_mid).T @ (v1_ned - v0_ned - G_NED * dt_s)
        if self.noise is not None and dt_s > 0.0:
            # a density n [unit/sqrt(Hz)] integrated over dt: standard deviation n * sqrt(dt)
            root = math.sqrt(dt_s)
            dang = dang + self.rng.standard_normal(3) * self.noise.gyro_rad_s_rthz * root
            dvel = dvel + self.rng.standard_normal(3) * self.noise.accel_m_s2_rthz * root
        return ImuSample(int(t_us), float(dt_s), dang, dvel)


@dataclass(frozen=True)
class EstimatorParams:
    """The EKF2_* values the filter reads (PX4 v1.14's names; units of PX4's)."""

    ev_ctrl: int = 15  # EKF2_EV_CTRL (v1.14 default)
    ev_delay_ms: float = 0.0  # EKF2_EV_DELAY
    evp_noise_m: float = 0.1  # EKF2_EVP_NOISE
    eva_noise_rad: float = 0.1  # EKF2_EVA_NOISE
    ev_pos_gate_sd: float = 5.0  # EKF2_EV_POS_GATE
    acc_noise_m_s2: float = 0.35  # EKF2_ACC_NOISE
    gyr_noise_rad_s: float = 0.015  # EKF2_GYR_NOISE
    noaid_tout_us: int = 5_000_000  # EKF2_NOAID_TOUT
    noaid_noise_m: float = 10.0  # EKF2_NOAID_NOISE
    predict_us: int = 10_000  # EKF2_PREDICT_US: the filter period (half of it shifts a sample)
    gps_ctrl: int = 7  # EKF2_GPS_CTRL (a GPS in use makes the horizon EKF2_GPS_DELAY)
    gps_delay_ms: float = 110.0  # EKF2_GPS_DELAY

    @classmethod
    def from_table(cls, table: Any) -> EstimatorParams:
        """From a :class:`~.params.ParamTable` (its EKF2_* entries; PX4's defaults for others)."""

        def get(name: str, default: float) -> float:
            return float(table[name]) if name in table else default

        d = cls()
        return cls(
            ev_ctrl=int(get("EKF2_EV_CTRL", d.ev_ctrl)),
            ev_delay_ms=get("EKF2_EV_DELAY", d.ev_delay_ms),
            evp_noise_m=get("EKF2_EVP_NOISE", d.evp_noise_m),
            eva_noise_rad=get("EKF2_EVA_NOISE", d.eva_noise_rad),
            ev_pos_gate_sd=get("EKF2_EV_POS_GATE", d.ev_pos_gate_sd),
            acc_noise_m_s2=get("EKF2_ACC_NOISE", d.acc_noise_m_s2),
            gyr_noise_rad_s=get("EKF2_GYR_NOISE", d.gyr_noise_rad_s),
            noaid_tout_us=int(get("EKF2_NOAID_TOUT", d.noaid_tout_us)),
            noaid_noise_m=get("EKF2_NOAID_NOISE", d.noaid_noise_m),
            predict_us=int(get("EKF2_PREDICT_US", d.predict_us)),
            gps_ctrl=int(get("EKF2_GPS_CTRL", d.gps_ctrl)),
            gps_delay_ms=get("EKF2_GPS_DELAY", d.gps_delay_ms),
        )

    @property
    def max_delay_ms(self) -> float:
        """EKF2's fusion horizon behind the present (``initialise_interface``)."""
        delay = SENSOR_INTERVAL_MAX_MS
        if self.ev_ctrl:
            delay = max(delay, self.ev_delay_ms)
        if self.gps_ctrl:
            delay = max(delay, self.gps_delay_ms)
        return delay


@dataclass(frozen=True)
class VisionSample:
    """External vision as PX4's receiver passes it on (ODOMETRY LOCAL_FRD/NED or
    VISION_POSITION_ESTIMATE): the companion's timestamp, NED position, attitude body FRD ->
    NED (None: no attitude) and the position variances (NaN: none given)."""

    t_us: int
    p_ned: Vec
    q: Vec | None = None
    p_var: Vec = field(default_factory=lambda: np.full(3, np.nan))


@dataclass(frozen=True)
class Estimate:
    """What the estimator publishes (``vehicle_odometry`` and the validity flags of
    ``vehicle_local_position``)."""

    t_us: int
    p_ned: Vec
    v_ned: Vec
    q: Vec
    w_frd: Vec
    p_var: Vec
    att_var: float
    xy_valid: bool
    z_valid: bool
    reset_counter: int

    @property
    def eph_m(self) -> float:
        return math.sqrt(max(0.0, float(self.p_var[0] + self.p_var[1])))


class _Nav:
    """The filter's state at one instant (position, velocity, attitude and their variances)."""

    __slots__ = ("t_us", "p", "v", "q", "P", "att_var")

    def __init__(self, t_us: int, p: Vec, v: Vec, q: Vec, P: Vec, att_var: float) -> None:
        self.t_us, self.p, self.v, self.q, self.P, self.att_var = t_us, p, v, q, P, att_var

    def copy(self) -> _Nav:
        return _Nav(
            self.t_us, self.p.copy(), self.v.copy(), self.q.copy(), self.P.copy(), self.att_var
        )

    def predict(self, imu: ImuSample, acc_noise: float, gyr_noise: float, cov: bool = True) -> None:
        """One IMU sample (scalar arithmetic: this runs a few times per vehicle tick);
        ``cov`` False: the state only (the output predictor's pass)."""
        dt = imu.dt_s
        ax, ay, az = imu.delta_angle.tolist()
        w, x, y, z = self.q.tolist()
        # the attitude at the sample's middle (half the delta angle) and at its end
        q0 = (w, x, y, z)
        mw, mx, my, mz = _qmul(q0, _qexp(0.5 * ax, 0.5 * ay, 0.5 * az))
        nw, nx, ny, nz = _qmul(q0, _qexp(ax, ay, az))
        n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self.q = np.array([nw / n, nx / n, ny / n, nz / n])
        # the delta velocity rotated to NED at the middle attitude, gravity added
        vx, vy, vz = imu.delta_velocity.tolist()
        dvx, dvy, dvz = _rotate(mw, mx, my, mz, vx, vy, vz)
        dvz += 9.80665 * dt
        p, v = self.p, self.v
        p0, p1, p2 = p.tolist()
        v0, v1, v2 = v.tolist()
        self.p = np.array(
            [p0 + (v0 + 0.5 * dvx) * dt, p1 + (v1 + 0.5 * dvy) * dt, p2 + (v2 + 0.5 * dvz) * dt]
        )
        self.v = np.array([v0 + dvx, v1 + dvy, v2 + dvz])
        self.t_us = imu.t_us
        if not cov:
            return
        # per axis [p, v]: F = [[1, dt], [0, 1]], the velocity noise (acc_noise dt)^2 entering
        # through G = [dt/2, 1]
        P = self.P  # shape (3, 2, 2)
        p00, p01, p11 = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
        qv = (acc_noise * dt) ** 2
        n00 = p00 + 2 * dt * p01 + dt * dt * p11 + 0.25 * dt * dt * qv
        n01 = p01 + dt * p11 + 0.5 * dt * qv
        n11 = p11 + qv
        P[:, 0, 0], P[:, 0, 1], P[:, 1, 0], P[:, 1, 1] = n00, n01, n01, n11
        self.att_var += (gyr_noise * dt) ** 2


Quat = tuple[float, float, float, float]


def _qexp(x: float, y: float, z: float) -> Quat:
    """The unit quaternion of the rotation vector (x, y, z)."""
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), x * s, y * s, z * s)


def _qmul(p: Quat, q: Quat) -> Quat:
    """The Hamilton product ``p * q``."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def _rotate(
    w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float
) -> tuple[float, float, float]:
    """The vector (vx, vy, vz) rotated by the unit quaternion (w, x, y, z)."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (
        (1 - 2 * (yy + zz)) * vx + 2 * (xy - wz) * vy + 2 * (xz + wy) * vz,
        2 * (xy + wz) * vx + (1 - 2 * (xx + zz)) * vy + 2 * (yz - wx) * vz,
        2 * (xz - wy) * vx + 2 * (yz + wx) * vy + (1 - 2 * (xx + yy)) * vz,
    )


class Estimator:
    """The stand-in's delayed filter and its output (module docstring)."""

    def __init__(self, params: EstimatorParams, imu_interval_us: int) -> None:
        self.params = params
        self.imu_interval_us = max(1, int(imu_interval_us))
        self.set_params(params)  # and the delayed horizon (module docstring)
        self._imu: deque[ImuSample] = deque()
        self._vision: deque[VisionSample] = deque()
        self._nav: _Nav | None = None
        self._last_imu: ImuSample | None = None
        self._prev_vision_t: int | None = None
        self._last_vision_push_t: int | None = None
        self.fusing = False  # horizontal vision fusion active
        self.fusing_z = False
        self._last_hpos_us = -(10**18)
        self._last_vpos_us = -(10**18)
        self.reset_counter = 0
        self.rejected = 0  # vision samples refused (gate, too old, out of order)
        self.fused = 0
        self._out: Estimate | None = None
        self._onav: _Nav | None = None  # the output predictor's state (at the present)
        self._rebuild = True  # re-propagate it from the delayed state (start, reset)

    def set_params(self, params: EstimatorParams) -> None:
        """New EKF2_* values (a PARAM_SET); the horizon follows (EKF2 sizes its buffers at
        start-up; here a change takes effect at once)."""
        self.params = params
        self.horizon_us = (
            int(round(params.max_delay_ms * 1000 + params.predict_us / 2)) + self.imu_interval_us
        )

    def restart(self, t_us: int, p_ned: Vec, q: Vec) -> Estimate:
        """Start again from a known pose at rest, aided (the lockstep vehicle's start of a
        flight: what the filter converges to on the ground, without the wall-clock history
        before it, so that a lockstep flight repeats to the last digit)."""
        p = self.params
        var = p.evp_noise_m**2
        P = np.zeros((3, 2, 2))
        P[:, 0, 0] = var
        P[:, 1, 1] = var
        self._nav = _Nav(int(t_us), np.asarray(p_ned, dtype=float).copy(), np.zeros(3),
                         np.asarray(q, dtype=float).copy(), P, p.eva_noise_rad**2)  # fmt: skip
        self._imu.clear()
        self._vision.clear()
        self._prev_vision_t = int(t_us)  # vision stamped before this is refused
        self.fusing = bool(p.ev_ctrl & EV_CTRL_HPOS)
        self.fusing_z = bool(p.ev_ctrl & EV_CTRL_VPOS)
        self._last_hpos_us = self._last_vpos_us = int(t_us)
        dt = self.imu_interval_us * 1e-6
        self._last_imu = ImuSample(int(t_us), dt, np.zeros(3), np.zeros(3))  # at rest
        self._rebuild = True
        self._out = self._output()
        return self._out

    # --- inputs -------------------------------------------------------------------------------

    def push_vision(self, sample: VisionSample) -> bool:
        """Buffer a vision sample at its fusion time (False: refused, counted)."""
        p = self.params
        if p.ev_ctrl & (EV_CTRL_HPOS | EV_CTRL_VPOS | EV_CTRL_YAW) == 0:
            return False
        t = int(sample.t_us - p.ev_delay_ms * 1000 - p.predict_us / 2)
        newest = self._vision[-1].t_us if self._vision else self._prev_vision_t
        if not np.all(np.isfinite(sample.p_ned)) or (newest is not None and t <= newest):
            self.rejected += 1
            return False
        self._vision.append(VisionSample(t, sample.p_ned, sample.q, sample.p_var))
        return True

    def predict(self, imu: ImuSample) -> Estimate:
        """One IMU sample: the delayed state advances to the horizon, fuses what is due there,
        and the output is carried to the sample's time.  Returns the new output."""
        if self._nav is None:
            self._nav = _Nav(
                imu.t_us, np.zeros(3), np.zeros(3), _tilt_from_accel(imu), _initial_cov(), 0.01
            )
            self._last_imu = imu
            self._out = self._output()
            return self._out
        self._imu.append(imu)
        self._last_imu = imu
        nav = self._nav
        p = self.params
        onav = self._onav
        if onav is not None:
            onav.predict(imu, p.acc_noise_m_s2, p.gyr_noise_rad_s, cov=False)
        horizon = imu.t_us - self.horizon_us
        while self._imu and self._imu[0].t_us <= horizon:
            s = self._imu.popleft()
            nav.predict(s, p.acc_noise_m_s2, p.gyr_noise_rad_s)
            while self._vision and self._vision[0].t_us <= nav.t_us:
                before = (nav.p.copy(), nav.v.copy(), nav.q.copy())
                self._fuse(self._vision.popleft())
                if onav is not None and not self._rebuild:
                    _carry(onav, nav, *before)
            self._no_aid_bound()
        self._out = self._output()
        return self._out

    # --- fusion -------------------------------------------------------------------------------

    def _fuse(self, ev: VisionSample) -> None:
        nav = self._nav
        assert nav is not None
        p = self.params
        prev = self._prev_vision_t
        self._prev_vision_t = ev.t_us
        starting = prev is not None and ev.t_us - prev < EV_MAX_INTERVAL_US
        var = np.where(np.isfinite(ev.p_var), ev.p_var, 0.0)
        var = np.maximum(var, p.evp_noise_m**2)
        want_h = bool(p.ev_ctrl & EV_CTRL_HPOS)
        want_v = bool(p.ev_ctrl & EV_CTRL_VPOS)
        if (want_h and not self.fusing) or (want_v and not self.fusing_z):
            if not starting:
                return  # fusion starts on two samples close enough together
            # the reset EKF2 makes when vision fusion starts: position (and yaw) to vision's
            axes = [i for i, on in ((0, want_h and not self.fusing), (1, want_h and not self.fusing),
                                     (2, want_v and not self.fusing_z)) if on]  # fmt: skip
            for i in axes:  # a position reset: its variance the measurement's, uncorrelated
                nav.p[i] = ev.p_ned[i]
                nav.P[i, 0, 0] = var[i]
                nav.P[i, 0, 1] = nav.P[i, 1, 0] = 0.0
            if ev.q is not None and p.ev_ctrl & EV_CTRL_YAW:
                nav.q = np.asarray(ev.q, dtype=float).copy()
                nav.att_var = p.eva_noise_rad**2
            self.fusing = self.fusing or want_h
            self.fusing_z = self.fusing_z or want_v
            self.reset_counter += 1
            self._rebuild = True
        for i, on in ((0, want_h), (1, want_h), (2, want_v)):
            if not on:
                continue
            innov = float(ev.p_ned[i] - nav.p[i])
            s = float(nav.P[i, 0, 0] + var[i])
            if innov * innov > p.ev_pos_gate_sd**2 * s:
                self.rejected += 1
                continue
            k0, k1 = nav.P[i, 0, 0] / s, nav.P[i, 1, 0] / s
            nav.p[i] += k0 * innov
            nav.v[i] += k1 * innov
            P = nav.P[i].copy()
            nav.P[i] = P - np.outer([k0, k1], P[0])
        if want_h:
            self._last_hpos_us = nav.t_us
        if want_v:
            self._last_vpos_us = nav.t_us
        if ev.q is not None and p.ev_ctrl & EV_CTRL_YAW:
            r = p.eva_noise_rad**2
            k = nav.att_var / (nav.att_var + r)
            err = quat_mul(quat_conj(nav.q), np.asarray(ev.q, dtype=float))
            if err[0] < 0.0:
                err = -err
            nav.q = quat_mul(nav.q, _quat_exp(k * 2.0 * err[1:]))
            nav.q /= float(np.linalg.norm(nav.q))
            nav.att_var *= 1.0 - k
        self.fused += 1

    def _no_aid_bound(self) -> None:
        """Aiding lost for EKF2_NOAID_TOUT: vision fusion stops (it has to start again), and the
        position variance is what EKF2's fake-position fusion keeps it at."""
        nav = self._nav
        assert nav is not None
        tout = self.params.noaid_tout_us
        if self.fusing and nav.t_us - self._last_hpos_us > tout:
            self.fusing = False
        if self.fusing_z and nav.t_us - self._last_vpos_us > tout:
            self.fusing_z = False

    # --- output -------------------------------------------------------------------------------

    def _output(self) -> Estimate:
        nav = self._nav
        assert nav is not None and self._last_imu is not None
        p = self.params
        if self._onav is None or self._rebuild:
            # the output predictor from the delayed state: the buffered samples again (at the
            # start and after a reset); between, it runs on each sample and takes each fusion's
            # correction carried to the present (:func:`_carry`), as EKF2's does
            out = nav.copy()
            for s in self._imu:
                out.predict(s, p.acc_noise_m_s2, p.gyr_noise_rad_s, cov=False)
            self._onav, self._rebuild = out, False
        out = self._onav
        imu = self._last_imu
        w = imu.delta_angle / imu.dt_s if imu.dt_s > 0 else np.zeros(3)
        p_var = nav.P[:, 0, 0].copy()
        if not self.fusing:
            p_var[:2] = max(p.noaid_noise_m**2, float(p_var[:2].max()))
        if not self.fusing_z:
            p_var[2] = max(p.noaid_noise_m**2, float(p_var[2]))
        return Estimate(
            t_us=imu.t_us,
            p_ned=out.p.copy(),
            v_ned=out.v.copy(),
            q=out.q.copy(),
            w_frd=w,
            p_var=p_var,
            att_var=nav.att_var,
            xy_valid=self.fusing,
            z_valid=self.fusing_z,
            reset_counter=self.reset_counter,
        )

    @property
    def output(self) -> Estimate | None:
        return self._out

    @property
    def local_position_valid(self) -> bool:
        return self.fusing and self.fusing_z


def _carry(out: _Nav, nav: _Nav, p0: Vec, v0: Vec, q0: Vec) -> None:
    """A fusion moved the delayed state from (p0, v0, q0) to ``nav``'s: the same correction at
    the present (the position's with the velocity's over the horizon; the attitude's turned on
    in the world frame)."""
    dv = nav.v - v0
    out.p = out.p + (nav.p - p0) + dv * ((out.t_us - nav.t_us) * 1e-6)
    out.v = out.v + dv
    dq = quat_mul(nav.q, quat_conj(q0))
    q = quat_mul(dq, out.q)
    out.q = q / float(np.linalg.norm(q))


def _quat_exp(rotvec: Vec) -> Vec:
    """The unit quaternion of a rotation vector."""
    a = float(np.linalg.norm(rotvec))
    if a < 1e-12:
        return np.array([1.0, 0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2]])
    s = math.sin(0.5 * a) / a
    return np.array([math.cos(0.5 * a), rotvec[0] * s, rotvec[1] * s, rotvec[2] * s])


def _tilt_from_accel(imu: ImuSample) -> Vec:
    """EKF2's initial attitude: tilt from the measured specific force, yaw zero."""
    f = -imu.delta_velocity  # at rest the specific force is up: its opposite is NED down
    n = float(np.linalg.norm(f))
    if n < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = f / n  # the NED down axis seen in the body frame
    roll = math.atan2(d[1], d[2])
    pitch = -math.asin(max(-1.0, min(1.0, d[0])))
    cr, sr, cp, sp = (
        math.cos(roll / 2),
        math.sin(roll / 2),
        math.cos(pitch / 2),
        math.sin(pitch / 2),
    )
    return np.array([cr * cp, sr * cp, cr * sp, -sr * sp])


def _initial_cov() -> Vec:
    P = np.zeros((3, 2, 2))
    P[:, 0, 0] = 1.0
    P[:, 1, 1] = 0.25
    return P
