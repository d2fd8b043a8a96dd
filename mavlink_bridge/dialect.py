"""MAVLink 2 ``common`` as pymavlink ships it, plus the one field it lacks that PX4 needs.

SET_ATTITUDE_TARGET gained the extension field ``thrust_body`` (float[3], normalised thrust
in the body frame) in mavlink/mavlink PR #1600 (2021), for PX4's 3-D thrust setpoints
(PX4-Autopilot PR #16994, the fully-actuated offboard path of SPEC §13).  The ``common``
dialect bundled with pymavlink 2.4.50 does not carry it, so a message packed by pymavlink
would lose the field and one received would drop it.  This module replaces that one message
class with the upstream definition: the same id, CRC extra (extensions do not enter it) and
base payload, the three floats appended as MAVLink 2 extensions are; a sender that omits
them is read with zeros, as MAVLink 2 prescribes.  Importing it is enough
(:mod:`mavlink_bridge.link` and :mod:`mavlink_bridge.codec` do).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

_Base = mavlink2.MAVLink_message


class MAVLink_set_attitude_target_message(mavlink2.MAVLink_message):  # noqa: N801 - pymavlink's naming
    """SET_ATTITUDE_TARGET (#82) with the ``thrust_body`` extension (upstream common.xml)."""

    id = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
    msgname = "SET_ATTITUDE_TARGET"
    fieldnames = [
        "time_boot_ms",
        "target_system",
        "target_component",
        "type_mask",
        "q",
        "body_roll_rate",
        "body_pitch_rate",
        "body_yaw_rate",
        "thrust",
        "thrust_body",
    ]
    ordered_fieldnames = [
        "time_boot_ms",
        "q",
        "body_roll_rate",
        "body_pitch_rate",
        "body_yaw_rate",
        "thrust",
        "target_system",
        "target_component",
        "type_mask",
        "thrust_body",
    ]
    fieldtypes = ["uint32_t", "uint8_t", "uint8_t", "uint8_t"] + ["float"] * 6
    fielddisplays_by_name = {"type_mask": "bitmask"}
    fieldenums_by_name = {"type_mask": "ATTITUDE_TARGET_TYPEMASK"}
    fieldunits_by_name = {
        "time_boot_ms": "ms",
        "body_roll_rate": "rad/s",
        "body_pitch_rate": "rad/s",
        "body_yaw_rate": "rad/s",
    }
    native_format = bytearray(b"<IfffffBBBf")
    orders = [0, 6, 7, 8, 1, 2, 3, 4, 5, 9]
    lengths = [1, 4, 1, 1, 1, 1, 1, 1, 1, 3]
    array_lengths = [0, 4, 0, 0, 0, 0, 0, 0, 0, 3]
    crc_extra = 49
    unpacker = struct.Struct("<I4fffffBBB3f")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        time_boot_ms: int,
        target_system: int,
        target_component: int,
        type_mask: int,
        q: Sequence[float],
        body_roll_rate: float,
        body_pitch_rate: float,
        body_yaw_rate: float,
        thrust: float,
        thrust_body: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        _Base.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.time_boot_ms = time_boot_ms
        self.target_system = target_system
        self.target_component = target_component
        self.type_mask = type_mask
        self.q = q
        self.body_roll_rate = body_roll_rate
        self.body_pitch_rate = body_pitch_rate
        self.body_yaw_rate = body_yaw_rate
        self.thrust = thrust
        self.thrust_body = list(thrust_body)

    def pack(self, mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
        q, tb = self.q, self.thrust_body
        payload = self.unpacker.pack(
            self.time_boot_ms, q[0], q[1], q[2], q[3], self.body_roll_rate,
            self.body_pitch_rate, self.body_yaw_rate, self.thrust, self.target_system,
            self.target_component, self.type_mask, tb[0], tb[1], tb[2],
        )  # fmt: skip
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


mavlink2.MAVLink_set_attitude_target_message = MAVLink_set_attitude_target_message
mavlink2.mavlink_map[mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET] = (
    MAVLink_set_attitude_target_message
)


# --- ESC_INFO (#290) and ESC_STATUS (#291) --------------------------------------------------
# common.xml has carried both since 2019 (PX4 streams them from its esc_status topic:
# src/modules/mavlink/streams/ESC_INFO.hpp, ESC_STATUS.hpp), but pymavlink 2.4.50's bundled
# common does not.  The classes below are built from the upstream definitions: fields in XML
# order, each with its struct code and array length; the wire order is MAVLink's (by type
# size, largest first, stable), and each CRC extra was recomputed here from that wire order
# with pymavlink's own x25crc (tests/unit/test_dialect.py checks the rule on a message
# pymavlink ships).

_SIZES = {"Q": 8, "I": 4, "i": 4, "f": 4, "H": 2, "h": 2, "B": 1}
C_TYPES = {"Q": "uint64_t", "I": "uint32_t", "i": "int32_t", "f": "float", "H": "uint16_t",
           "h": "int16_t", "B": "uint8_t"}  # fmt: skip


def _message_class(
    msg_id: int, name: str, fields: list[tuple[str, str, int]], crc_extra: int,
    instance: str | None,
) -> type:
    """A pymavlink message class for a message of ``fields`` (name, struct code, array
    length or 0), in XML order."""
    wire = sorted(range(len(fields)), key=lambda i: -_SIZES[fields[i][1]])  # stable
    names = [f[0] for f in fields]
    wire_fields = [fields[i] for i in wire]
    fmt = "<" + "".join(f"{n}{c}" if n else c for _, c, n in wire_fields)
    offset = 0
    for fname, code, n in wire_fields:
        if fname == instance:
            break
        offset += _SIZES[code] * max(1, n)

    def __init__(self: Any, *args: Any) -> None:  # noqa: N807 - pymavlink's protocol
        _Base.__init__(self, msg_id, name)
        self._fieldnames = names
        self._instance_field = instance
        self._instance_offset = offset
        for fname, value in zip(names, args):
            setattr(self, fname, list(value) if isinstance(value, (list, tuple)) else value)

    def pack(self: Any, mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
        flat: list[Any] = []
        for fname, _, n in wire_fields:
            value = getattr(self, fname)
            flat.extend(value) if n else flat.append(value)
        payload = self.unpacker.pack(*flat)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)

    attrs = {
        "id": msg_id,
        "msgname": name,
        "fieldnames": names,
        "ordered_fieldnames": [f[0] for f in wire_fields],
        "fieldtypes": [C_TYPES[f[1]] for f in fields],
        "fielddisplays_by_name": {},
        "fieldenums_by_name": {},
        "fieldunits_by_name": {},
        "native_format": bytearray(("<" + "".join(c for _, c, _ in wire_fields)).encode()),
        "orders": [wire.index(i) for i in range(len(fields))],
        "lengths": [max(1, n) for _, _, n in wire_fields],
        "array_lengths": [n for _, _, n in wire_fields],
        "crc_extra": crc_extra,
        "unpacker": struct.Struct(fmt),
        "instance_field": instance,
        "instance_offset": offset,
        "__init__": __init__,
        "pack": pack,
    }
    cls = type(f"MAVLink_{name.lower()}_message", (mavlink2.MAVLink_message,), attrs)
    mavlink2.mavlink_map[msg_id] = cls
    return cls


MAVLINK_MSG_ID_ESC_INFO = 290
MAVLINK_MSG_ID_ESC_STATUS = 291
ESC_CONNECTION_TYPE_DSHOT = 5  # ESC_CONNECTION_TYPE (common.xml)

MAVLink_esc_info_message = _message_class(
    MAVLINK_MSG_ID_ESC_INFO,
    "ESC_INFO",
    [
        ("index", "B", 0),
        ("time_usec", "Q", 0),
        ("counter", "H", 0),
        ("count", "B", 0),
        ("connection_type", "B", 0),
        ("info", "B", 0),  # bit i: ESC index + i online
        ("failure_flags", "H", 4),
        ("error_count", "I", 4),
        ("temperature", "h", 4),  # [cdegC], INT16_MAX: unknown
    ],
    crc_extra=251,
    instance="index",
)
MAVLink_esc_status_message = _message_class(
    MAVLINK_MSG_ID_ESC_STATUS,
    "ESC_STATUS",
    [
        ("index", "B", 0),
        ("time_usec", "Q", 0),
        ("rpm", "i", 4),
        ("voltage", "f", 4),  # [V]
        ("current", "f", 4),  # [A]
    ],
    crc_extra=10,
    instance="index",
)


# --- the events interface: EVENT (#410), CURRENT_EVENT_SEQUENCE (#411), REQUEST_EVENT (#412),
# RESPONSE_EVENT_ERROR (#413) ------------------------------------------------------------------
# common.xml's since 2021 (PX4 v1.14 reports its health and arming checks through them:
# src/modules/mavlink/mavlink_events.cpp), absent from pymavlink 2.4.50's common; built as the
# ESC messages above, the CRC extras recomputed from the wire order (tests/unit/test_dialect.py).

MAVLINK_MSG_ID_EVENT = 410
MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE = 411
MAVLINK_MSG_ID_REQUEST_EVENT = 412
MAVLINK_MSG_ID_RESPONSE_EVENT_ERROR = 413
MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET = 1
MAV_EVENT_ERROR_REASON_UNAVAILABLE = 0
EVENT_ARGUMENTS_B = 40

MAVLink_event_message = _message_class(
    MAVLINK_MSG_ID_EVENT,
    "EVENT",
    [
        ("destination_component", "B", 0),
        ("destination_system", "B", 0),
        ("id", "I", 0),
        ("event_time_boot_ms", "I", 0),
        ("sequence", "H", 0),
        ("log_levels", "B", 0),  # internal << 4 | external (libevents' Log)
        ("arguments", "B", EVENT_ARGUMENTS_B),
    ],
    crc_extra=160,
    instance=None,
)
MAVLink_current_event_sequence_message = _message_class(
    MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE,
    "CURRENT_EVENT_SEQUENCE",
    [("sequence", "H", 0), ("flags", "B", 0)],
    crc_extra=106,
    instance=None,
)
MAVLink_request_event_message = _message_class(
    MAVLINK_MSG_ID_REQUEST_EVENT,
    "REQUEST_EVENT",
    [
        ("target_system", "B", 0),
        ("target_component", "B", 0),
        ("first_sequence", "H", 0),
        ("last_sequence", "H", 0),
    ],
    crc_extra=33,
    instance=None,
)
MAVLink_response_event_error_message = _message_class(
    MAVLINK_MSG_ID_RESPONSE_EVENT_ERROR,
    "RESPONSE_EVENT_ERROR",
    [
        ("target_system", "B", 0),
        ("target_component", "B", 0),
        ("sequence", "H", 0),
        ("sequence_oldest_available", "H", 0),
        ("reason", "B", 0),
    ],
    crc_extra=77,
    instance=None,
)
