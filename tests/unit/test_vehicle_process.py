"""The simulated vehicle's state machine, driven message by message (one real UDP socket)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.allocation import Allocation
from dynamics.frames import quat_to_rot
from mavlink_bridge import codec
from mavlink_bridge.link import free_udp_port
from mavlink_bridge.px4 import events as px4_events
from mavlink_bridge.vehicle import SimulatedVehicle, VehicleConfig


def _vehicle(hr01, **kw):
    """A vehicle on ground truth (these tests are about its state machine; the estimator's
    rules have tests of their own below) unless ``odometry`` says otherwise, with a GPS
    (Hold can run: the indoor rules have tests of their own) unless ``gps`` says otherwise."""
    kw.setdefault("odometry", "truth")
    kw.setdefault("gps", True)
    v = SimulatedVehicle(VehicleConfig(link=f"udpout:127.0.0.1:{free_udp_port()}", **kw), hr01)
    v.ep.open()
    return v


def _from(msg, system=1, component=191):
    """``msg`` as the vehicle receives it from ``system:component`` (packed and parsed)."""
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    return mav.parse_buffer(bytes(msg.pack(mav)))[0]


def _hover_cmd(hr01, scale=1.3):
    u = Allocation(hr01).hover_u(hr01.mass_kg, 9.81) * scale
    return _from(codec.encode_actuators(u, hr01.max_speed_hz, 0, armed=True))


def test_motor_output_is_refused_while_disarmed(hr01, capsys):
    v = _vehicle(hr01)
    try:
        assert v.handle(_hover_cmd(hr01), 0.0) is False
        for _ in range(50):
            v.tick()
        assert v.sim.on_ground and v.sim.state.p_W[2] == 0.0
        time.sleep(0.6)  # the command above is no stream any more
        v.handle(_from(codec.arm_command(True)), 0.0)
        v.handle(_from(codec.offboard_mode_command()), 0.0)
        assert v.armed and not v.offboard  # PX4's rule: no OFFBOARD before setpoints stream
        for _ in range(3):
            v.handle(_hover_cmd(hr01), 0.0)  # the stream (not applied: not in OFFBOARD yet)
        assert v.sim.on_ground
        v.handle(_from(codec.offboard_mode_command()), 0.0)
        assert v.armed and v.offboard
        assert v.handle(_hover_cmd(hr01), 0.0) is True
        for _ in range(100):  # 1 s at 100 Hz with 30 % more than hover thrust
            v.tick()
        assert not v.sim.on_ground and v.sim.state.p_W[2] > 0.3
        v.handle(_from(codec.arm_command(False)), 0.0)
        assert v.armed  # PX4 refuses a disarm in the air ...
        force = codec.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
        v.handle(_from(force), 0.0)  # ... unless forced with its magic number
        assert not v.armed and np.all(v.osp.u == 0) and not v.osp.active
    finally:
        v.ep.close()
    assert '"event": "armed"' in capsys.readouterr().out


def test_non_finite_commands_are_rejected_and_counted(hr01):
    v = _vehicle(hr01)
    try:
        v.handle(_from(codec.arm_command(True)), 0.0)
        u = Allocation(hr01).hover_u(hr01.mass_kg, 9.81)
        bad = codec.encode_actuators(u, hr01.max_speed_hz, 0, armed=True)
        bad.controls = [float("nan")] * 16
        bad = _from(bad)
        assert v.handle(bad, 0.0) is False and v.stats["rejected_commands"] == 1
    finally:
        v.ep.close()


def test_a_landing_is_flown_by_px4_s_chain_and_touches_down_gently(hr01):
    """LAND from a drifting, tilted start at 2 m: v1.14's position controller (collective
    thrust along body z, the attitude that points it) through the inner loop and allocator."""
    from dynamics.state import State

    v = _vehicle(hr01)
    try:
        q = np.array([0.99, 0.05, 0.0, 0.1]) / np.linalg.norm([0.99, 0.05, 0, 0.1])
        v.sim.reset(State(np.array([0, 0, 2.0]), np.array([0.3, -0.2, 0.0]), q, np.zeros(3)))
        v.handle(_from(codec.arm_command(True)), 0.0)
        v.handle(_from(codec.land_command()), 0.0)
        assert v.armed and v.commander.mode.px4_name == "AUTO.LAND"
        tilt = 0.0
        for _ in range(3000):  # 30 s at 100 Hz
            v.tick()
            R = quat_to_rot(v.sim.state.q_WB)
            tilt = max(tilt, float(np.degrees(np.arccos(np.clip(R[2, 2], -1, 1)))))
            if not v.armed:
                break
        # MPC_LAND_SPEED 0.7 m/s; PX4's limit for a landing we accept: 1 m/s
        assert v.sim.touchdown_speed_m_s is not None and v.sim.touchdown_speed_m_s < 1.0
        assert np.linalg.norm(v.sim.state.p_W[:2]) < 0.5  # the horizontal position was held
        assert tilt < 20.0 and not v.armed  # it tilts to move (a multicopter's way), then disarms
    finally:
        v.ep.close()


def test_bad_rates_and_losses_are_refused():
    with pytest.raises(ValueError, match="multiple"):
        VehicleConfig(rate_hz=300, physics_hz=1000)
    with pytest.raises(ValueError, match="probability"):
        VehicleConfig(loss=1.5)


def test_unsupported_commands_are_acknowledged_as_such(hr01):
    v = _vehicle(hr01)
    sent = []
    v.ep.send = lambda msg: sent.append(msg) or True  # capture instead of the socket
    try:
        v.handle(_from(codec.command_long(mavlink2.MAV_CMD_USER_1)), 0.0)
    finally:
        v.ep.close()
    assert sent[-1].result == mavlink2.MAV_RESULT_UNSUPPORTED


def test_the_link_port_can_come_from_stdin(hr01, monkeypatch):
    """``--link-port-from-stdin``: the port of the link is the first line of stdin (the
    orchestrator of a lockstep flight starts the vehicle beside a stack still starting)."""
    import io

    port = free_udp_port()
    monkeypatch.setattr("sys.stdin", io.StringIO(f"{port}\n"))
    veh = SimulatedVehicle(
        VehicleConfig(link="udpout:127.0.0.1:9", link_port_from_stdin=True), hr01
    )
    try:
        assert veh.ep.spec.port == port and veh.ep.spec.host == "127.0.0.1"
    finally:
        for link in veh.links:
            link.ep.close()
    mocap = free_udp_port()
    monkeypatch.setattr("sys.stdin", io.StringIO(f"{port} {mocap}\n"))
    veh = SimulatedVehicle(
        VehicleConfig(
            link="udpout:127.0.0.1:9", link_port_from_stdin=True, mocap="udpout:127.0.0.1:9"
        ),
        hr01,
    )
    try:  # a second number: the motion capture's port
        assert veh.ep.spec.port == port and veh.mocap_ep.spec.port == mocap
    finally:
        for link in veh.links:
            link.ep.close()
    monkeypatch.setattr("sys.stdin", io.StringIO("not a port\n"))
    with pytest.raises(ValueError, match="expected a port on stdin, got 'not a port'"):
        SimulatedVehicle(VehicleConfig(link="udpout:127.0.0.1:9", link_port_from_stdin=True), hr01)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # the orchestrator died first: EOF
    with pytest.raises(ValueError, match="expected a port on stdin, got ''"):
        SimulatedVehicle(VehicleConfig(link="udpout:127.0.0.1:9", link_port_from_stdin=True), hr01)


def _vision(v, t_us=None):
    """External vision of the vehicle's true pose, as the stack forwards it (LOCAL_FRD)."""
    t = int(round(v.sim.t_s * 1e6)) if t_us is None else t_us
    return _from(codec.encode_vision(v.sim.state, t))


