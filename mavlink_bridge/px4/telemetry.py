"""The telemetry a PX4 vehicle streams, encoded from the simulated vehicle's state.

What each link streams, and when, is :mod:`.streams`' (PX4's modes and scheduling); this
module encodes the messages.  MAV_CMD_REQUEST_MESSAGE sends one message once.

Geodetic positions: ``--home LAT,LON,ALT`` is the geodetic point of the take-off position
(the vehicle's start), the default PX4 SITL's (47.397742, 8.545594, 488 m); local NED offsets
from it become latitude/longitude/altitude with pymap3d (WGS-84; the altitude is treated as
AMSL, with no geoid model).  The battery is a documented simple model (:class:`Battery`).
"""

from __future__ import annotations

import importlib.metadata
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.frames import (
    enu_to_ned,
    euler_zyx_from_quat,
    flu_to_frd,
    q_enu_flu_to_ned_frd,
    quat_to_rot,
)
from dynamics.model import VehicleModel
from dynamics.state import State
from mavlink_bridge.px4.streams import STREAMABLE

m2 = mavlink2
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)

ODOMETRY = m2.MAVLINK_MSG_ID_ODOMETRY
ESC_INFO = 290  # mavlink_bridge.dialect adds both to pymavlink's common (.esc encodes them)
ESC_STATUS = 291
# what MAV_CMD_REQUEST_MESSAGE can ask for (besides the streams)
ON_REQUEST = frozenset({m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, *STREAMABLE})

SENSORS = (
    m2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | m2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | m2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | m2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | m2.MAV_SYS_STATUS_SENSOR_GPS
    | m2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | m2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | m2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | m2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | m2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | m2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | m2.MAV_SYS_STATUS_AHRS
    | m2.MAV_SYS_STATUS_SENSOR_BATTERY
    | m2.MAV_SYS_STATUS_PREARM_CHECK
)
# No geofence is present or enabled, and none is breached: the bit is set in health only
# (ground stations report a breach when a fence's health bit is clear).
HEALTH = SENSORS | m2.MAV_SYS_STATUS_GEOFENCE

# Honest capabilities: what this vehicle answers (no missions, no FTP, no offboard setpoint
# messages other than HIL_ACTUATOR_CONTROLS yet).
CAPABILITIES = (
    m2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | m2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | m2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
)


def version_word() -> int:
    """AUTOPILOT_VERSION.flight_sw_version of this package: major<<24 | minor<<16 | patch<<8 | type.

    The vehicle reports its own version (it is not PX4 firmware), type "dev" (0).
    """
    try:
        text = importlib.metadata.version("hr01-flightstack")
    except importlib.metadata.PackageNotFoundError:
        return 0
    nums = [int(x) for x in re.findall(r"\d+", text)[:3]] + [0, 0, 0]
    return (nums[0] & 0xFF) << 24 | (nums[1] & 0xFF) << 16 | (nums[2] & 0xFF) << 8


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT_M`` -> floats, checked (latitude ±90, longitude ±180, altitude sane)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"expected LAT,LON,ALT_M (e.g. 47.397742,8.545594,488), got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected three numbers LAT,LON,ALT_M, got {text!r}") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt)):
        raise ValueError(f"home must be finite, got {text!r}")
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 9000.0):
        raise ValueError(f"home out of range (lat ±90, lon ±180, alt -500..9000 m): {text!r}")
    if lat == 0.0 and lon == 0.0:
        raise ValueError("home 0,0 is ignored by QGroundControl; give a real place")
    return lat, lon, alt


