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

from dynamics.frames import enu_to_ned, euler_zyx_from_quat, flu_to_frd, q_enu_flu_to_ned_frd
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


class Geodetic:
    """Local ENU positions relative to home <-> WGS-84 (pymap3d)."""

    def __init__(self, home: tuple[float, float, float], home_enu_m: np.ndarray) -> None:
        self.lat0, self.lon0, self.alt0 = home
        self.home_enu = np.asarray(home_enu_m, dtype=float)

    def geodetic(self, p_enu: np.ndarray) -> tuple[float, float, float]:
        d = np.asarray(p_enu, dtype=float) - self.home_enu
        lat, lon, alt = pymap3d.enu2geodetic(d[0], d[1], d[2], self.lat0, self.lon0, self.alt0)
        return float(lat), float(lon), float(alt)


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
