"""Socket-free tests of the wire format: pymavlink's own encoder and parser, both ways."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.frames import quat_angle_rad
from dynamics.state import State
from mavlink_bridge import codec
from mavlink_bridge.link import LinkError, parse_link


class _Buf:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


def wire(msg, system=1, component=1):
    """Pack with one MAVLink 2 instance and parse with another."""
    buf = _Buf()
    tx = mavlink2.MAVLink(buf, srcSystem=system, srcComponent=component)
    packed = msg.pack(tx)
    assert packed[0] == 0xFD  # MAVLink 2 start byte
    rx = mavlink2.MAVLink(None)
    out = rx.parse_buffer(bytes(packed))
    assert out and len(out) == 1
    return out[0]


unit = st.floats(-1, 1)
quat = (
    st.lists(unit, min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.2)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
vec = st.lists(st.floats(-50, 50), min_size=3, max_size=3).map(np.array)


@settings(max_examples=150, deadline=None)
@given(vec, vec, quat, vec, st.sampled_from(["body_frd", "local_ned"]))
def test_odometry_round_trip(p, v, q, w, frame):
    s = State(p, v, q, w / 10)
    got = codec.decode_odometry(wire(codec.encode_odometry(s, 123456, 3, frame)))
    assert got.time_usec == 123456 and got.reset_counter == 3
    # float32 on the wire: ~1e-7 relative
    np.testing.assert_allclose(got.state.p_W, p, atol=1e-5 * (1 + np.abs(p).max()))
    np.testing.assert_allclose(got.state.v_W, v, atol=2e-5 * (1 + np.abs(v).max()))
    np.testing.assert_allclose(got.state.w_B, w / 10, atol=1e-5)
    assert quat_angle_rad(got.state.q_WB, q) < 1e-5


def test_odometry_on_the_wire_is_ned_frd():
    # 1 m north-east-up, yaw 90 deg ENU (facing north), climbing at 1 m/s, yawing left
    q = np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    s = State(np.array([1.0, 2.0, 3.0]), np.array([0, 0, 1.0]), q, np.array([0, 0, 0.5]))
    m = wire(codec.encode_odometry(s, 0, velocity_frame="local_ned"))
    assert (m.x, m.y, m.z) == (2.0, 1.0, -3.0)
    assert (m.vx, m.vy, m.vz) == (0.0, 0.0, -1.0)
    assert m.yawspeed == -0.5 and m.frame_id == mavlink2.MAV_FRAME_LOCAL_NED
    yaw_ned = math.atan2(
        2 * (m.q[0] * m.q[3] + m.q[1] * m.q[2]), 1 - 2 * (m.q[2] ** 2 + m.q[3] ** 2)
    )
    assert yaw_ned == pytest.approx(0.0, abs=1e-6)  # facing north is NED yaw 0
    assert all(math.isnan(x) for x in m.pose_covariance)


def test_non_finite_and_bad_frames_are_rejected():
    s = State(np.array([np.nan, 0, 0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    with pytest.raises(codec.CodecError, match="non-finite"):
        codec.decode_odometry(wire(codec.encode_odometry(s, 0)))
    good = codec.encode_odometry(State.at_rest(), 0)
    good.frame_id = mavlink2.MAV_FRAME_GLOBAL
    with pytest.raises(codec.CodecError, match="frame_id"):
        codec.decode_odometry(wire(good))
    with pytest.raises(codec.CodecError, match="non-finite"):
        codec.encode_actuators(np.array([1.0, np.inf]), np.ones(2), 0)
    bad = codec.encode_actuators(np.ones(6), np.full(6, 108.0), 0)
    bad.controls = [math.nan] * 16
    with pytest.raises(codec.CodecError, match="non-finite"):
        codec.decode_actuators(wire(bad), np.full(6, 108.0))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0, 108.0**2), min_size=6, max_size=6))
def test_actuator_round_trip(u):
    w_max = np.full(6, 108.0)
    m = wire(codec.encode_actuators(np.array(u), w_max, 42, armed=True, lockstep=True), 1, 191)
    assert codec.actuators_armed(m) and m.flags & codec.HIL_FLAG_LOCKSTEP
    assert all(0.0 <= c <= 1.0 for c in m.controls)
    np.testing.assert_allclose(codec.decode_actuators(m, w_max), u, atol=108.0**2 * 3e-7)


def test_actuators_are_clipped_to_the_unidirectional_range():
    m = wire(codec.encode_actuators(np.array([-5.0, 200.0**2, 0, 0, 0, 0]), np.full(6, 108.0), 0))
    assert m.controls[0] == 0.0 and m.controls[1] == 1.0 and m.controls[6] == 0.0


def _hover_odometry():
    s = State(np.array([1.0, 2.0, 3.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    return wire(codec.encode_odometry(s, 1000))


@pytest.mark.parametrize(
    ("field", "value", "why"),
    [
        ("x", math.nan, "non-finite"),
        ("vy", math.inf, "non-finite"),
        ("q", [0.0, 0.0, 0.0, 0.0], "norm"),
        ("q", [math.nan, 0.0, 0.0, 0.0], "non-finite"),
        ("z", -1e30, "position beyond"),
        ("vx", 1e4, "velocity beyond"),
        ("yawspeed", -1e3, "body rate beyond"),
        ("frame_id", 200, "frame_id"),
        ("child_frame_id", 99, "child_frame_id"),
    ],
)
def test_odometry_with_hostile_values_is_refused(field, value, why):
    m = _hover_odometry()
    setattr(m, field, value)
    with pytest.raises(codec.CodecError, match=why):
        codec.decode_odometry(m)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.5, 1.5, 1e30])
def test_actuators_outside_the_unit_range_are_refused(bad):
    m = wire(codec.encode_actuators(np.full(6, 4000.0), np.full(6, 108.0), 0))
    m.controls[2] = bad
    with pytest.raises(codec.CodecError):
        codec.decode_actuators(m, np.full(6, 108.0))


def test_heartbeats_and_commands():
    sb = wire(codec.stack_heartbeat(), 1, 191)
    assert (
        sb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
        and sb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    )
    assert sb.get_srcComponent() == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    arm = wire(codec.arm_command(True), 1, 191)
    assert arm.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and arm.param1 == 1.0
    mode = wire(codec.offboard_mode_command(), 1, 191)
    assert mode.command == mavlink2.MAV_CMD_DO_SET_MODE and mode.param2 == 6.0


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("udp:127.0.0.1:14550", "udpin"),
        ("udpin:0.0.0.0:0", "udpin"),
        ("udpout:127.0.0.1:14550", "udpout"),
        ("tcp:localhost:5760", "tcp"),
        ("serial:/dev/serial0:921600", "serial"),
    ],
)
def test_link_strings_parse(text, kind):
    assert parse_link(text).kind == kind


@pytest.mark.parametrize(
    ("text", "hint"),
    [
        ("14550", "expected udp:HOST:PORT"),
        ("udp:127.0.0.1", "udp:HOST:PORT"),
        ("ftp:host:1", "unknown scheme"),
        ("udpout:127.0.0.1:0", "port must be"),
        ("udp:127.0.0.1:70000", "port must be"),
        ("serial:/dev/ttyS0", "serial:DEVICE:BAUD"),
    ],
)
def test_bad_link_strings_say_what_is_valid(text, hint):
    with pytest.raises(LinkError, match=hint):
        parse_link(text)


def test_attitude_targets_as_px4_reads_them():
    q = np.array([0.9, 0.1, -0.2, 0.3]) / np.linalg.norm([0.9, 0.1, -0.2, 0.3])
    m = wire(codec.encode_attitude_target(q, np.array([0.1, -0.2, -1.6]), 42), 1, 191)
    assert m.type_mask & codec.ATT_THRUST_BODY_SET and len(bytes(m.get_msgbuf())) == 63
    t = codec.decode_attitude_target(m)
    np.testing.assert_allclose(t.q_ned_frd, q, atol=1e-6)
    # above 1 in PX4's normalisation (a tilted hexarotor hovers there): passed on, as PX4 does
    np.testing.assert_allclose(t.thrust_frd, [0.1, -0.2, -1.6], atol=1e-6)
    assert t.time_boot_ms == 42 and t.rates_frd is None
    assert m.type_mask & codec.ATT_IGNORE_YAW_RATE and t.yaw_rate_rad_s == 0.0
    # with a yaw rate: PX4's yaw feed-forward, the bit that would ignore it clear
    m2 = wire(codec.encode_attitude_target(q, np.array([0.0, 0.0, -0.4]), 43, -0.45), 1, 191)
    assert not m2.type_mask & codec.ATT_IGNORE_YAW_RATE
    assert codec.decode_attitude_target(m2).yaw_rate_rad_s == pytest.approx(-0.45)
    with pytest.raises(codec.CodecError, match="non-finite"):
        codec.encode_attitude_target(q, np.zeros(3), 44, math.nan)
    # attitude + scalar thrust (bit 32 clear): thrust along -z
    m.type_mask = codec.ATT_IGNORE_ROLL_RATE | codec.ATT_IGNORE_PITCH_RATE
    m.thrust, m.body_yaw_rate = 0.4, 0.5
    t = codec.decode_attitude_target(m)
    np.testing.assert_allclose(t.thrust_frd, [0, 0, -0.4])
    assert t.yaw_rate_rad_s == 0.5
    # body rates + scalar thrust (attitude ignored): thrust_body is ignored, as PX4 ignores it
    m.type_mask = codec.ATT_IGNORE_ATTITUDE | codec.ATT_THRUST_BODY_SET
    m.body_roll_rate = 0.2
    t = codec.decode_attitude_target(m)
    assert t.q_ned_frd is None and t.rates_frd[0] == pytest.approx(0.2)
    np.testing.assert_allclose(t.thrust_frd, [0, 0, -0.4])
    for bad in (math.nan, math.inf):
        m.thrust = bad
        with pytest.raises(codec.CodecError):
            codec.decode_attitude_target(m)
    m.thrust = 0.4
    m.type_mask = 0
    m.q = [2.0, 0, 0, 0]
    with pytest.raises(codec.CodecError, match="norm"):
        codec.decode_attitude_target(m)


def test_position_targets_in_our_frames():
    mask = codec.POS_IGNORE_VELOCITY | 0b111000000 | 2048  # position and yaw only
    m = mavlink2.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, mask, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0.0, 0
    )
    t = codec.decode_position_target(wire(m, 1, 191))
    np.testing.assert_allclose(t.p_W, [2.0, 1.0, 3.0])  # NED -> ENU
    assert t.v_W is None and t.yaw_enu_rad == pytest.approx(math.pi / 2)  # north = ENU 90 deg
    m.coordinate_frame = mavlink2.MAV_FRAME_BODY_NED
    with pytest.raises(codec.CodecError, match="frame"):
        codec.decode_position_target(m)
