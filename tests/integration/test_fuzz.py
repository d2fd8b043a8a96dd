"""Structured fuzzing during a real-time flight: well-formed MAVLink frames (valid CRCs, the
peer's own system id) with hostile field values, to both processes, plus a flood of 10 000
COMMAND_INT in one second to each, from an address that is not the peer's.  Nothing crashes,
nothing non-finite reaches the plant or the rotors, every frame is refused and counted or
shed unread and counted (the strangers' budget), and the flight goes on: the flood is an
eighth of what bench/bench_flood.py measured both sides survive (docs/concepts/mavlink.md)."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import codec
from mavlink_bridge import link as link_mod
from tests.integration.procs import fly

RATE_HZ = 100
FLIGHT_S = 14.0
FLOOD = 10_000  # frames in one second to each side (80 000 survived: docs/concepts/mavlink.md)


class _Sender:
    """Packs frames as ``system:component`` (numbered, with CRCs) and sends them to a port."""

    def __init__(self, port: int, component: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=component)
        self.sent = 0

    def send(self, msg) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), self.addr)
        self.sent += 1


def _odometry(**bad):
    fields = dict(
        time_usec=5_000_000,
        frame_id=mavlink2.MAV_FRAME_LOCAL_NED,
        child_frame_id=mavlink2.MAV_FRAME_BODY_FRD,
        x=0.0,
        y=2.0,
        z=-2.0,
        q=[1.0, 0.0, 0.0, 0.0],
        vx=0.0,
        vy=0.0,
        vz=0.0,
        rollspeed=0.0,
        pitchspeed=0.0,
        yawspeed=0.0,
        pose_covariance=codec.NAN21,
        velocity_covariance=codec.NAN21,
        reset_counter=0,
        estimator_type=0,
        quality=100,
    )
    fields.update(bad)
    return mavlink2.MAVLink_odometry_message(**fields)


def _hostile_odometry():
    return [
        _odometry(x=math.nan),
        _odometry(vz=math.inf),
        _odometry(q=[0.0, 0.0, 0.0, 0.0]),
        _odometry(q=[math.nan, 0.0, 0.0, 0.0]),
        _odometry(frame_id=200),
        _odometry(child_frame_id=99),
        _odometry(z=-1e30),
        _odometry(vx=1e4),
        _odometry(yawspeed=-1e3),
        _odometry(time_usec=1),  # backwards: valid values, wrong clock
        _odometry(time_usec=2**62),  # leaps ahead: would end the task at once
    ]


def _actuators(controls, time_usec=10**12):
    c = list(controls) + [0.0] * (16 - len(controls))
    mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return mavlink2.MAVLink_hil_actuator_controls_message(time_usec, c, mode, 0)


def _hostile_actuators():
    return [
        _actuators([math.nan] * 6),
        _actuators([0.6, 0.6, math.inf, 0.6, 0.6, 0.6]),
        _actuators([-1e30] * 6),
        _actuators([1e30] * 6),
        _actuators([1.5, 0.6, 0.6, 0.6, 0.6, 0.6]),
        _actuators([-0.5] * 6),
        _actuators([0.0] * 6, time_usec=0),  # all rotors off, stamped in the past
    ]


def _command(command, *params):
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(1, 1, command, 0, *p)


def _bad_parameter_commands():
    arm, mode = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_CMD_DO_SET_MODE
    return [
        _command(arm, math.nan),
        _command(arm, 7.0),
        _command(mode, 1.0, math.nan),
        _command(mode, 1.0, math.inf),
        _command(mode, 1.0, 1e30),
        _command(mode, math.nan, 6.0),
        _command(mode, 1.0, 99.0),
    ]


def _noise():
    """Frames with out-of-range enums that the receiver must ignore without harm."""
    return [
        mavlink2.MAVLink_heartbeat_message(250, 250, 255, 2**32 - 1, 250, 3),
        mavlink2.MAVLink_command_ack_message(65535, 250, 255, -1, 0, 0),
        _command(65535, math.nan, math.inf, -math.inf),
    ]


def _fuzz(to_stack: _Sender, to_vehicle: _Sender, counts: dict, stop: threading.Event) -> None:
    odo, act, cmd, noise = (
        _hostile_odometry(),
        _hostile_actuators(),
        _bad_parameter_commands(),
        _noise(),
    )
    t_flood = time.monotonic() + 3.0
    flooded = False
    while not stop.is_set():
        for m in odo:
            to_stack.send(m)
        counts["odometry"] += len(odo)
        for m in act:
            to_vehicle.send(m)
        counts["actuators"] += len(act)
        for m in cmd:
            to_vehicle.send(m)
        counts["commands"] += len(cmd)
        for m in noise:
            to_stack.send(m)
            to_vehicle.send(m)
        counts["noise"] += 1  # one COMMAND_LONG of the noise to each side
        if not flooded and time.monotonic() >= t_flood:
            flooded = True
            # a command the vehicle answers (each would cost it an ACK), of a kind no other
            # frame here is: FLOOD in one second, to each side
            flood = mavlink2.MAVLink_command_int_message(
                1, 1, 0, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0, 0.0
            )
            t0 = time.monotonic()
            for i in range(FLOOD):
                to_vehicle.send(flood)
                to_stack.send(flood)
                if i % 100 == 99:
                    time.sleep(max(0.0, t0 + (i + 1) / FLOOD - time.monotonic()))
            counts["flood_s"] = time.monotonic() - t0
        time.sleep(0.02)


@pytest.mark.realtime
@pytest.mark.alone
def test_hostile_frames_during_a_flight_are_counted_and_change_nothing(tmp_path):
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--rate-hz", str(RATE_HZ), "--duration-s", str(FLIGHT_S)],
        ["--rate-hz", str(RATE_HZ), "--exit-when-landed"],
        "fuzz",
    )
    counts = {"odometry": 0, "actuators": 0, "commands": 0, "noise": 0}
    stop = threading.Event()
    try:
        veh_port = veh.wait_event("started", 30)["local_port"]
        off_port = off.wait_event("listening", 1)["local_port"]
        # the flight has begun (OFFBOARD and armed): the fuzzer speaks as the stack (1:191),
        # and PX4's answer to its bad arm commands, a COMMAND_ACK to 1:191, is the one the
        # stack would take for its own while it waits for its arm's (MAVLink's ACK names
        # no request: what signing, `--signing-key`, keeps out)
        veh.wait_event("offboard", 30)
        to_stack, to_vehicle = _Sender(off_port, 1), _Sender(veh_port, 191)
        fuzzer = threading.Thread(target=_fuzz, args=(to_stack, to_vehicle, counts, stop))
        fuzzer.start()
        try:
            # fuzz while the stack is surely still flying, so that every frame is judged
            time.sleep(FLIGHT_S - 3.0)
        finally:
            stop.set()
            fuzzer.join(10)
        assert off.wait(120) == 0, "".join(off.err)[-2000:]
        veh.wait(60)
    finally:
        off.kill()
        veh.kill()
    result = off.stdout_json()
    exit_event = veh.wait_event("exit", 1)
    stats, vlink, olink = exit_event["stats"], exit_event["link"], result["link"]
    print(f"sent {counts}; stack rejected {result['rejected_odometry']}, link {olink}; "
          f"vehicle {stats}, link {vlink}")
    assert counts.get("flood_s", 9.9) < 2.0 and counts["odometry"] > 1000  # the fuzzer did run

    def shed(link, msg_id: int) -> int:
        return int(link["shed_by_id"].get(str(msg_id), 0))

    # every hostile frame was refused and counted, or dropped unread with the flood (past the
    # strangers' budget, mavlink_bridge.link.StrangerBudget) and counted by its message id;
    # loopback drops nothing of this volume
    odometry = result["rejected_odometry"] + shed(olink, mavlink2.MAVLINK_MSG_ID_ODOMETRY)
    assert 0.99 * counts["odometry"] <= odometry <= counts["odometry"] + 2
    # heartbeats "from the vehicle" with a mode no PX4 has are not believed (nor obeyed)
    assert result["rejected_heartbeats"] > 0
    assert stats["rejected_commands"] <= counts["actuators"]
    actuators = stats["rejected_commands"] + shed(vlink, mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS)
    assert 0.99 * counts["actuators"] <= actuators <= counts["actuators"]
    assert stats["rejected_command_long"] <= counts["commands"]
    commands = stats["rejected_command_long"] + shed(vlink, mavlink2.MAVLINK_MSG_ID_COMMAND_LONG)
    assert 0.99 * counts["commands"] <= commands <= counts["commands"] + counts["noise"]
    # the flood (COMMAND_INT, sent by nothing else) was shed: each side read at most its
    # budget's burst and its rate over the flood's second
    allowed = link_mod.STRANGER_BURST + link_mod.STRANGER_RATE_HZ * (counts["flood_s"] + 0.5)
    for link in (olink, vlink):
        assert FLOOD - allowed <= shed(link, mavlink2.MAVLINK_MSG_ID_COMMAND_INT) <= FLOOD
    assert stats["handler_errors"] == 0  # no frame made a handler raise
    # none reached the rotors: the vehicle took exactly the stack's commands
    assert stats["commands"] <= result["cycles"] + 5
    # the flight went on: every cycle flown, tracking as without the fuzzer, landed on command
    assert result["cycles"] >= 0.97 * FLIGHT_S * RATE_HZ
    assert result["kpi"]["ep_norm_m"] < 0.05 and result["kpi"]["ea_deg"] < 1.0
    descent = veh.wait_event("descent", 1)
    assert descent["reason"] == "land commanded", descent
    data = np.loadtxt(tmp_path / "fuzz" / "offboard.csv", delimiter=",", skiprows=1)
    assert np.all(np.isfinite(data)) and data[:, 3].max() > 1.9  # climbed to 2 m
    assert math.isfinite(veh.wait_event("exit", 1)["z_m"])