@dataclass
class Battery:
    """A simple battery: 6S LiPo, 5 Ah, a linear open-circuit voltage and 20 mOhm.

    Current from the rotors' shaft power (drag torque c_tau u times the speed 2 pi sqrt(u),
    summed) over a 75 % motor+ESC efficiency, plus 5 W of avionics.  Not a cell model: it
    gives a ground station a plausible, falling voltage and a remaining charge.
    """

    cells: int = 6
    capacity_mah: float = 5000.0
    resistance_ohm: float = 0.02
    efficiency: float = 0.75
    avionics_w: float = 5.0
    consumed_mah: float = 0.0
    current_a: float = 0.0
    voltage_v: float = field(default=25.2)

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    def update(self, dt_s: float, vehicle: VehicleModel, u_hz2: np.ndarray) -> None:
        u = np.maximum(np.asarray(u_hz2, dtype=float), 0.0)
        c_tau = np.abs([r.torque_coeff_nm_per_hz2 for r in vehicle.rotors])
        power = float(np.sum(c_tau * u * 2.0 * math.pi * np.sqrt(u))) / self.efficiency
        ocv = self.cells * (3.5 + 0.7 * self.remaining)
        self.current_a = (power + self.avionics_w) / max(ocv, 1.0)
        self.voltage_v = ocv - self.current_a * self.resistance_ohm
        self.consumed_mah += self.current_a * dt_s / 3.6


@dataclass(frozen=True)
class Snapshot:
    """What the encoders need from the vehicle at one instant."""

    t_s: float
    state: State
    armed: bool
    landed_state: int
    battery: Battery
    load: float = 0.0  # share of the control period the vehicle spends computing
    prearm_ok: bool = True  # the arming checks pass (SYS_STATUS' PREARM_CHECK health bit)
    # what the streams of v1.14's further topics read (None: the topic is not published)
    imu: Any = None  # the last IMU sample (.estimator.ImuSample): HIGHRES_IMU
    outputs: Any = None  # each motor's output in [0, 1] (actuator_outputs): SERVO_OUTPUT_RAW
    attitude_sp: Any = None  # (q body -> NED, thrust FRD (3,)): ATTITUDE_TARGET
    position_sp: Any = None  # (position NED (3,), velocity NED (3,), yaw): POSITION_TARGET_*
    xy_valid: bool = True  # the estimator's local position validity (ESTIMATOR_STATUS)
    z_valid: bool = True
    gps: bool = False  # a GPS fused: a global position, an origin and a set clock
    time_unix_s: float = 0.0  # the host's clock when the vehicle's is set (SYSTEM_TIME)


class Geodetic:
    """Local ENU positions relative to home <-> WGS-84 (pymap3d)."""

    def __init__(self, home: tuple[float, float, float], home_enu_m: np.ndarray) -> None:
        self.lat0, self.lon0, self.alt0 = home
        self.home_enu = np.asarray(home_enu_m, dtype=float)

    def geodetic(self, p_enu: np.ndarray) -> tuple[float, float, float]:
        d = np.asarray(p_enu, dtype=float) - self.home_enu
        lat, lon, alt = pymap3d.enu2geodetic(d[0], d[1], d[2], self.lat0, self.lon0, self.alt0)
        return float(lat), float(lon), float(alt)


# the magnetic field at PX4 SITL's home (Zurich; WMM: 0.21 G north, 0.01 G east, 0.43 G down)
MAG_NED_GAUSS = np.array([0.21, 0.01, 0.43])
# HIGHRES_IMU's fields_updated: accelerometer, gyro, magnetometer (9 bits) and the
# barometer's absolute pressure, pressure altitude and temperature (HIGHRES_IMU.hpp)
HIGHRES_FIELDS = 0x1FF | (1 << 9) | (1 << 11) | (1 << 12)
PWM_MIN, PWM_MAX, PWM_DISARMED = 1000, 2000, 900


