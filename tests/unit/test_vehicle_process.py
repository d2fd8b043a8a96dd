"""The simulated vehicle's state machine, driven message by message (one real UDP socket)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.allocation import Allocation
from mavlink_bridge import codec
from mavlink_bridge.link import free_udp_port
from mavlink_bridge.px4.position_control import PositionGains, Setpoint, position_command
from mavlink_bridge.vehicle import SimulatedVehicle, VehicleConfig


def _vehicle(hr01, **kw):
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
        assert not v.armed and np.all(v.u_cmd == 0)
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


def test_safe_descent_law_holds_level_and_sinks_slowly(hr01):
    from dynamics.simulator import Simulator, SimulatorConfig
    from dynamics.state import State

    sim = Simulator(hr01, SimulatorConfig(ground=True))
    sim.reset(
        State(
            np.array([0, 0, 2.0]),
            np.array([0.3, -0.2, 0.0]),
            np.array([0.99, 0.05, 0.0, 0.1]) / np.linalg.norm([0.99, 0.05, 0, 0.1]),
            np.zeros(3),
        )
    )
    J = np.array(hr01.inertia_kg_m2)
    sp = Setpoint(np.array([0.0, 0.0, 2.0]), 0.0, descend=True)
    for _ in range(8000):
        if sim.on_ground:
            break
        u = position_command(sim.state, sp, sim.allocation, hr01.mass_kg, J, 9.81, PositionGains())
        sim.step(u)
    # MPC_LAND_SPEED 0.7 m/s, reached from a drifting, tilted start without overshoot
    assert sim.on_ground and sim.touchdown_speed_m_s < 0.8
    assert np.linalg.norm(sim.state.p_W[:2]) < 0.3  # the horizontal position was held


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
    monkeypatch.setattr("sys.stdin", io.StringIO("not a port\n"))
    with pytest.raises(ValueError, match="expected a port on stdin, got 'not a port'"):
        SimulatedVehicle(VehicleConfig(link="udpout:127.0.0.1:9", link_port_from_stdin=True), hr01)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # the orchestrator died first: EOF
    with pytest.raises(ValueError, match="expected a port on stdin, got ''"):
        SimulatedVehicle(VehicleConfig(link="udpout:127.0.0.1:9", link_port_from_stdin=True), hr01)
