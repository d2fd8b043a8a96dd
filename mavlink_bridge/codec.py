"""Pure message coding: vehicle state <-> ODOMETRY, rotor command <-> HIL_ACTUATOR_CONTROLS.

Frames on the wire are PX4's: world NED, body FRD, quaternion ``[w, x, y, z]`` body -> NED.
Inside, the controller's frames: world ENU, body FLU (:mod:`dynamics.frames` does every
conversion).  ODOMETRY velocities are accepted in ``MAV_FRAME_BODY_FRD`` or
``MAV_FRAME_LOCAL_NED`` (PX4 sends the latter).  Rotor commands travel as
``controls[i] = w_i / w_max`` in [0, 1] (PX4 SITL's convention), ``w = sqrt(u)`` in rev/s.
Nothing here opens a socket; everything is testable with pymavlink's encoder and parser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.frames import (
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    ned_to_enu,
    q_enu_flu_to_ned_frd,
    q_ned_frd_to_enu_flu,
    quat_from_euler_zyx,
    quat_to_rot,
)
from dynamics.state import State
from mavlink_bridge import dialect  # noqa: F401 - SET_ATTITUDE_TARGET with thrust_body
from mavlink_bridge.px4.modes import MAIN_OFFBOARD

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

VEHICLE_SYSTEM, VEHICLE_COMPONENT = 1, 1
STACK_SYSTEM, STACK_COMPONENT = 1, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
HIL_FLAG_LOCKSTEP = 1
NAN21 = [math.nan] * 21

# Values no vehicle of this kind reaches: ODOMETRY beyond them is refused, not flown on.
MAX_ODOMETRY_POSITION_M = 1.0e5
MAX_ODOMETRY_SPEED_M_S = 500.0
MAX_ODOMETRY_RATE_RAD_S = 200.0


class CodecError(ValueError):
    """A message that must not be used (non-finite values, wrong frame)."""


@dataclass(frozen=True)
class Odometry:
    """A decoded ODOMETRY sample in the controller's frames."""

    time_usec: int
    state: State
    reset_counter: int


def encode_odometry(
    state: State,
    time_usec: int,
    reset_counter: int = 0,
    velocity_frame: str = "body_frd",
    pose_var: Vec | None = None,
    estimator_type: int = mavlink2.MAV_ESTIMATOR_TYPE_NAIVE,
) -> mavlink2.MAVLink_odometry_message:
    """ODOMETRY of ``state`` (controller frames) in LOCAL_NED / BODY_FRD or LOCAL_NED velocity.

    ``pose_var``: the variances of x, y, z [m^2] and roll, pitch, yaw [rad^2], written on the
    diagonal of ``pose_covariance`` as PX4 v1.14's ODOMETRY stream writes its estimator's
    (None: unknown, NaN first)."""
    p_ned = enu_to_ned(state.p_W)
    q_ned = q_enu_flu_to_ned_frd(state.q_WB)
    if velocity_frame == "body_frd":
        v = flu_to_frd(quat_to_rot(state.q_WB).T @ state.v_W)
        child = mavlink2.MAV_FRAME_BODY_FRD
    elif velocity_frame == "local_ned":
        v = enu_to_ned(state.v_W)
        child = mavlink2.MAV_FRAME_LOCAL_NED
    else:
        raise CodecError(f"velocity_frame must be body_frd or local_ned, got {velocity_frame!r}")
    w = flu_to_frd(state.w_B)
    return mavlink2.MAVLink_odometry_message(
        int(time_usec),
        mavlink2.MAV_FRAME_LOCAL_NED,
        child,
        float(p_ned[0]),
        float(p_ned[1]),
        float(p_ned[2]),
        [float(x) for x in q_ned],
        float(v[0]),
        float(v[1]),
        float(v[2]),
        float(w[0]),
        float(w[1]),
        float(w[2]),
        _covariance(pose_var),
        NAN21,
        int(reset_counter) % 256,
        estimator_type,
        100,
    )


# the diagonal of a 6x6 upper-triangular covariance stored row by row (MAVLink's 21 floats)
COV_DIAGONAL = (0, 6, 11, 15, 18, 20)


def _covariance(var: Vec | None) -> list[float]:
    if var is None:
        return NAN21
    out = [0.0] * 21
    for i, v in zip(COV_DIAGONAL, var):
        out[i] = float(v)
    return out


