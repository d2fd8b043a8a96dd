"""The preflight checklist as a pure function, and the arming checks and STATUSTEXT chunks it
reads: each failed line names the parameter that fixes it."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as m2

from dynamics.state import State
from mavlink_bridge import codec
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.commander import TEMPORARILY_REJECTED, Commander
from mavlink_bridge.px4.params import PX4_V1_14_DEFAULTS, load_px4_defaults, vehicle_params
from mavlink_bridge.px4.preflight import checklist, demand_b_s


def _table(hr01):
    return vehicle_params(airframe_values(hr01), rate_hz=250, physics_hz=1000)


def test_the_generated_values_pass_every_line(hr01):
    t = _table(hr01)
    checks = checklist(
        t.values(), dict(airframe_values(hr01)), 250, odometry_hz=250.0, prearm_ok=True,
        eph_m=0.004,
    )  # fmt: skip
    assert [c.name for c in checks if c.ok is False] == []
    assert {c.name for c in checks if c.ok is None} == set()
    # a truth-fed vehicle gives no covariance: the local-position line cannot judge (n/a)
    checks = checklist(t.values(), dict(airframe_values(hr01)), 250, odometry_hz=250.0,
                       prearm_ok=True)  # fmt: skip
    assert {c.name for c in checks if c.ok is None} == {"local position"}


def test_no_local_position_and_vision_not_fused_name_their_fixes(hr01):
    t = _table(hr01)
    t.set("EKF2_EV_CTRL", 8)  # yaw only
    checks = {c.name: c for c in checklist(t.values(), dict(airframe_values(hr01)), 100,
                                           odometry_hz=100.0, prearm_ok=False, eph_m=14.14)}  # fmt: skip
    assert (
        checks["external vision"].ok is False
        and "EKF2_EV_CTRL = 11" in checks["external vision"].fix
    )
    assert checks["local position"].ok is False and "--mocap" in checks["local position"].fix
    assert "14.140 m" in checks["local position"].text


def test_stock_values_fail_with_each_fix_named(hr01):
    t = _table(hr01)
    load_px4_defaults(t)
    checks = {c.name: c for c in checklist(t.values(), dict(airframe_values(hr01)), 250,
                                           odometry_hz=200.0, prearm_ok=False)}  # fmt: skip
    for name, fix in (("manual control", "COM_RC_IN_MODE = 4"), ("companion port", "MAV_1_CONFIG = 102"),
                      ("estimator rate", "IMU_INTEG_RATE = 250"), ("motor outputs", "PWM_MAIN_FUNC6 = 106"),
                      ("offboard loss action", "COM_OBL_RC_ACT = 4"),
                      ("indoor sensors", "EKF2_BARO_CTRL = 0, EKF2_MAG_TYPE = 5")):  # fmt: skip
        assert checks[name].ok is False and fix in checks[name].fix, checks[name]
        assert "->" in checks[name].line()
    assert checks["geometry"].ok  # PX4's defaults leave the airframe alone


def test_a_geometry_from_another_urdf_is_caught(hr01):
    t = _table(hr01)
    other = dict(airframe_values(hr01))
    other["CA_ROTOR2_PX"] += 0.01
    c = checklist(t.values(), other, 100, odometry_hz=100.0, prearm_ok=True)[0]
    assert c.name == "geometry" and not c.ok and "CA_ROTOR2_PX" in c.text


def test_the_link_budget_line_is_the_streams_arithmetic(hr01):
    """Onboard's streams (v1.14's, as far as their topics exist here) + ODOMETRY at 250 Hz ask
    ~80 kB/s: over half a 921600-baud UART."""
    t = _table(hr01)
    t.param("MAV_1_RATE").value = 0
    need = demand_b_s(250, 250)
    assert 78e3 < need < 82e3
    line = {c.name: c for c in checklist(t.values(), dict(airframe_values(hr01)), 250,
                                         odometry_hz=250.0, prearm_ok=True)}["link budget"]  # fmt: skip
    assert line.ok is False and "MAV_1_RATE = 92160" in line.fix
    assert demand_b_s(100, 100) < 46080  # 100 Hz fits even PX4's default half


def test_arming_is_denied_in_px4_s_words_without_a_ground_station_and_not_for_rc(hr01):
    t = _table(hr01)
    s = State.at_rest(np.zeros(3), np.array([1.0, 0, 0, 0]))
    c = Commander(t)
    c.global_position_valid = True  # outdoors: Hold can run
    assert c.arming_checks() == []
    t.param("COM_RC_IN_MODE").value = 3  # no RC: fails no mode of this vehicle (modeCheck.cpp)
    assert c.arming_checks() == []
    t.param("NAV_DLL_ACT").value = 2
    assert (
        c.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], s, True, 0.0)
        == TEMPORARILY_REJECTED
    )
    assert not c.armed
    assert c.refusals == [
        "Preflight Fail: No connection to the ground control station",
    ]
    c.gcs_connected = True
    assert (
        c.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], s, True, 0.0)
        == m2.MAV_RESULT_ACCEPTED
    )


def test_long_statustext_goes_in_chunks_that_join_back():
    text = "Preflight Fail: No connection to the ground control station"
    chunks = codec.statustext(text, m2.MAV_SEVERITY_CRITICAL)
    assert len(chunks) == 2 and chunks[0].id == chunks[1].id != 0
    assert [c.chunk_seq for c in chunks] == [0, 1]
    assert (
        b"".join(
            bytes(c.text, "latin-1") if isinstance(c.text, str) else c.text for c in chunks
        ).decode()
        == text
    )
    assert len(codec.statustext("short")) == 1 and codec.statustext("short")[0].id == 0
    exact = codec.statustext("x" * 50)
    assert len(exact) == 1
    assert len(codec.statustext("x" * 100)) == 3  # two full chunks and the empty terminator


def test_stock_defaults_cover_the_lab_parameters(hr01):
    t = _table(hr01)
    changed = load_px4_defaults(t)
    assert {"COM_RC_IN_MODE", "MAV_1_CONFIG", "IMU_INTEG_RATE", "PWM_MAIN_FUNC1"} <= set(changed)
    assert t["MAV_1_CONFIG"] == 0 and t["IMU_INTEG_RATE"] == PX4_V1_14_DEFAULTS["IMU_INTEG_RATE"]


def test_the_chunks_join_back_on_the_receiving_side():
    joiner = codec.StatustextJoiner()
    text = "Preflight Fail: No connection to the ground control station"
    out = [joiner.add(c) for c in codec.statustext(text)]
    assert out == [None, text]
    assert joiner.add(codec.statustext("Arming denied")[0]) == "Arming denied"