def test_without_external_vision_px4_has_no_position_and_refuses_to_arm(hr01):
    """The estimate (the default): no vision, no local position, and arming in Hold is
    refused with v1.14's words; vision forwarded at 100 Hz validates it and arming passes."""
    v = _vehicle(hr01, odometry="estimate")
    sent = []
    v.ep.send = lambda msg: sent.append(msg) or True
    try:
        for _ in range(20):
            v.tick()
        assert not v.estimate.xy_valid
        v.handle(_from(codec.arm_command(True)), 0.0)
        assert not v.armed
        # v1.14's words as an event (modeCheck.cpp sends no STATUSTEXT), with the modes the
        # check blocks: Hold (nav_state 4) among them, OFFBOARD (14) not
        texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
        assert not any("local position" in t for t in texts), texts
        said = [px4_events.decode(m) for m in sent if m.get_type() == "EVENT"]
        local = [d for d in said if d is not None and d.name == "check_modes_local_pos"]
        assert local and local[0].modes >> 4 & 1 and not local[0].modes >> 14 & 1, said
        for _ in range(30):
            v.handle(_vision(v), 0.0)
            v.tick()
        assert v.estimate.xy_valid and v.estimate.z_valid and v.estimate.eph_m < 0.05
        v.handle(_from(codec.arm_command(True)), 0.0)
        assert v.armed
    finally:
        v.ep.close()


