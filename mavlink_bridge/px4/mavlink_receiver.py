"""PX4's MAVLink receiver for the messages that only ask: what the vehicle answers, as pure
functions (a message in, the answers out; no socket, no clock).

PX4 v1.14's ``src/modules/mavlink/mavlink_receiver.cpp`` (``handle_message_*``),
``mavlink_parameters.cpp``, ``mavlink_mission.cpp``, ``mavlink_ftp.cpp`` and
``mavlink_timesync.cpp`` answer these; the vehicle routes each message here, sends what comes
back to the sender's link and counts what was refused.  Commands that change the vehicle's
state go to the commander (:mod:`.commander`); setpoints and external vision to the vehicle's
offboard input and estimator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import codec
from mavlink_bridge.px4 import streams as px4_streams
from mavlink_bridge.px4 import telemetry as tm
from mavlink_bridge.px4.params import ParamError, ParamTable

m2 = mavlink2
# Commands that only ask for information: answered even from outside --allow-systems.
INFO_COMMANDS = frozenset(
    {
        m2.MAV_CMD_REQUEST_MESSAGE,
        m2.MAV_CMD_GET_HOME_POSITION,
        m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        m2.MAV_CMD_GET_MESSAGE_INTERVAL,
    }
)
# Every command information_command answers (the rest is the commander's, or UNSUPPORTED).
RECEIVER_COMMANDS = INFO_COMMANDS | {m2.MAV_CMD_SET_MESSAGE_INTERVAL}
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7


@dataclass
class Answer:
    """What the vehicle does about one message: the replies to send, a telemetry message to
    send (its id), what to count, and a refusal's reason for the event log."""

    replies: list[Any] = field(default_factory=list)
    telemetry: int | None = None
    count: str | None = None
    refused: str | None = None


def for_us(target_system: int, target_component: int) -> bool:
    """Addressed to the vehicle's autopilot (system 1 component 1, or broadcast)."""
    return target_system in (0, codec.VEHICLE_SYSTEM) and target_component in (
        0,
        codec.VEHICLE_COMPONENT,
    )


def command_params(msg: Any) -> list[float]:
    """param1..param7 of a COMMAND_LONG or COMMAND_INT (x, y are scaled integers, degE7, z a
    float: as floats they mean the same here)."""
    if msg.get_type() == "COMMAND_INT":
        return [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
    return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]