def pose_variance(msg: mavlink2.MAVLink_odometry_message) -> Vec | None:
    """The six pose variances of an ODOMETRY (x, y, z, roll, pitch, yaw), None if unknown."""
    c = msg.pose_covariance
    if not math.isfinite(c[0]):
        return None
    return np.array([c[i] for i in COV_DIAGONAL], dtype=float)


@dataclass(frozen=True)
class Vision:
    """External vision as PX4 reads it: the pose of ODOMETRY (frame_id LOCAL_FRD or LOCAL_NED)
    or VISION_POSITION_ESTIMATE, in NED, with its position variances (NaN: none given)."""

    time_usec: int
    p_ned: Vec
    q_ned_frd: Vec | None
    p_var: Vec


VISION_FRAMES = (mavlink2.MAV_FRAME_LOCAL_FRD, mavlink2.MAV_FRAME_LOCAL_NED)
# PX4's user guide asks for external vision at 30-50 Hz; each ODOMETRY is ~244 bytes on the wire
# (12 kB/s at 50 Hz, 13 % of a 921600-baud UART), so a companion forwards no faster than this
VISION_HZ = 50.0


def vision_due(capture_us: int, last_us: int | None, hz: float = VISION_HZ) -> bool:
    """Whether a pose captured at ``capture_us`` is forwarded, the last one forwarded having
    been captured at ``last_us``: one per 1/``hz`` of capture time (1 ms of slack for the
    samples' grid), decided on the capture times alone so a lockstep run repeats."""
    return last_us is None or capture_us - last_us >= 1e6 / hz - 1000


def encode_vision(state: State, time_usec: int) -> mavlink2.MAVLink_odometry_message:
    """A motion-capture pose for PX4's estimator, as PX4's docs ask a companion to forward it:
    ODOMETRY with frame_id MAV_FRAME_LOCAL_FRD, child BODY_FRD, the pose only (velocity and
    covariances NaN: EKF2 then uses EKF2_EVP_NOISE and EKF2_EVA_NOISE), stamped with the time
    the pose was captured.  The lab's motion-capture axes are taken as NED-aligned."""
    p_ned = enu_to_ned(state.p_W)
    q_ned = q_enu_flu_to_ned_frd(state.q_WB)
    nan = math.nan
    return mavlink2.MAVLink_odometry_message(
        int(time_usec),
        mavlink2.MAV_FRAME_LOCAL_FRD,
        mavlink2.MAV_FRAME_BODY_FRD,
        float(p_ned[0]),
        float(p_ned[1]),
        float(p_ned[2]),
        [float(x) for x in q_ned],
        nan, nan, nan, nan, nan, nan,
        NAN21,
        NAN21,
        0,
        mavlink2.MAV_ESTIMATOR_TYPE_MOCAP,
        100,
    )  # fmt: skip


def decode_vision(msg: Any) -> Vision:
    """ODOMETRY (LOCAL_FRD / LOCAL_NED pose) or VISION_POSITION_ESTIMATE -> :class:`Vision`;
    refused (:class:`CodecError`) with another frame or a non-finite position."""
    if msg.get_type() == "VISION_POSITION_ESTIMATE":
        p = np.array([msg.x, msg.y, msg.z], dtype=float)
        if not np.all(np.isfinite(p)):
            raise CodecError("VISION_POSITION_ESTIMATE has a non-finite position")
        rpy = np.array([msg.roll, msg.pitch, msg.yaw], dtype=float)
        q: Vec | None = quat_from_euler_zyx(rpy) if np.all(np.isfinite(rpy)) else None
        c = msg.covariance
        var = (
            np.array([c[0], c[6], c[11]], dtype=float)
            if math.isfinite(c[0])
            else np.full(3, math.nan)
        )
        return Vision(int(msg.usec), p, q, var)
    if msg.frame_id not in VISION_FRAMES:
        raise CodecError(
            f"vision ODOMETRY frame_id {msg.frame_id} is neither LOCAL_FRD nor LOCAL_NED"
        )
    p = np.array([msg.x, msg.y, msg.z], dtype=float)
    if not np.all(np.isfinite(p)):
        raise CodecError("vision ODOMETRY has a non-finite position")
    qa = np.array(msg.q, dtype=float)
    n = float(np.linalg.norm(qa)) if np.all(np.isfinite(qa)) else 0.0
    pose_var = pose_variance(msg)
    return Vision(
        int(msg.time_usec),
        p,
        qa / n if abs(n - 1.0) < 1e-2 else None,
        pose_var[:3] if pose_var is not None else np.full(3, math.nan),
    )