def isa_pressure_hpa(altitude_m: float) -> float:
    """The ISA troposphere's pressure at ``altitude_m`` [hPa] (1013.25 at sea level)."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_m) ** 5.25588


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


class Encoder:
    """Builds each telemetry message of a snapshot."""

    def __init__(self, vehicle: VehicleModel, geo: Geodetic, uid: int = 0) -> None:
        self.vehicle = vehicle
        self.geo = geo
        self.uid = uid
        self._ping_seq = -1

    def message(self, msg_id: int, s: Snapshot) -> Any | None:
        build = {
            m2.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            m2.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            m2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            m2.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            m2.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda _s: self.autopilot_version(),
            m2.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            m2.MAVLINK_MSG_ID_ALTITUDE: self.altitude,
            m2.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            m2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            m2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            m2.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            m2.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self.estimator_status,
            m2.MAVLINK_MSG_ID_VIBRATION: self.vibration,
            m2.MAVLINK_MSG_ID_PING: self.ping,
            m2.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            m2.MAVLINK_MSG_ID_SCALED_PRESSURE: self.scaled_pressure,
            m2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
        }.get(msg_id)
        return None if build is None else build(s)

    def sys_status(self, s: Snapshot) -> Any:
        b = s.battery
        return m2.MAVLink_sys_status_message(
            SENSORS,
            SENSORS,
            HEALTH if s.prearm_ok else HEALTH & ~m2.MAV_SYS_STATUS_PREARM_CHECK,
            int(min(1000, max(0, s.load * 1000))),
            int(b.voltage_v * 1000),
            int(b.current_a * 100),
            int(round(b.remaining * 100)),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    @staticmethod
    def extended_sys_state(s: Snapshot) -> Any:
        return m2.MAVLink_extended_sys_state_message(m2.MAV_VTOL_STATE_UNDEFINED, s.landed_state)

    @staticmethod
    def _frd(s: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        q = q_enu_flu_to_ned_frd(s.state.q_WB)
        return q, flu_to_frd(s.state.w_B)

    def attitude(self, s: Snapshot) -> Any:
        q, w = self._frd(s)
        rpy = euler_zyx_from_quat(q)
        return m2.MAVLink_attitude_message(
            _ms(s.t_s),
            float(rpy[0]),
            float(rpy[1]),
            float(rpy[2]),
            float(w[0]),
            float(w[1]),
            float(w[2]),
        )

    def attitude_quaternion(self, s: Snapshot) -> Any:
        q, w = self._frd(s)
        return m2.MAVLink_attitude_quaternion_message(
            _ms(s.t_s),
            *(float(x) for x in q),
            float(w[0]),
            float(w[1]),
            float(w[2]),
            [0.0, 0.0, 0.0, 0.0],
        )

    def local_position_ned(self, s: Snapshot) -> Any:
        p, v = enu_to_ned(s.state.p_W), enu_to_ned(s.state.v_W)
        return m2.MAVLink_local_position_ned_message(
            _ms(s.t_s), *(float(x) for x in p), *(float(x) for x in v)
        )

    def global_position_int(self, s: Snapshot) -> Any:
        lat, lon, alt = self.geo.geodetic(s.state.p_W)
        v = enu_to_ned(s.state.v_W)
        q, _ = self._frd(s)
        yaw = math.degrees(float(euler_zyx_from_quat(q)[2])) % 360.0
        rel = float(s.state.p_W[2] - self.geo.home_enu[2])
        return m2.MAVLink_global_position_int_message(
            _ms(s.t_s),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            int(round(rel * 1000)),
            _i16(v[0] * 100),
            _i16(v[1] * 100),
            _i16(v[2] * 100),
            int(round(yaw * 100)) % 36000,
        )

    def home_position(self, s: Snapshot) -> Any:
        h = enu_to_ned(self.geo.home_enu)
        return m2.MAVLink_home_position_message(
            int(round(self.geo.lat0 * 1e7)),
            int(round(self.geo.lon0 * 1e7)),
            int(round(self.geo.alt0 * 1000)),
            float(h[0]),
            float(h[1]),
            float(h[2]),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(s.t_s * 1e6),
        )

    def battery_status(self, s: Snapshot) -> Any:
        b = s.battery
        cell_mv = int(b.voltage_v / b.cells * 1000)
        voltages = [cell_mv] * b.cells + [65535] * (10 - b.cells)
        return m2.MAVLink_battery_status_message(
            0,
            m2.MAV_BATTERY_FUNCTION_ALL,
            m2.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            int(b.current_a * 100),
            int(b.consumed_mah),
            -1,
            int(round(b.remaining * 100)),
            0,
            m2.MAV_BATTERY_CHARGE_STATE_OK,
            [0, 0, 0, 0],
            0,
            0,
        )

    # --- the further streams of v1.14 (src/modules/mavlink/streams/<NAME>.hpp): each sends
    # only when its topic is published, as PX4's ``send()`` returns false without an update

    def _altitudes(self, s: Snapshot) -> tuple[float, float, float]:
        """AMSL, local (up from the origin) and above home [m]: ALTITUDE's and VFR_HUD's."""
        up = float(s.state.p_W[2])
        return self.geo.alt0 + up - float(self.geo.home_enu[2]), up, up - float(self.geo.home_enu[2])

    def highres_imu(self, s: Snapshot) -> Any:
        """HIGHRES_IMU.hpp: the IMU's specific force [m/s^2] and rates [rad/s] (FRD), the
        magnetometer in the body frame [gauss] (a fixed field, PX4 SITL's home's) and the
        barometer (ISA pressure at the altitude)."""
        imu = s.imu
        if imu is None or imu.dt_s <= 0.0:
            return None
        acc, gyro = imu.delta_velocity / imu.dt_s, imu.delta_angle / imu.dt_s
        q, _ = self._frd(s)
        mag = quat_to_rot(q).T @ MAG_NED_GAUSS
        amsl = self._altitudes(s)[0]
        return m2.MAVLink_highres_imu_message(
            int(s.t_s * 1e6), *(float(x) for x in acc), *(float(x) for x in gyro),
            *(float(x) for x in mag), isa_pressure_hpa(amsl), 0.0, float(amsl), 25.0,
            HIGHRES_FIELDS, 0,
        )  # fmt: skip

    def altitude(self, s: Snapshot) -> Any:
        """ALTITUDE.hpp: the barometer's altitude as monotonic, the local position's (valid z)
        as AMSL, local and relative; no distance sensor (NaN)."""
        baro, local, rel = self._altitudes(s)
        nan = float("nan")
        amsl = baro
        if not s.z_valid:
            amsl, local, rel = nan, nan, nan
        return m2.MAVLink_altitude_message(
            int(s.t_s * 1e6), float(baro), float(amsl), float(local), float(rel), nan, nan
        )

    def attitude_target(self, s: Snapshot) -> Any:
        """ATTITUDE_TARGET.hpp: vehicle_attitude_setpoint's q and thrust magnitude (no body
        rates published with it here: the mask says so)."""
        if s.attitude_sp is None:
            return None
        q, thrust = s.attitude_sp
        mask = (
            m2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | m2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | m2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        )
        return m2.MAVLink_attitude_target_message(
            _ms(s.t_s), mask, [float(x) for x in q], 0.0, 0.0, 0.0,
            float(np.linalg.norm(thrust)),
        )  # fmt: skip

    def position_target_local_ned(self, s: Snapshot) -> Any:
        """POSITION_TARGET_LOCAL_NED.hpp: vehicle_local_position_setpoint (NaN: not set)."""
        if s.position_sp is None:
            return None
        p, v, yaw = s.position_sp
        nan = float("nan")
        return m2.MAVLink_position_target_local_ned_message(
            _ms(s.t_s), m2.MAV_FRAME_LOCAL_NED, 0, *(float(x) for x in p), *(float(x) for x in v),
            nan, nan, nan, float(yaw), nan,
        )  # fmt: skip

    def servo_output_raw(self, s: Snapshot) -> Any:
        """SERVO_OUTPUT_RAW.hpp (port 0): actuator_outputs in PWM, v1.14's defaults
        PWM_MAIN_MINn 1000, PWM_MAIN_MAXn 2000 and PWM_MAIN_DISn 900 when disarmed."""
        if s.outputs is None:
            return None
        pwm = [PWM_DISARMED] * len(s.outputs)
        if s.armed:
            pwm = [int(round(PWM_MIN + (PWM_MAX - PWM_MIN) * min(max(float(x), 0.0), 1.0)))
                   for x in s.outputs]  # fmt: skip
        pwm = (pwm + [0] * 16)[:16]
        return m2.MAVLink_servo_output_raw_message(
            int(s.t_s * 1e6) & 0xFFFFFFFF, 0, *pwm[:8], *pwm[8:16]
        )

    def vfr_hud(self, s: Snapshot) -> Any:
        """VFR_HUD.hpp: no airspeed sensor (0), the ground speed, the heading [deg], the
        throttle (the thrust setpoint's magnitude, %, armed), the AMSL altitude, the climb."""
        v = enu_to_ned(s.state.v_W)
        q, _ = self._frd(s)
        heading = int(round(math.degrees(float(euler_zyx_from_quat(q)[2])) % 360.0)) % 360
        throttle = 0
        if s.armed and s.attitude_sp is not None:
            throttle = int(round(100.0 * min(1.0, float(np.linalg.norm(s.attitude_sp[1])))))
        return m2.MAVLink_vfr_hud_message(
            0.0, float(math.hypot(v[0], v[1])), heading, throttle, float(self._altitudes(s)[0]),
            float(-v[2]),
        )  # fmt: skip

    def estimator_status(self, s: Snapshot) -> Any:
        """ESTIMATOR_STATUS.hpp: the solution's flags from the local position's validity (with
        a GPS, the absolute horizontal ones too); test ratios and accuracies nominal."""
        f = m2.ESTIMATOR_ATTITUDE
        if s.xy_valid:
            f |= m2.ESTIMATOR_VELOCITY_HORIZ | m2.ESTIMATOR_POS_HORIZ_REL
            f |= m2.ESTIMATOR_PRED_POS_HORIZ_REL
            if s.gps:
                f |= m2.ESTIMATOR_POS_HORIZ_ABS | m2.ESTIMATOR_PRED_POS_HORIZ_ABS
        if s.z_valid:
            f |= m2.ESTIMATOR_VELOCITY_VERT | m2.ESTIMATOR_POS_VERT_ABS
        return m2.MAVLink_estimator_status_message(
            int(s.t_s * 1e6), f, 0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.05, 0.05
        )

    @staticmethod
    def vibration(s: Snapshot) -> Any:
        """VIBRATION.hpp: no vibration is simulated (the IMU has white noise only), no
        clipping."""
        return m2.MAVLink_vibration_message(int(s.t_s * 1e6), 0.0, 0.0, 0.0, 0, 0, 0)

    def ping(self, s: Snapshot) -> Any:
        """PING.hpp: a request to every system, numbered (PX4 measures the answers' round
        trips; nothing depends on them)."""
        self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
        return m2.MAVLink_ping_message(int(s.t_s * 1e6), self._ping_seq, 0, 0)

    @staticmethod
    def system_time(s: Snapshot) -> Any:
        """SYSTEM_TIME.hpp: sent only once the clock is set (after 2001): a Pixhawk's is set
        by its GPS, so indoors none is sent."""
        if not s.gps or s.time_unix_s < 978307200.0:
            return None
        return m2.MAVLink_system_time_message(int(s.time_unix_s * 1e6), _ms(s.t_s))

    def scaled_pressure(self, s: Snapshot) -> Any:
        """SCALED_PRESSURE.hpp: the barometer (ISA pressure at the altitude, 25 C), fused or
        not (indoors EKF2_BARO_CTRL 0 leaves it unused, not unread)."""
        p = isa_pressure_hpa(self._altitudes(s)[0])
        return m2.MAVLink_scaled_pressure_message(_ms(s.t_s), float(p), 0.0, 2500, 0)

    def gps_global_origin(self, s: Snapshot) -> Any:
        """GPS_GLOBAL_ORIGIN.hpp: the estimator's origin, which indoors (no GPS) it lacks."""
        if not s.gps:
            return None
        return m2.MAVLink_gps_global_origin_message(
            int(round(self.geo.lat0 * 1e7)), int(round(self.geo.lon0 * 1e7)),
            int(round(self.geo.alt0 * 1000)), int(s.t_s * 1e6),
        )  # fmt: skip

    def autopilot_version(self) -> Any:
        return m2.MAVLink_autopilot_version_message(
            CAPABILITIES,
            version_word(),
            0,
            0,
            0,
            list(b"hr01sim\0"),
            [0] * 8,
            [0] * 8,
            0,
            0,
            self.uid,
            [0] * 18,
        )
