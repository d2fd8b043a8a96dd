"""PX4's answers to the messages that only ask (mavlink_bridge.px4.mavlink_receiver), alone."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as m2

from mavlink_bridge import codec
from mavlink_bridge.px4 import mavlink_receiver as rx
from mavlink_bridge.px4 import streams as px4_streams
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.params import vehicle_params


def _from(msg, system=255, component=190):
    mav = m2.MAVLink(None, srcSystem=system, srcComponent=component)
    return mav.parse_buffer(bytes(msg.pack(mav)))[0]


@pytest.fixture
def params(hr01):
    return vehicle_params(airframe_values(hr01), rate_hz=100, physics_hz=1000)


def test_addressing_is_px4_s():
    assert rx.for_us(1, 1) and rx.for_us(0, 0) and rx.for_us(1, 0)
    assert not rx.for_us(2, 1) and not rx.for_us(1, 191)


def test_command_int_params_are_floats_like_command_long():
    cmd = _from(
        m2.MAVLink_command_int_message(1, 1, 0, 22, 0, 0, 1, 2, 3, 4, 473977420, 85455940, 10.5)
    )
    assert rx.command_params(cmd) == [1, 2, 3, 4, 473977420.0, 85455940.0, 10.5]


def test_message_intervals_are_set_answered_and_refused():
    streams = px4_streams.StreamSet(px4_streams.MODE_ONBOARD, topic_hz=250.0)
    ask = _from(codec.message_interval_command(codec.ODOMETRY_ID, 4000))
    out = rx.information_command(ask, streams)
    assert out.replies[0].result == m2.MAV_RESULT_ACCEPTED and out.replies[0].target_system == 255
    assert streams.effective_hz(codec.ODOMETRY_ID) == pytest.approx(250.0)
    get = _from(codec.command_long(m2.MAV_CMD_GET_MESSAGE_INTERVAL, codec.ODOMETRY_ID))
    out = rx.information_command(get, streams)
    assert out.replies[1].interval_us == 4000
    nonsense = _from(codec.command_long(m2.MAV_CMD_REQUEST_MESSAGE, 9999))
    assert rx.information_command(nonsense, streams).replies[0].result == m2.MAV_RESULT_UNSUPPORTED
    unknown = _from(codec.command_long(m2.MAV_CMD_USER_1))
    out = rx.information_command(unknown, streams)
    assert (
        out.count == "unsupported_commands" and out.replies[0].result == m2.MAV_RESULT_UNSUPPORTED
    )


def test_params_read_by_index_and_name_set_checked_and_refused(params):
    by_index = rx.param_read(params, _from(m2.MAVLink_param_request_read_message(1, 1, b"", 0)))
    assert by_index.replies[0].param_index == 0 and by_index.replies[0].param_count == len(params)
    missing = rx.param_read(
        params, _from(m2.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1))
    )
    assert missing.replies == [] and missing.count == "param_refused"  # PX4 stays silent
    ok = rx.param_set(
        params,
        _from(m2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.8, m2.MAV_PARAM_TYPE_REAL32)),
        True,
    )
    assert ok.count == "param_sets" and params["COM_OF_LOSS_T"] == pytest.approx(0.8)
    bad = rx.param_set(
        params,
        _from(
            m2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", math.nan, m2.MAV_PARAM_TYPE_REAL32)
        ),
        True,
    )
    assert bad.count == "param_refused" and "finite" in bad.refused
    assert bad.replies[0].param_value == pytest.approx(0.8)  # the value held, unchanged
    denied = rx.param_set(
        params,
        _from(m2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.0, m2.MAV_PARAM_TYPE_REAL32)),
        False,
    )
    assert denied.count == "commands_refused" and params["COM_OF_LOSS_T"] == pytest.approx(0.8)


def test_no_mission_no_files_and_pings_and_clocks_answered():
    lst = rx.mission(_from(m2.MAVLink_mission_request_list_message(1, 1, 0)))
    assert lst.replies[0].count == 0
    up = rx.mission(_from(m2.MAVLink_mission_count_message(1, 1, 3, 0)))
    assert up.replies[0].type == m2.MAV_MISSION_UNSUPPORTED
    ftp = rx.ftp(
        _from(m2.MAVLink_file_transfer_protocol_message(0, 1, 1, [7, 0, 0, 4] + [0] * 247))
    )
    payload = ftp.replies[0].payload
    assert (
        payload[0] == 8 and payload[3] == rx.FTP_NAK and payload[12] == rx.FTP_ERR_UNKNOWN_COMMAND
    )
    assert rx.ping(_from(m2.MAVLink_ping_message(5, 3, 0, 0))).replies[0].target_system == 255
    assert rx.ping(_from(m2.MAVLink_ping_message(5, 3, 1, 1))).replies == []  # an answer
    ts = _from(m2.MAVLink_timesync_message(0, 123))
    assert rx.timesync(ts, 456).replies[0].tc1 == 456 and rx.timesync(ts, None).replies == []