def decode_odometry(msg: mavlink2.MAVLink_odometry_message) -> Odometry:
    """ODOMETRY -> controller frames; non-finite values and unknown frames are refused."""
    if msg.frame_id != mavlink2.MAV_FRAME_LOCAL_NED:
        raise CodecError(f"ODOMETRY frame_id {msg.frame_id} is not MAV_FRAME_LOCAL_NED")
    vals = [
        msg.x,
        msg.y,
        msg.z,
        *msg.q,
        msg.vx,
        msg.vy,
        msg.vz,
        msg.rollspeed,
        msg.pitchspeed,
        msg.yawspeed,
    ]
    if not all(math.isfinite(v) for v in vals):
        raise CodecError("ODOMETRY has non-finite values")
    if max(abs(msg.x), abs(msg.y), abs(msg.z)) > MAX_ODOMETRY_POSITION_M:
        raise CodecError(f"ODOMETRY position beyond {MAX_ODOMETRY_POSITION_M:g} m")
    if max(abs(msg.vx), abs(msg.vy), abs(msg.vz)) > MAX_ODOMETRY_SPEED_M_S:
        raise CodecError(f"ODOMETRY velocity beyond {MAX_ODOMETRY_SPEED_M_S:g} m/s")
    if max(abs(msg.rollspeed), abs(msg.pitchspeed), abs(msg.yawspeed)) > MAX_ODOMETRY_RATE_RAD_S:
        raise CodecError(f"ODOMETRY body rate beyond {MAX_ODOMETRY_RATE_RAD_S:g} rad/s")
    q_ned = np.array(msg.q, dtype=float)
    n = float(np.linalg.norm(q_ned))
    if abs(n - 1.0) > 1e-3:
        raise CodecError(f"ODOMETRY quaternion norm {n:.4f} is not 1")
    q_WB = q_ned_frd_to_enu_flu(q_ned / n)
    q_WB = q_WB / float(np.linalg.norm(q_WB))
    v = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    if msg.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD:
        v_W = quat_to_rot(q_WB) @ frd_to_flu(v)
    elif msg.child_frame_id == mavlink2.MAV_FRAME_LOCAL_NED:
        v_W = ned_to_enu(v)
    else:
        raise CodecError(
            f"ODOMETRY child_frame_id {msg.child_frame_id} is neither BODY_FRD nor LOCAL_NED"
        )
    state = State(
        ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float)),
        v_W,
        q_WB,
        frd_to_flu(np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)),
    )
    return Odometry(int(msg.time_usec), state, int(msg.reset_counter))


def encode_actuators(
    u_hz2: Vec, max_speed_hz: Vec, time_usec: int, armed: bool = True, lockstep: bool = False
) -> mavlink2.MAVLink_hil_actuator_controls_message:
    """HIL_ACTUATOR_CONTROLS with ``controls[i] = w_i / w_max`` clipped to [0, 1]."""
    u = np.asarray(u_hz2, dtype=float)
    if not np.all(np.isfinite(u)):
        raise CodecError("rotor command has non-finite values; not sent")
    if u.size > 16:
        raise CodecError(f"HIL_ACTUATOR_CONTROLS carries at most 16 actuators, got {u.size}")
    w = np.sqrt(np.maximum(u, 0.0))
    controls = np.zeros(16)
    controls[: u.size] = np.clip(w / np.asarray(max_speed_hz, dtype=float), 0.0, 1.0)
    mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    )
    flags = HIL_FLAG_LOCKSTEP if lockstep else 0
    return mavlink2.MAVLink_hil_actuator_controls_message(
        int(time_usec), controls.tolist(), mode, flags
    )


def decode_actuators(msg: mavlink2.MAVLink_hil_actuator_controls_message, max_speed_hz: Vec) -> Vec:
    """Rotor command ``u`` [Hz^2] of HIL_ACTUATOR_CONTROLS.

    Non-finite controls and controls outside [0, 1] (beyond float32 rounding) are refused:
    the stack never sends them, so they are corrupt or hostile, not a command to clip.
    """
    n = len(max_speed_hz)
    c = np.array(msg.controls[:n], dtype=float)
    if not np.all(np.isfinite(c)):
        raise CodecError("HIL_ACTUATOR_CONTROLS has non-finite controls")
    if np.any(c < -1e-6) or np.any(c > 1.0 + 1e-6):
        raise CodecError("HIL_ACTUATOR_CONTROLS has controls outside [0, 1]")
    w = np.clip(c, 0.0, 1.0) * np.asarray(max_speed_hz, dtype=float)
    return w * w


