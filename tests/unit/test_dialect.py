"""The messages mavlink_bridge.dialect adds to pymavlink's common: their CRC extras by
MAVLink's rule (checked on messages pymavlink ships), and a round trip through pymavlink's
own parser."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as m2
from pymavlink.generator.mavcrc import x25crc

from mavlink_bridge import dialect


def _crc_extra(cls) -> int:
    """MAVLink's CRC extra: x25 over the name and each wire-order field's type and name (and
    array length), folded to a byte (pymavlink's generator, mavparse.py)."""
    c = x25crc((cls.msgname + " ").encode())
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        c.accumulate_str(types[name] + " ")
        c.accumulate_str(name + " ")
        if n:
            c.accumulate([n])
    return (c.crc & 0xFF) ^ (c.crc >> 8)


@pytest.mark.parametrize(
    ("cls", "n_base"),
    [(m2.MAVLink_battery_status_message, 9), (m2.MAVLink_actuator_output_status_message, 3),
     (m2.MAVLink_odometry_message, 15)],
)  # fmt: skip
def test_the_crc_rule_on_messages_pymavlink_ships(cls, n_base):
    """Only the base fields enter the CRC (extensions follow them on the wire)."""
    probe = type("P", (), {"msgname": cls.msgname, "fieldnames": cls.fieldnames,
                           "fieldtypes": cls.fieldtypes,
                           "ordered_fieldnames": cls.ordered_fieldnames[:n_base],
                           "array_lengths": cls.array_lengths[:n_base]})  # fmt: skip
    assert _crc_extra(probe) == cls.crc_extra


@pytest.mark.parametrize(
    ("cls", "args"),
    [
        (dialect.MAVLink_esc_status_message, (4, 123456789, [1, -2, 3, 4], [25.0, 24.5, 0, 0],
                                              [3.5, 0.25, 0, 0])),
        (dialect.MAVLink_esc_info_message, (0, 987654321, 7, 6, dialect.ESC_CONNECTION_TYPE_DSHOT,
                                            0b1011, [0, 1, 0, 0], [0, 0, 5, 0],
                                            [2500, 32767, -40, 0])),
    ],
)  # fmt: skip
def test_esc_messages_have_the_upstream_crc_and_survive_the_parser(cls, args):
    _round_trip(cls, args, whole=True)


@pytest.mark.parametrize(
    ("cls", "crc", "args"),
    [
        # the CRC extras of the MAVLink C headers (MAVLINK_MSG_ID_EVENT_CRC 160, ...)
        (dialect.MAVLink_event_message, 160, (0, 0, 0x0198C273, 4321, 65530, 0x33,
                                              [16, 0, 0, 0, 24] + [0] * 35)),
        (dialect.MAVLink_current_event_sequence_message, 106, (65535, 1)),
        (dialect.MAVLink_request_event_message, 33, (1, 1, 65534, 3)),
        (dialect.MAVLink_response_event_error_message, 77, (255, 190, 12, 20, 0)),
    ],
)  # fmt: skip
def test_the_events_messages_have_the_upstream_crc_and_survive_the_parser(cls, crc, args):
    assert cls.crc_extra == crc
    _round_trip(cls, args, whole=False)


def _round_trip(cls, args, whole: bool):
    """Packed and parsed back; ``whole``: no trailing zero bytes, so that MAVLink 2's
    truncation leaves the whole payload on the wire."""
    assert _crc_extra(cls) == cls.crc_extra
    sender = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    sender.robust_parsing = True
    wire = cls(*args).pack(sender)
    n = 12 + cls.unpacker.size  # MAVLink 2 framing, the whole payload
    assert len(wire) == n if whole else len(wire) <= n
    got = m2.MAVLink(None).parse_char(bytearray(wire))
    assert got is not None and got.get_type() == cls.msgname
    for name, value in zip(cls.fieldnames, args):
        assert getattr(got, name) == pytest.approx(value), name
