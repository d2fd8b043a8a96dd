"""PX4's view of the vehicle: modes, parameters and their wire encoding, the airframe of a
URDF, the commander's rules, telemetry encoding and rates (pure modules, no sockets)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.allocation import Allocation
from dynamics.model import UnderActuatedError
from dynamics.state import State
from dynamics.vehicle import load_vehicle
from mavlink_bridge.px4 import telemetry as tm
from mavlink_bridge.px4.airframe import airframe_values, mav_type
from mavlink_bridge.px4.commander import Commander
from mavlink_bridge.px4.modes import FlightMode, custom_mode, mode_name, split_custom_mode
from mavlink_bridge.px4.params import (
    INT32,
    REAL32,
    ParamError,
    decode_value,
    encode_value,
    vehicle_params,
)
from tests.helpers import multirotor_urdf, write

m2 = mavlink2
ARM, MODE = m2.MAV_CMD_COMPONENT_ARM_DISARM, m2.MAV_CMD_DO_SET_MODE


# --- modes -------------------------------------------------------------------------------------


def test_custom_mode_packs_main_and_sub_as_px4_custom_mode_h():
    assert custom_mode(6) == 6 << 16 == 393216  # OFFBOARD
    assert custom_mode(4, 3) == (4 << 16) | (3 << 24) == 50593792  # AUTO.LOITER
    for m in FlightMode:
        assert split_custom_mode(m.custom_mode) == m.value
    names = {m: m.px4_name for m in FlightMode}
    assert names == {
        FlightMode.OFFBOARD: "OFFBOARD",
        FlightMode.TAKEOFF: "AUTO.TAKEOFF",
        FlightMode.HOLD: "AUTO.LOITER",
        FlightMode.LAND: "AUTO.LAND",
    }
    assert mode_name(255, 0) == "UNKNOWN" and mode_name(3) == "POSCTL"
    assert FlightMode.from_px4(4, 0) is FlightMode.HOLD  # AUTO without sub mode: Hold
    assert FlightMode.from_px4(3, 0) is None  # POSCTL needs sticks this vehicle has not


# --- parameters ------------------------------------------------------------------------------


def test_int_parameters_travel_bytewise_and_floats_as_float32():
    wire = encode_value(13, INT32)
    assert struct.pack("<f", wire) == struct.pack("<i", 13)  # the int's bytes in the float
    assert decode_value(wire, INT32) == 13
    assert decode_value(encode_value(-7, INT32), INT32) == -7
    assert encode_value(0.358, REAL32) == struct.unpack("<f", struct.pack("<f", 0.358))[0]


@pytest.fixture(scope="module")
def table(hr01_path):
    return vehicle_params(airframe_values(load_vehicle(hr01_path)), rate_hz=100, physics_hz=1000)


def test_parameter_table_lists_sorted_with_index_and_count(table):
    assert table.names == sorted(table.names) and len(table) == len(set(table.names))
    msg = table.value_message("COM_OF_LOSS_T")
    assert msg.param_count == len(table) and table.names[msg.param_index] == "COM_OF_LOSS_T"
    assert msg.param_type == REAL32 and msg.param_value == pytest.approx(0.5)
    mt = table.value_message("MAV_TYPE")
    assert mt.param_type == INT32 and decode_value(mt.param_value, INT32) == 13


def test_writable_parameters_are_checked_and_geometry_is_read_only(table):
    assert table.set("COM_OBL_RC_ACT", 5) == 5
    assert table.set("COM_OBL_RC_ACT", 2) == 2  # PX4's Manual: taken (flown as Land here)
    with pytest.raises(ParamError, match="one of"):
        table.set("COM_OBL_RC_ACT", 8)  # no such action in PX4
    with pytest.raises(ParamError, match=r"in \[0.05, 60\]"):
        table.set("COM_OF_LOSS_T", 0.0)
    with pytest.raises(ParamError, match="finite"):
        table.set("MIS_TAKEOFF_ALT", math.nan)
    with pytest.raises(ParamError, match="read-only"):
        table.set("CA_ROTOR0_PX", 1.0)
    assert table["CA_ROTOR0_PX"] == pytest.approx(0.358)


# --- airframe --------------------------------------------------------------------------------


def _px4_effectiveness(values: dict) -> np.ndarray:
    """6 x n effectiveness per unit normalised thrust, written from PX4's
    ActuatorEffectivenessRotors: force CT*axis, moment CT*(p x axis) - CT*KM*axis (FRD)."""
    n = int(values["CA_ROTOR_COUNT"])
    cols = []
    for i in range(n):
        p = np.array([values[f"CA_ROTOR{i}_P{c}"] for c in "XYZ"])
        a = np.array([values[f"CA_ROTOR{i}_A{c}"] for c in "XYZ"])
        a = a / np.linalg.norm(a)
        ct, km = values[f"CA_ROTOR{i}_CT"], values[f"CA_ROTOR{i}_KM"]
        cols.append(np.concatenate([ct * a, ct * np.cross(p, a) - ct * km * a]))
    return np.column_stack(cols)


@pytest.mark.parametrize(
    ("n", "alpha", "beta"),
    [(6, 25.0, 10.0), (6, 30.0, 0.0), (8, 20.0, 5.0)],
    ids=["hr01-like", "tilt30", "octo"],
)
def test_the_written_airframe_rebuilds_our_allocation_in_frd(tmp_path, n, alpha, beta):
    vehicle = load_vehicle(write(tmp_path, multirotor_urdf(n=n, alpha_deg=alpha, beta_deg=beta)))
    values = airframe_values(vehicle)
    assert values["MAV_TYPE"] == mav_type(n) and values["CA_ROTOR_COUNT"] == n
    assert values["CA_AIRFRAME"] == 0 and values["CA_METHOD"] == 0
    E = _px4_effectiveness(values)
    # ours: per unit u [Hz^2] in FLU; PX4's input x = u / u_max; FLU -> FRD flips y and z
    A = Allocation(vehicle).A * np.array([r.max_u_hz2 for r in vehicle.rotors])
    D = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(E, D @ A, rtol=1e-12, atol=1e-12)


def test_hr01_airframe_and_an_under_actuated_urdf(hr01_path, tmp_path):
    v = load_vehicle(hr01_path)
    values = airframe_values(v)
    r0 = v.rotors[0]
    assert values["CA_ROTOR0_CT"] == pytest.approx(r0.thrust_coeff_n_per_hz2 * r0.max_speed_hz**2)
    assert values["CA_ROTOR0_PX"] == pytest.approx(r0.position_m[0])
    # a cw rotor (about +axis) has its drag torque along +axis: PX4's KM is then negative
    assert (values["CA_ROTOR0_KM"] < 0) == (r0.turning_direction == "cw")
    flat = write(tmp_path, multirotor_urdf(alpha_deg=0.0, beta_deg=0.0), "flat.urdf")
    with pytest.raises(UnderActuatedError):
        airframe_values(load_vehicle(flat, check_actuation=False))


# --- commander -------------------------------------------------------------------------------


def _state(z=0.0, yaw=0.0):
    from dynamics.frames import quat_from_euler_zyx

    return State.at_rest(np.array([1.0, 2.0, z]), quat_from_euler_zyx(np.array([0, 0, yaw])))


def _cmd(c, command, *p, z=0.0, ground=True):
    params = [float(x) for x in p] + [0.0] * (7 - len(p))
    return c.command(command, params, _state(z), ground, 0.0)


def test_commander_arms_only_where_the_mode_can_run_as_v1_14(table):
    """PX4 v1.14 arms in the current mode only if it could run there (``canArm``): indoors,
    on motion capture alone, Hold has no global position and is refused (SITL: TEMPORARILY_
    REJECTED); OFFBOARD, chosen while disarmed whatever streams, arms with a setpoint stream
    and is refused without one; no manual control, COM_RC_IN_MODE 3, stops neither (SITL
    armed in Hold and in OFFBOARD with no RC at all)."""
    table.set("COM_RC_IN_MODE", 3)
    c = Commander(table)
    assert c.mode is FlightMode.HOLD and not c.global_position_valid and not c.manual_control
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_TEMPORARILY_REJECTED and not c.armed
    assert c.refusals[0] == "Preflight Fail: No valid global position estimate"
    c.offboard_signal = False
    assert _cmd(c, MODE, 1, 6, 0) == m2.MAV_RESULT_ACCEPTED and c.mode is FlightMode.OFFBOARD
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.refusals[0] == "Preflight Fail: No offboard signal"
    c.offboard_signal = True
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED and c.armed
    # armed, Hold cannot be entered without a global position (UserModeIntention::change)
    assert _cmd(c, MODE, 1, 4, 3, z=1.0, ground=False) == m2.MAV_RESULT_TEMPORARILY_REJECTED
    assert _cmd(c, m2.MAV_CMD_NAV_LOITER_UNLIM) == m2.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.mode is FlightMode.OFFBOARD
    assert _cmd(c, m2.MAV_CMD_NAV_LAND, z=1.0, ground=False) == m2.MAV_RESULT_ACCEPTED


def test_commander_arming_rules(table):
    c = Commander(table)
    c.global_position_valid = True  # outdoors, a GPS fused: Hold can run
    assert c.mode is FlightMode.HOLD and not c.armed
    assert c.system_status == m2.MAV_STATE_STANDBY
    assert _cmd(c, ARM, math.nan) == m2.MAV_RESULT_DENIED
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED and c.armed
    assert c.base_mode & m2.MAV_MODE_FLAG_SAFETY_ARMED and c.system_status == m2.MAV_STATE_ACTIVE
    assert _cmd(c, ARM, 0, z=3.0, ground=False) == m2.MAV_RESULT_DENIED and c.armed
    assert _cmd(c, ARM, 0, 21196, z=3.0, ground=False) == m2.MAV_RESULT_ACCEPTED and not c.armed
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED
    assert _cmd(c, ARM, 0) == m2.MAV_RESULT_ACCEPTED and not c.armed  # on the ground: fine


def test_commander_modes_take_off_and_land(table):
    c = Commander(table, home_z_m=0.0, home_alt_amsl_m=488.0)
    c.global_position_valid = True  # outdoors: take-off ends in Hold
    assert _cmd(c, m2.MAV_CMD_NAV_TAKEOFF) == m2.MAV_RESULT_DENIED  # arm first
    _cmd(c, ARM, 1)
    for main, sub, mode in (
        (6, 0, FlightMode.OFFBOARD),
        (4, 3, FlightMode.HOLD),
        (4, 6, FlightMode.LAND),
    ):
        assert _cmd(c, MODE, 1, main, sub, z=2.0, ground=False) == m2.MAV_RESULT_ACCEPTED
        assert c.mode is mode and c.custom_mode == custom_mode(main, sub)
    assert _cmd(c, MODE, 1, 3, 0) == m2.MAV_RESULT_UNSUPPORTED  # POSCTL
    assert _cmd(c, MODE, 0, 6, 0) == m2.MAV_RESULT_DENIED  # without CUSTOM_MODE_ENABLED
    # take-off to 3 m "AMSL" is below home: PX4 climbs to MIS_TAKEOFF_ALT (2.5 m) instead
    assert _cmd(c, m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == m2.MAV_RESULT_ACCEPTED
    assert c.mode is FlightMode.TAKEOFF and c.setpoint.p_W[2] == pytest.approx(2.5)
    assert _cmd(c, m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 498.0) == m2.MAV_RESULT_ACCEPTED
    assert c.setpoint.p_W[2] == pytest.approx(10.0)  # AMSL 498 m = 10 m above home
    assert c.landed_state(False) == m2.MAV_LANDED_STATE_TAKEOFF
    c.update(1.0, _state(z=9.95), False, None)
    assert c.mode is FlightMode.HOLD and c.landed_state(False) == m2.MAV_LANDED_STATE_IN_AIR
    assert _cmd(c, m2.MAV_CMD_NAV_LAND, z=9.95, ground=False) == m2.MAV_RESULT_ACCEPTED
    assert c.setpoint.descend and c.landed_state(False) == m2.MAV_LANDED_STATE_LANDING
    c.update(2.0, _state(), True, None)  # touched down: disarms COM_DISARM_LAND (2 s) later
    c.update(3.9, _state(), True, None)
    assert c.armed
    c.update(4.0, _state(), True, None)
    assert not c.armed and c.landed_state(True) == m2.MAV_LANDED_STATE_ON_GROUND
    assert ("disarmed", {"t_s": 4.0, "reason": "landed"}) in c.events


def test_indoors_a_take_off_ends_in_a_landing_where_hold_cannot_run(table):
    """v1.14: take-off done, the navigator asks for Hold; without a global position Hold
    cannot run and the mode fallback (``Failsafe::checkModeFallback``) lands."""
    c = Commander(table, home_z_m=0.0, home_alt_amsl_m=488.0)
    assert _cmd(c, MODE, 1, 4, 2) == m2.MAV_RESULT_DENIED  # take-off: arm first
    _cmd(c, MODE, 1, 6, 0)
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED
    assert _cmd(c, m2.MAV_CMD_NAV_TAKEOFF) == m2.MAV_RESULT_ACCEPTED  # local position enough
    c.update(1.0, _state(z=2.49), False, None)
    assert c.mode is FlightMode.LAND and c.setpoint.descend


@pytest.mark.parametrize(
    ("action", "gps", "mode"),
    [(4, False, FlightMode.LAND), (5, True, FlightMode.HOLD), (5, False, FlightMode.LAND)],
)
def test_offboard_loss_takes_the_action_com_obl_rc_act_names(hr01_path, action, gps, mode):
    """Hold (5) where it can run; indoors, without a global position, PX4 lands instead."""
    table = vehicle_params(airframe_values(load_vehicle(hr01_path)), rate_hz=100, physics_hz=1000)
    table.set("COM_OBL_RC_ACT", action)
    table.set("COM_OF_LOSS_T", 0.8)
    c = Commander(table)
    c.global_position_valid = gps
    _cmd(c, MODE, 1, 6, 0)
    _cmd(c, ARM, 1)
    c.update(1.0, _state(z=2.0), False, 0.79)  # within COM_OF_LOSS_T: nothing happens
    assert c.mode is FlightMode.OFFBOARD
    c.update(1.1, _state(z=2.0), False, 0.81)
    assert c.mode is mode and c.in_failsafe and c.system_status == m2.MAV_STATE_CRITICAL
    assert c.setpoint.p_W[2] == pytest.approx(2.0) and c.setpoint.descend == (
        mode is FlightMode.LAND
    )
    assert any(name == "failsafe" and d["action"] == mode.px4_name for name, d in c.events)


# --- telemetry -------------------------------------------------------------------------------


def test_geodetic_positions_agree_with_a_local_tangent_plane_formula():
    home = (47.397742, 8.545594, 488.0)
    geo = tm.Geodetic(home, np.array([2.0, 0.0, 0.0]))
    # independent: WGS-84 radii of curvature, small offsets (100 m east, 50 m north, 10 m up)
    a, e2 = 6378137.0, 6.69437999014e-3
    lat = math.radians(home[0])
    rn = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    rm = rn * (1 - e2) / (1 - e2 * math.sin(lat) ** 2)
    lat_d, lon_d, alt = geo.geodetic(np.array([102.0, 50.0, 10.0]))
    assert lat_d == pytest.approx(home[0] + math.degrees(50.0 / (rm + home[2])), abs=2e-8)
    assert lon_d == pytest.approx(
        home[1] + math.degrees(100.0 / ((rn + home[2]) * math.cos(lat))), abs=2e-8
    )
    assert alt == pytest.approx(498.0, abs=2e-3)  # the earth's curvature over 112 m: < 1 mm
    assert geo.geodetic(np.array([2.0, 0.0, 0.0])) == pytest.approx(home)


def test_home_strings_are_checked():
    assert tm.parse_home("47.1,8.5,400") == (47.1, 8.5, 400.0)
    for bad in ("47,8", "91,8,400", "nan,8,400", "0,0,0", "a,b,c"):
        with pytest.raises(ValueError):
            tm.parse_home(bad)


def test_encoded_telemetry_is_the_state_in_ned_and_frd(hr01_path):
    from dynamics.frames import quat_from_euler_zyx

    v = load_vehicle(hr01_path)
    geo = tm.Geodetic(tm.DEFAULT_HOME, np.zeros(3))
    enc = tm.Encoder(v, geo)
    q = quat_from_euler_zyx(np.array([0.1, -0.2, 0.3]))  # ENU/FLU roll, pitch, yaw
    s = tm.Snapshot(
        1.5,
        State(
            np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.5, 1.0]), q, np.array([0.01, 0.02, 0.03])
        ),
        True,
        m2.MAV_LANDED_STATE_IN_AIR,
        tm.Battery(),
    )
    att = enc.attitude(s)
    # NED/FRD: roll and pitch change sign with y and z, yaw is measured from north
    assert att.roll == pytest.approx(0.1) and att.pitch == pytest.approx(0.2)
    assert att.yaw == pytest.approx(math.pi / 2 - 0.3)
    assert att.rollspeed == pytest.approx(0.01) and att.pitchspeed == pytest.approx(-0.02)
    lp = enc.local_position_ned(s)
    assert (lp.x, lp.y, lp.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx((-0.5, 0.5, -1.0))
    gp = enc.global_position_int(s)
    assert (
        gp.relative_alt == 3000
        and gp.vz == -100
        and gp.hdg == round(math.degrees(math.pi / 2 - 0.3) * 100)
    )
    ss = enc.sys_status(s)
    assert ss.onboard_control_sensors_health & m2.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_present == ss.onboard_control_sensors_enabled
    av = enc.autopilot_version()
    assert av.capabilities & m2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not av.capabilities & m2.MAV_PROTOCOL_CAPABILITY_FTP  # honest: no file server


def test_the_battery_drains_with_rotor_power(hr01_path):
    v = load_vehicle(hr01_path)
    b = tm.Battery()
    hover = Allocation(v).hover_u(v.mass_kg, 9.81)
    b.update(1.0, v, hover)
    assert 10.0 < b.current_a < 60.0  # a 3.5 kg hexarotor hovers on a few hundred watts
    v0 = b.voltage_v
    for _ in range(300):
        b.update(1.0, v, hover)
    assert b.remaining < 0.9 and b.voltage_v < v0
    idle = tm.Battery()
    idle.update(1.0, v, np.zeros(6))
    assert idle.current_a == pytest.approx(5.0 / 25.2, rel=1e-3)  # avionics only


def test_armed_without_a_take_off_px4_disarms_after_com_disarm_prflt(table):
    """Commander::handleAutoDisarm: COM_DISARM_PRFLT (10 s) after arming with no take-off."""
    c = Commander(table)
    c.global_position_valid = True
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED
    c.update(9.99, _state(), True, None)
    assert c.armed
    c.update(10.0, _state(), True, None)
    assert not c.armed and c.events[-1][1]["reason"] == "auto disarm: no take-off"
    assert _cmd(c, ARM, 1) == m2.MAV_RESULT_ACCEPTED  # a new arming, a new 10 s
    c.update(10.5, _state(z=0.3), False, None)  # took off: the rule no longer applies
    c.update(25.0, _state(z=0.3), False, None)
    assert c.armed


def test_outdoors_a_failsafe_holds_for_com_fail_act_t_before_landing(table):
    """v1.14's failsafe framework: the action waits COM_FAIL_ACT_T (5 s) in Hold where Hold can
    run; indoors (no global position) it lands at once (the parametrized test above)."""
    table.set("COM_OBL_RC_ACT", 4)
    c = Commander(table)
    c.global_position_valid = True
    _cmd(c, MODE, 1, 6, 0)
    _cmd(c, ARM, 1)
    c.update(1.0, _state(z=2.0), False, 0.6)  # COM_OF_LOSS_T 0.5 s passed
    assert c.mode is FlightMode.HOLD and c.in_failsafe
    assert c.events[-2][1]["hold_first_s"] == 5.0
    c.update(5.99, _state(z=2.0), False, None)
    assert c.mode is FlightMode.HOLD
    c.update(6.0, _state(z=2.0), False, None)
    assert c.mode is FlightMode.LAND and c.setpoint.descend