def actuators_armed(msg: mavlink2.MAVLink_hil_actuator_controls_message) -> bool:
    return bool(msg.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def stack_heartbeat() -> mavlink2.MAVLink_heartbeat_message:
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_AUTOPILOT_INVALID,
        0,
        0,
        mavlink2.MAV_STATE_ACTIVE,
        3,
    )


def heartbeat_armed(msg: mavlink2.MAVLink_heartbeat_message) -> bool:
    return bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def command_long(command: int, *params: float) -> mavlink2.MAVLink_command_long_message:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(VEHICLE_SYSTEM, VEHICLE_COMPONENT, command, 0, *p)


def arm_command(arm: bool) -> mavlink2.MAVLink_command_long_message:
    return command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)


def offboard_mode_command() -> mavlink2.MAVLink_command_long_message:
    return command_long(
        mavlink2.MAV_CMD_DO_SET_MODE,
        float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        float(MAIN_OFFBOARD),
    )


def land_command() -> mavlink2.MAVLink_command_long_message:
    return command_long(mavlink2.MAV_CMD_NAV_LAND)


ODOMETRY_ID = mavlink2.MAVLINK_MSG_ID_ODOMETRY
# PX4 v1.14's Onboard-mode streams (mavlink_main.cpp) the stack does not read: it turns them off
# (each parsed message costs the flight computer CPU time and the UART bytes); it keeps
# HEARTBEAT, SYS_STATUS and EXTENDED_SYS_STATE (and STATUSTEXT, COMMAND_ACK, not streams)
ESC_INFO_ID, ESC_STATUS_ID = 290, 291  # common.xml's; pymavlink's `common` module lacks them
STREAMS_NOT_READ = (ESC_INFO_ID, ESC_STATUS_ID) + tuple(
    getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
        "HIGHRES_IMU", "ALTITUDE", "ATTITUDE_TARGET", "RC_CHANNELS",
        "SERVO_OUTPUT_RAW", "VFR_HUD", "NAV_CONTROLLER_OUTPUT", "POSITION_TARGET_LOCAL_NED",
        "POSITION_TARGET_GLOBAL_INT", "WIND_COV", "OPTICAL_FLOW_RAD", "DISTANCE_SENSOR",
        "OBSTACLE_DISTANCE", "MOUNT_ORIENTATION", "GPS_RAW_INT",
        "BATTERY_STATUS", "HOME_POSITION", "ESTIMATOR_STATUS", "SCALED_PRESSURE", "PING",
        "VIBRATION", "SYSTEM_TIME", "GPS_GLOBAL_ORIGIN",
    )
)  # fmt: skip
# (TIMESYNC stays on: PX4's own requests, which the stack answers; its sync turns the stamps
# of the forwarded vision into PX4's clock after 500 answers, Timesync.cpp)


def message_interval_command(
    msg_id: int, interval_us: float
) -> mavlink2.MAVLink_command_long_message:
    """MAV_CMD_SET_MESSAGE_INTERVAL: stream ``msg_id`` every ``interval_us`` (-1 off, 0 default)."""
    return command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), float(interval_us))


# --- PX4's offboard setpoints (SPEC §13) ----------------------------------------------------

ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_THRUST_BODY_SET, ATT_IGNORE_THRUST, ATT_IGNORE_ATTITUDE = 32, 64, 128


@dataclass(frozen=True)
class AttitudeTarget:
    """A decoded SET_ATTITUDE_TARGET, as PX4's mavlink_receiver.cpp reads it.

    ``q_ned_frd`` is None in the body-rate branch (then ``rates_frd`` holds the rates); the
    thrust is a normalised FRD vector: ``thrust_body`` when bit 32 is set (attitude branch
    only), else ``(0, 0, -thrust)``.
    """

    time_boot_ms: int
    q_ned_frd: Vec | None
    rates_frd: Vec | None
    yaw_rate_rad_s: float
    thrust_frd: Vec