def ack(msg: Any, result: int) -> Any:
    """COMMAND_ACK to the command's sender."""
    return m2.MAVLink_command_ack_message(
        msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


def information_command(msg: Any, streams: px4_streams.StreamSet) -> Answer:
    """The commands that ask (a message, the home, the capabilities) or set the link's stream
    intervals (``MavlinkReceiver::handle_message_command_long`` and its helpers)."""
    cmd, p = msg.command, command_params(msg)
    msg_id = int(p[0]) if math.isfinite(p[0]) else -1
    if cmd == m2.MAV_CMD_REQUEST_MESSAGE:
        if msg_id not in tm.ON_REQUEST:
            return Answer([ack(msg, m2.MAV_RESULT_UNSUPPORTED)])
        return Answer([ack(msg, m2.MAV_RESULT_ACCEPTED)], telemetry=msg_id)
    if cmd == m2.MAV_CMD_GET_HOME_POSITION:
        return Answer([ack(msg, m2.MAV_RESULT_ACCEPTED)], m2.MAVLINK_MSG_ID_HOME_POSITION)
    if cmd == m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return Answer([ack(msg, m2.MAV_RESULT_ACCEPTED)], m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    if cmd == m2.MAV_CMD_SET_MESSAGE_INTERVAL:
        ok = streams.set_interval(msg_id, p[1])
        return Answer([ack(msg, m2.MAV_RESULT_ACCEPTED if ok else m2.MAV_RESULT_DENIED)])
    if cmd == m2.MAV_CMD_GET_MESSAGE_INTERVAL:
        if msg_id not in tm.ON_REQUEST:
            return Answer([ack(msg, m2.MAV_RESULT_UNSUPPORTED)])
        interval = m2.MAVLink_message_interval_message(msg_id, streams.interval_us(msg_id))
        return Answer([ack(msg, m2.MAV_RESULT_ACCEPTED), interval])
    return Answer([ack(msg, m2.MAV_RESULT_UNSUPPORTED)], count="unsupported_commands")


def param_name(param_id: Any) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", errors="replace")
    return str(param_id).split("\x00", 1)[0]


def param_read(params: ParamTable, msg: Any) -> Answer:
    """PARAM_REQUEST_READ by index or name; PX4 stays silent about a parameter it lacks."""
    if not for_us(msg.target_system, msg.target_component):
        return Answer()
    if 0 <= msg.param_index < len(params):
        name = params.names[msg.param_index]
    else:
        name = param_name(msg.param_id)
        if name not in params:
            return Answer(count="param_refused")
    return Answer([params.value_message(name)])


def param_set(params: ParamTable, msg: Any, allowed: bool) -> Answer:
    """PARAM_SET: the value checked and taken (``allowed``: the sender may command); the
    answer is the value now held, changed or not."""
    if not for_us(msg.target_system, msg.target_component):
        return Answer()
    name = param_name(msg.param_id)
    if name not in params:
        return Answer(count="param_refused")
    out = Answer()
    if not allowed:
        out.count = "commands_refused"
    else:
        try:
            params.set_from_wire(name, msg.param_value, msg.param_type)
            out.count = "param_sets"
        except ParamError as exc:
            out.count, out.refused = "param_refused", str(exc)
    out.replies.append(params.value_message(name))
    return out


def mission(msg: Any) -> Answer:
    """The mission protocol of a vehicle with no mission: an empty list, uploads refused,
    a clear accepted."""
    if not for_us(msg.target_system, msg.target_component):
        return Answer()
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if msg.get_type() == "MISSION_REQUEST_LIST":
        return Answer([m2.MAVLink_mission_count_message(*src, 0, msg.mission_type)])
    result = (
        m2.MAV_MISSION_ACCEPTED
        if msg.get_type() == "MISSION_CLEAR_ALL"
        else m2.MAV_MISSION_UNSUPPORTED
    )
    return Answer([m2.MAVLink_mission_ack_message(*src, result, msg.mission_type)])


def ping(msg: Any) -> Answer:
    """A PING request (target 0:0) is answered to its sender; an answer is left alone."""
    if msg.target_system == 0 and msg.target_component == 0:
        return Answer(
            [
                m2.MAVLink_ping_message(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            ]
        )
    return Answer()


def ftp(msg: Any) -> Answer:
    """MAVLink FTP answered "unknown command": this vehicle has no file system to serve, and
    clients (MAVProxy's parameter download, say) fall back to the parameter protocol."""
    if not for_us(msg.target_system, msg.target_component):
        return Answer()
    payload = bytes(msg.payload)
    seq = (payload[0] | payload[1] << 8) if len(payload) >= 2 else 0
    session = payload[2] if len(payload) > 2 else 0
    opcode = payload[3] if len(payload) > 3 else 0
    reply = bytearray(251)
    reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
    reply[2], reply[3], reply[4], reply[5] = session, FTP_NAK, 1, opcode
    reply[12] = FTP_ERR_UNKNOWN_COMMAND
    return Answer(
        [
            m2.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            )
        ]
    )


def timesync(msg: Any, clock_ns: int | None) -> Answer:
    """A TIMESYNC request (tc1 = 0) answered with the vehicle's clock and the sender's ts1;
    ``clock_ns`` None: no clock is offered (a lockstep vehicle's time waits for the stack)."""
    if msg.tc1 != 0 or clock_ns is None:
        return Answer()
    return Answer([m2.MAVLink_timesync_message(clock_ns, msg.ts1)])