def test_losing_vision_in_hold_dead_reckons_then_descends_without_a_position(hr01):
    """Hold on vision; the vision stops: EKF2_NOAID_TOUT later the local position is invalid
    and the failsafe is Descend (AUTO.LAND, no position held), which lands and disarms."""
    from dynamics.state import State

    v = _vehicle(hr01, odometry="estimate")
    v.params.set("EKF2_NOAID_TOUT", 1_000_000)  # 1 s, to keep the test short
    try:
        v.sim.reset(State.at_rest(np.array([0.0, 0.0, 1.5]), np.array([1.0, 0, 0, 0])))
        # vision fusion starts once EKF2's horizon (EKF2_GPS_DELAY's 110 ms with the GPS that
        # lets Hold run) reaches the samples; it falls a few cm meanwhile
        for _ in range(16):
            v.handle(_vision(v), 0.0)
            v.tick()
        v.handle(_from(codec.arm_command(True)), 0.0)
        assert v.armed and v.commander.mode.px4_name == "AUTO.LOITER"
        z_hold = float(v.commander.setpoint.p_W[2])
        for _ in range(300):  # 3 s of Hold on vision
            v.handle(_vision(v), 0.0)
            v.tick()
        assert abs(v.sim.state.p_W[2] - z_hold) < 0.1 and v.commander.mode.px4_name == "AUTO.LOITER"
        for _ in range(80):  # 0.8 s without: still valid (dead reckoning), still holding
            v.tick()
        assert v.estimate.xy_valid and v.commander.mode.px4_name == "AUTO.LOITER"
        for _ in range(3000):
            v.tick()
            if not v.armed:
                break
        assert v.commander.blind or not v.armed
        assert v.sim.touchdown_speed_m_s is not None and v.sim.touchdown_speed_m_s < 1.0
        assert not v.armed
    finally:
        v.ep.close()


def test_odometry_carries_the_velocity_in_local_ned_as_v1_14_sends_ekf2_s(hr01):
    """ODOMETRY.hpp: EKF2's vehicle_odometry has velocity_frame NED, so child_frame_id is
    MAV_FRAME_LOCAL_NED and vx, vy, vz are north, east, down; body FRD stays an option."""
    from dynamics.state import State

    for frame, child in (("local_ned", mavlink2.MAV_FRAME_LOCAL_NED), ("body_frd", None)):
        kw = {} if frame == "local_ned" else {"velocity_frame": frame}
        v = _vehicle(hr01, **kw)
        try:
            east = np.array([1.0, 0.0, 0.0, 0.0])  # level, the nose along ENU x (east)
            v.sim.reset(State(np.array([0, 0, 1.0]), np.array([1.0, 0.0, 0.5]), east, np.zeros(3)))
            m = v._odometry_message(0)
            if child is None:  # ENU (1, 0, 0.5) seen from a body facing east: forward and up
                assert m.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD
                assert (m.vx, m.vy, m.vz) == pytest.approx((1.0, 0.0, -0.5), abs=1e-9)
            else:  # ENU east and up: NED (0, 1, -0.5)
                assert m.child_frame_id == child
                assert (m.vx, m.vy, m.vz) == pytest.approx((0.0, 1.0, -0.5), abs=1e-9)
        finally:
            v.ep.close()