def encode_attitude_target(
    q_ned_frd: Vec, thrust_body: Vec, time_boot_ms: int, yaw_rate_rad_s: float | None = None
) -> mavlink2.MAVLink_set_attitude_target_message:
    """Attitude + 3-D normalised thrust (type_mask: roll and pitch rates ignored, bit 32 set);
    the yaw rate ignored too unless ``yaw_rate_rad_s`` is given (PX4 v1.14 takes it as the
    yaw feed-forward about the world's down axis, ``yaw_sp_move_rate``)."""
    q = np.asarray(q_ned_frd, dtype=float)
    t = np.asarray(thrust_body, dtype=float)
    yaw_rate = 0.0 if yaw_rate_rad_s is None else float(yaw_rate_rad_s)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t)) and math.isfinite(yaw_rate)):
        raise CodecError("attitude setpoint has non-finite values; not sent")
    mask = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_THRUST_BODY_SET
    if yaw_rate_rad_s is None:
        mask |= ATT_IGNORE_YAW_RATE
    return mavlink2.MAVLink_set_attitude_target_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        VEHICLE_SYSTEM,
        VEHICLE_COMPONENT,
        mask,
        [float(x) for x in q],
        0.0,
        0.0,
        yaw_rate,
        float(min(1.0, max(0.0, -t[2]))),  # the scalar thrust, for readers without bit 32
        [float(x) for x in t],
    )


def decode_attitude_target(msg: mavlink2.MAVLink_set_attitude_target_message) -> AttitudeTarget:
    """SET_ATTITUDE_TARGET -> :class:`AttitudeTarget`; refuses what PX4 would not fly."""
    mask = int(msg.type_mask)
    thrust_body = list(getattr(msg, "thrust_body", [0.0, 0.0, 0.0]))
    vals = [
        *msg.q,
        msg.body_roll_rate,
        msg.body_pitch_rate,
        msg.body_yaw_rate,
        msg.thrust,
        *thrust_body,
    ]
    if not all(math.isfinite(v) for v in vals):
        raise CodecError("SET_ATTITUDE_TARGET has non-finite values")
    if mask & ATT_IGNORE_THRUST:
        raise CodecError("SET_ATTITUDE_TARGET without thrust is not flown")
    if not mask & ATT_IGNORE_ATTITUDE:
        q = np.array(msg.q, dtype=float)
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-3:
            raise CodecError(f"SET_ATTITUDE_TARGET quaternion norm {n:.4f} is not 1")
        if mask & ATT_THRUST_BODY_SET:
            thrust = np.array(thrust_body, dtype=float)
        else:
            thrust = np.array([0.0, 0.0, -float(msg.thrust)])
        # MAVLink calls thrust_body "normalised to -1 .. 1"; PX4 v1.14 copies it into the
        # attitude setpoint unclamped (mavlink_receiver.cpp,
        # handle_message_set_attitude_target) and a demand beyond reach saturates in the
        # allocator: any finite value is taken, as PX4 takes it (HR01 hovers at 0.37)
        yaw_rate = 0.0 if mask & ATT_IGNORE_YAW_RATE else float(msg.body_yaw_rate)
        return AttitudeTarget(int(msg.time_boot_ms), q / n, None, yaw_rate, thrust)
    # body-rate branch: the scalar thrust alone (PX4 ignores thrust_body here)
    if not (0.0 <= msg.thrust <= 1.0 + 1e-6):
        raise CodecError("SET_ATTITUDE_TARGET thrust outside [0, 1]")
    rates = np.array(
        [
            0.0 if mask & ATT_IGNORE_ROLL_RATE else msg.body_roll_rate,
            0.0 if mask & ATT_IGNORE_PITCH_RATE else msg.body_pitch_rate,
            0.0 if mask & ATT_IGNORE_YAW_RATE else msg.body_yaw_rate,
        ],
        dtype=float,
    )
    return AttitudeTarget(
        int(msg.time_boot_ms), None, rates, 0.0, np.array([0.0, 0.0, -float(msg.thrust)])
    )


POS_IGNORE_POSITION, POS_IGNORE_VELOCITY, POS_IGNORE_YAW = 0b111, 0b111000, 1024


@dataclass(frozen=True)
class PositionTarget:
    """A decoded SET_POSITION_TARGET_LOCAL_NED in our frames (ENU): position and/or velocity."""

    p_W: Vec | None
    v_W: Vec | None
    yaw_enu_rad: float | None


def decode_position_target(
    msg: mavlink2.MAVLink_set_position_target_local_ned_message,
) -> PositionTarget:
    if msg.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED:
        raise CodecError(
            f"SET_POSITION_TARGET_LOCAL_NED frame {msg.coordinate_frame} is not MAV_FRAME_LOCAL_NED"
        )
    mask = int(msg.type_mask)
    p = v = None
    yaw = None
    if not mask & POS_IGNORE_POSITION:
        raw = [msg.x, msg.y, msg.z]
        if not all(math.isfinite(x) and abs(x) < MAX_ODOMETRY_POSITION_M for x in raw):
            raise CodecError("position setpoint not finite or out of range")
        p = ned_to_enu(np.array(raw, dtype=float))
    if not mask & POS_IGNORE_VELOCITY:
        raw = [msg.vx, msg.vy, msg.vz]
        if not all(math.isfinite(x) and abs(x) < MAX_ODOMETRY_SPEED_M_S for x in raw):
            raise CodecError("velocity setpoint not finite or out of range")
        v = ned_to_enu(np.array(raw, dtype=float))
    if p is None and v is None:
        raise CodecError("SET_POSITION_TARGET_LOCAL_NED with neither position nor velocity")
    if not mask & POS_IGNORE_YAW:
        if not math.isfinite(msg.yaw):
            raise CodecError("yaw setpoint not finite")
        yaw = math.pi / 2.0 - float(msg.yaw)  # NED heading -> ENU yaw
    return PositionTarget(p, v, yaw)


# --- records of the stack's own .tlog (written, never sent: MavEndpoint.log_only) ---------------


def reference_record(
    t_s: float, p_ref_W: Vec
) -> mavlink2.MAVLink_position_target_local_ned_message:
    """POSITION_TARGET_LOCAL_NED of the reference position the stack tracks at flight time
    ``t_s`` (``time_boot_ms``), NED; only the position is set (type_mask)."""
    p = enu_to_ned(np.asarray(p_ref_W, dtype=float))
    ignore = 0b110111111000  # velocity, acceleration, yaw and yaw rate ignored
    return mavlink2.MAVLink_position_target_local_ned_message(
        int(round(t_s * 1000.0)), mavlink2.MAV_FRAME_LOCAL_NED, ignore,
        float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    )  # fmt: skip


def rotor_record(time_usec: int, u_hz2: Vec) -> mavlink2.MAVLink_actuator_output_status_message:
    """ACTUATOR_OUTPUT_STATUS holding the controller's rotor commands ``u`` [Hz^2] unclipped
    (what HIL_ACTUATOR_CONTROLS cannot carry, and what the attitude path never sends)."""
    u = np.asarray(u_hz2, dtype=float)
    if u.size > 32:
        raise CodecError(f"ACTUATOR_OUTPUT_STATUS carries at most 32 outputs, got {u.size}")
    values = np.zeros(32)
    values[: u.size] = u
    return mavlink2.MAVLink_actuator_output_status_message(
        int(time_usec), (1 << u.size) - 1, values.tolist()
    )


_STATUSTEXT_ID = [0]


def statustext(text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> list[Any]:
    """STATUSTEXT as PX4 sends a message: one message for up to 50 characters, else chunks of
    50 with one non-zero ``id`` and their ``chunk_seq`` (MAVLink 2), the last one shorter
    (a text of exactly 50 * k characters ends with an empty chunk, its terminator)."""
    data = text.encode()
    if len(data) <= 50:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)]
    _STATUSTEXT_ID[0] = _STATUSTEXT_ID[0] % 65535 + 1
    chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
    if len(chunks[-1]) == 50:
        chunks.append(b"")
    return [
        mavlink2.MAVLink_statustext_message(severity, c, _STATUSTEXT_ID[0], k)
        for k, c in enumerate(chunks)
    ]


class StatustextJoiner:
    """The receiving side of :func:`statustext`: texts back whole, chunks (``id`` != 0)
    joined until the one shorter than 50 characters."""

    def __init__(self) -> None:
        self._chunks: dict[int, list[str]] = {}

    def add(self, msg: Any) -> str | None:
        """The text ``msg`` completes, or None while a chunked one goes on."""
        raw = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = raw.split("\x00")[0]
        chunk_id = getattr(msg, "id", 0)
        if not chunk_id:
            return text.strip()
        parts = self._chunks.setdefault(chunk_id, [])
        parts.append(text)
        if len(text) == 50:
            return None
        return "".join(self._chunks.pop(chunk_id)).strip()
