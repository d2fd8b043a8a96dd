"""Real ground stations against the simulated vehicle: MAVProxy as system 255 beside our stack,
MAVSDK (its gRPC mavsdk_server) in a network namespace of its own, and the command rules
(addressing, allow-list, signing) checked from a raw client.  All traffic is on 127.0.0.1."""

from __future__ import annotations

import json
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.vehicle import default_urdf_path, load_vehicle
from mavlink_bridge import codec, dialect
from mavlink_bridge.link import MavEndpoint, free_udp_port, read_tlog
from mavlink_bridge.px4 import events as px4_events
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.params import vehicle_params
from tests.integration.ground import MavProxy
from tests.integration.procs import Proc, fly

STATUS_MESSAGES = (
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "HOME_POSITION",
    "BATTERY_STATUS",
    "HEARTBEAT",
)  # no ODOMETRY: PX4's Normal mode (a ground station's link) does not stream it


def _loss_lines(tlog: Path) -> list[str]:
    """The losses pymavlink's ``mavlogdump.py --show-loss`` reports in ``tlog``.

    pymavlink 2.4.50 reads a .tlog through its mmap reader, which scans the whole file once and
    rewinds without resetting its sequence tracking: it prints one spurious "lost N" at the
    first message of each source even for a perfect log (an ideal 600-message file shows
    "lost 254").  Those lines are left out; every other "lost" line is a real gap.
    """
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--show-loss",
            "--show-source",
            str(tlog),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout.splitlines()
    assert len(out) > 1000, "mavlogdump read (almost) nothing"
    seen: set[str] = set()
    lost, first = [], False
    for line in out:
        if line.startswith("lost "):
            if not first:
                lost.append(line)
            continue
        source = line[line.rfind("srcSystem=") :]
        first = source not in seen
        seen.add(source)
    return lost


def _udp_receive_drops() -> int:
    """Datagrams the kernel dropped at a full receive buffer (``RcvbufErrors`` in /proc/net/snmp,
    counted for this network namespace)."""
    rows = [
        r.split() for r in Path("/proc/net/snmp").read_text().splitlines() if r.startswith("Udp:")
    ]
    return int(dict(zip(rows[0][1:], rows[1][1:]))["RcvbufErrors"])


def _assert_no_loss_but_the_readers(line: str, drops_before: int, unknown: int = 0) -> None:
    """MAVProxy's ``link`` line shows no message lost but those the kernel dropped because a
    reader fell behind (a ground station is a Python process; on a loaded machine its receive
    buffer can fill) and ``unknown`` ones its pymavlink cannot decode (2.4.50's dialects lack
    PX4's events, EVENT and CURRENT_EVENT_SEQUENCE, and count each one's number as lost, as
    they would with PX4 v1.14 itself).  The vehicle's own log, checked separately, shows it
    sent every number."""
    m = re.search(r"\b(\d+) lost, [\d.]+% loss", line)
    assert m, line
    dropped = _udp_receive_drops() - drops_before
    assert int(m.group(1)) <= dropped + unknown, (
        f"{line.strip()} (kernel receive-buffer drops: {dropped}, events: {unknown})"
    )


EVENT_IDS = (410, 411, 412, 413)  # EVENT ... RESPONSE_EVENT_ERROR (mavlink_bridge.dialect)


def _events_sent(tlog: Path) -> int:
    """How many of PX4's events messages the vehicle sent on the link of ``tlog``."""
    return sum(
        1 for _, m in read_tlog(tlog)
        if m.get_msgId() in EVENT_IDS and m.get_srcSystem() == 1
    )  # fmt: skip


def test_the_loss_check_sees_a_real_gap_and_only_that(tmp_path):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def tlog(path: Path, skip_at: int | None) -> Path:
        with path.open("wb") as f:
            for i in range(1200):
                data = mavlink2.MAVLink_attitude_message(i, 0, 0, 0, 0, 0, 0).pack(mav)
                mav.seq = (mav.seq + (3 if i == skip_at else 1)) % 256
                f.write(struct.pack(">Q", 1_700_000_000_000_000 + i * 1000) + data)
        return path

    assert _loss_lines(tlog(tmp_path / "ideal.tlog", None)) == []
    assert _loss_lines(tlog(tmp_path / "gap.tlog", 700)) == ["lost 2 messages"]


def test_a_loss_counts_only_when_the_kernel_did_not_drop_it():
    line = "link 1 OK (7193 packets, 1649040 bytes, 0.00s delay, 6 lost, 0.1% loss, rate:1B/s)"
    with pytest.raises(AssertionError):
        _assert_no_loss_but_the_readers(line, _udp_receive_drops())
    before = _udp_receive_drops()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with rx, tx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        rx.bind(("127.0.0.1", 0))
        tx.bind(("127.0.0.1", 0))
        for _ in range(200):  # nobody reads: the kernel drops most of them
            tx.sendto(bytes(200), rx.getsockname())
    _assert_no_loss_but_the_readers(line, before)


@pytest.mark.heavy(seconds=44)
def test_mavproxy_follows_a_flight_and_flies_the_vehicle(tmp_path):
    gcs_port = free_udp_port()
    drops = _udp_receive_drops()
    mp = MavProxy(gcs_port, tmp_path)
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--rate-hz", "100"],
        [
            "--lockstep",
            "--rate-hz",
            "100",
            "--gps",  # outdoors: MAVProxy arms in Hold and takes off, which needs a GPS
            "--gcs-link",
            f"udpout:127.0.0.1:{gcs_port}",
            "--tlog",
            str(tmp_path / "vehicle.tlog"),
            # PX4 keeps its position after the stack has gone (MAVProxy flies on): the motion
            # capture goes to the estimator as a bridge beside the stack would forward it
            "--mocap",
            "internal",
            # ESC_INFO/ESC_STATUS (1 Hz on this Normal link) are unknown to MAVProxy's pymavlink
            # 2.4.50, which drops them and counts their sequence numbers as lost: a PX4 without
            # ESC telemetry here, so that "lost" means lost
            "--esc-telemetry",
            "off",
        ],
        "stack",
    )
    mp.beside = [off, veh]
    try:
        mp.expect("Detected vehicle 1:1", 30)
        table = vehicle_params(
            airframe_values(load_vehicle(default_urdf_path())), rate_hz=100, physics_hz=1000
        )
        mp.expect(f"Received {len(table)} parameters", 60)  # the download completes
        mp.expect("Mode OFFBOARD", 60)
        assert off.wait(300) == 0, "".join(off.err)[-2000:]
        mp.expect("Mode LAND", 30)
        veh.wait_event("disarmed", 60)
        mp.expect("DISARMED", 10)  # from the next 1 Hz heartbeat
        # the whole flight: no message lost on the ground station's link but by a full buffer
        # (judged at the end, with the events the vehicle's log counts)
        flight_line, flight_drops = mp.command("link", "% loss"), drops
        expected = airframe_values(load_vehicle(default_urdf_path()))["CA_ROTOR0_PX"]
        shown = mp.command("param show CA_ROTOR0_PX", "CA_ROTOR0_PX")
        assert float(shown.split()[-1]) == pytest.approx(expected, abs=1e-6)
        mark = len(mp.lines)
        mp.send("status")
        for name in STATUS_MESSAGES:
            mp.expect(f": {name} {{", 10, since=mark)
        # MAVProxy flies it: arm and disarm on the ground, take off, Hold, land
        mp.command("arm throttle", "ARMED")
        mp.command("disarm", "DISARMED")
        mp.command("arm throttle", "ARMED")
        mp.command("takeoff 3", "Mode TAKEOFF")
        mp.expect("Mode LOITER", 30, since=len(mp.lines) - 1)  # Hold at the take-off altitude
        mp.command("long NAV_LAND", "Mode LAND")
        mp.command("long DO_SET_MODE 1 4 3", "Mode LOITER")  # Hold interrupts the landing
        mark = len(mp.lines)
        mp.command("long NAV_LAND", "Mode LAND")
        # auto-disarm on the ground; from a low Hold the landing can end before MAVProxy prints
        # the mode (seen on a slower machine: "DISARMED", then "Mode LAND")
        mp.expect("DISARMED", 30, since=mark)
        end_line = mp.command("link", "% loss")
    finally:
        mp.close()
        off.kill()
        veh.kill()
    unknown = _events_sent(tmp_path / "vehicle.1.tlog")
    _assert_no_loss_but_the_readers(flight_line, flight_drops, unknown)
    _assert_no_loss_but_the_readers(end_line, drops, unknown)
    events = [e["event"] for e in veh.all_events()]
    assert events.count("armed") == 3 and events.count("disarmed") == 3
    # neither side's own log shows a gap in anyone's sequence numbers but PX4's events, which
    # mavlogdump's pymavlink cannot decode
    for log in (tmp_path / "vehicle.tlog", tmp_path / "stack" / "offboard.tlog"):
        lost = sum(int(line.split()[1]) for line in _loss_lines(log))
        assert lost <= _events_sent(log), (log.name, _loss_lines(log))


class _Client:
    """A raw pymavlink client (a ground station) listening for the vehicle."""

    def __init__(self, system: int = 255, component: int = 190, key: bytes | None = None):
        self.ep = MavEndpoint(
            "udp:127.0.0.1:0", system, component, peer_systems=(1,), signing_key=key
        ).open()
        self.pending: list = []

    def vehicle(self, *args: str, gps: bool = True) -> Proc:
        """A vehicle for this ground station; no companion forwards its motion capture, so
        the simulated one feeds PX4's estimator itself (``--mocap internal``).  ``gps``: an
        outdoor session, as PX4 SITL's (a ground station arms in Hold, which needs a global
        position); False: the lab, where PX4 v1.14 refuses to arm in Hold."""
        mocap = [] if "--mocap" in args else ["--mocap", "internal"]
        outdoors = ["--gps"] if gps else []
        veh = Proc(
            "vehicle", "--link", f"udpout:127.0.0.1:{self.ep.local_port}", *mocap, *outdoors, *args
        )
        self.wait("HEARTBEAT", 20)
        # as on PX4, arming waits for the estimator: SYS_STATUS says when its checks pass (a
        # vehicle meant to refuse never says so; then this gives up after a few seconds)
        prearm = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            st = self.wait("SYS_STATUS", 1.0)
            if st is not None and st.onboard_control_sensors_health & prearm:
                break
        return veh

    def wait(self, kind: str, timeout_s: float = 3.0, **match):
        """The first message of ``kind`` (matching ``match``) received since the last one
        taken; messages of other kinds are kept for later calls (an answer that came in the
        same datagram batch as an ACK must not be lost)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for i, m in enumerate(self.pending):
                if m.get_type() == kind and all(getattr(m, k) == v for k, v in match.items()):
                    del self.pending[: i + 1]
                    return m
            if time.monotonic() > deadline:
                return None
            self.pending = (self.pending + self.ep.poll(0.05))[-5000:]

    def drain(self) -> None:
        self.ep.poll(0.0)
        self.pending = []

    def command(self, command: int, *params: float, target=(1, 1)):
        self.drain()  # only what answers this command counts
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.ep.send(mavlink2.MAVLink_command_long_message(*target, command, 0, *p))
        return self.wait("COMMAND_ACK", 2.0, command=command)

    def armed(self) -> bool:
        self.drain()  # the next heartbeat, not one from before the last command
        hb = self.wait("HEARTBEAT", 3.0)
        assert hb is not None
        return bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM


def test_commands_are_obeyed_from_any_system_only_when_addressed_to_the_vehicle(tmp_path):
    gcs = _Client(255, 190)
    veh = gcs.vehicle()
    try:
        assert gcs.command(ARM, 1, target=(42, 99)) is None  # for someone else: ignored
        assert not gcs.armed()
        ack = gcs.command(ARM, 1, target=(1, 1))
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
        assert (ack.target_system, ack.target_component) == (255, 190)  # answered to the sender
        assert gcs.armed()
        assert gcs.command(ARM, 0, target=(0, 0)).result == mavlink2.MAV_RESULT_ACCEPTED
        assert gcs.command(mavlink2.MAV_CMD_USER_1).result == mavlink2.MAV_RESULT_UNSUPPORTED
        # PING and TIMESYNC are answered to the asker
        gcs.ep.send(mavlink2.MAVLink_ping_message(123, 7, 0, 0))
        pong = gcs.wait("PING", 2.0, seq=7)
        assert pong is not None and (pong.target_system, pong.target_component) == (255, 190)
        gcs.ep.send(mavlink2.MAVLink_timesync_message(0, 555))
        assert gcs.wait("TIMESYNC", 2.0, ts1=555) is not None
        # the mission protocol says "no mission"
        gcs.ep.send(mavlink2.MAVLink_mission_request_list_message(1, 1, 0))
        count = gcs.wait("MISSION_COUNT", 2.0)
        assert count is not None and count.count == 0 and count.target_system == 255
        gcs.ep.send(mavlink2.MAVLink_mission_count_message(1, 1, 3, 0))  # an upload: refused
        ack = gcs.wait("MISSION_ACK", 2.0)
        assert ack is not None and ack.type == mavlink2.MAV_MISSION_UNSUPPORTED
        # parameters: read one by name, set one, refuse a read-only one with the old value
        gcs.ep.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
        assert gcs.wait("PARAM_VALUE", 2.0).param_value == pytest.approx(0.5)
        gcs.ep.send(mavlink2.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.9, 9))
        assert gcs.wait("PARAM_VALUE", 2.0).param_value == pytest.approx(0.9)
        gcs.ep.send(mavlink2.MAVLink_param_set_message(1, 1, b"CA_ROTOR0_PX", 9.0, 9))
        assert gcs.wait("PARAM_VALUE", 2.0).param_value == pytest.approx(0.358)
        # one message on request; a stream's rate changed
        ack = gcs.command(
            mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        )
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED and gcs.wait("AUTOPILOT_VERSION", 2.0)
        ack = gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20_000)  # ATTITUDE 50 Hz
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
        time.sleep(0.3)
        gcs.drain()
        t0, n = time.monotonic(), 0
        while time.monotonic() - t0 < 2.0:
            n += sum(m.get_type() == "ATTITUDE" for m in gcs.ep.poll(0.05))
        assert 80 <= n <= 110, n  # 50 Hz for 2 s (the default is 15 Hz)
    finally:
        veh.popen.terminate()
        exit_event = veh.wait_event("exit", 10)
        veh.kill()
        gcs.ep.close()
    assert exit_event["stats"]["commands_not_for_us"] == 1
    assert exit_event["stats"]["handler_errors"] == 0


def test_only_allowed_systems_command(tmp_path):
    gcs = _Client(255, 190)
    veh = gcs.vehicle("--allow-systems", "1,254")
    try:
        ack = gcs.command(ARM, 1)
        assert ack.result == mavlink2.MAV_RESULT_DENIED and not gcs.armed()
        ack = gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED  # asking is allowed, commanding is not
    finally:
        veh.popen.terminate()
        exit_event = veh.wait_event("exit", 10)
        veh.kill()
        gcs.ep.close()
    assert exit_event["stats"]["commands_refused"] == 1 and not exit_event["armed"]


def test_with_signing_unsigned_commands_are_ignored_and_counted(tmp_path):
    key_file = tmp_path / "hr01.key"
    key_file.write_text("a passphrase only the lab knows\n")
    from mavlink_bridge.link import load_signing_key

    key = load_signing_key(key_file)
    signed = _Client(255, 190, key=key)
    veh = signed.vehicle("--signing-key", str(key_file))
    stranger = MavEndpoint(f"udpout:127.0.0.1:{veh_port(veh)}", 255, 191).open()
    try:
        for _ in range(5):  # unsigned ARM from a ground station without the key
            stranger.send(mavlink2.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        time.sleep(0.5)
        assert not signed.armed()
        assert signed.command(ARM, 1).result == mavlink2.MAV_RESULT_ACCEPTED and signed.armed()
        assert signed.command(ARM, 0).result == mavlink2.MAV_RESULT_ACCEPTED
    finally:
        stranger.close()
        veh.popen.terminate()
        exit_event = veh.wait_event("exit", 10)
        veh.kill()
        signed.ep.close()
    assert exit_event["link"]["bad_signature"] >= 5


def veh_port(veh: Proc) -> int:
    return int(veh.wait_event("started", 20)["local_port"])


def test_a_signed_flight_flies(tmp_path):
    key_file = tmp_path / "k"
    key_file.write_text("hr01 lab key\n")
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--duration-s", "8", "--signing-key", str(key_file)],
        ["--lockstep", "--exit-when-landed", "--signing-key", str(key_file)],
        "signed",
    )
    try:
        assert off.wait(120) == 0, "".join(off.err)[-2000:]
        veh.wait(60)
    finally:
        off.kill()
        veh.kill()
    result = off.stdout_json()
    assert result["cycles"] == 800 and result["link"]["bad_signature"] == 0
    assert veh.wait_event("exit", 1)["link"]["bad_signature"] == 0


@pytest.mark.realtime
def test_offboard_loss_holds_and_the_stack_says_why(tmp_path):
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--rate-hz", "100"],
        # outdoors: Hold needs a global position (indoors PX4 lands instead: tests/unit)
        ["--rate-hz", "100", "--loss-action", "hold", "--gps"],
        "hold",
    )
    try:
        veh.wait_event("offboard", 30)
        time.sleep(8.0)  # airborne at 2 m
        off.popen.send_signal(19)  # SIGSTOP: the stack stalls, setpoints stop
        failsafe = veh.wait_event("failsafe", 5)
        time.sleep(1.0)
        off.popen.send_signal(18)  # SIGCONT: it wakes to a vehicle in Hold
        rc = off.wait(30)
    finally:
        off.kill()
        veh.popen.terminate()
        exit_event = veh.wait_event("exit", 10)
        veh.kill()
    assert failsafe["action"] == "AUTO.LOITER" and "no actuator command" in failsafe["reason"]
    assert rc == 6, "".join(off.err)
    assert "left OFFBOARD (now AUTO.LOITER)" in "".join(off.err)
    assert exit_event["armed"] and exit_event["mode"] == "AUTO.LOITER"
    assert exit_event["z_m"] > 1.5  # it held its height instead of landing


MAVSDK_SESSION = Path(__file__).with_name("mavsdk_session.py")


@pytest.mark.heavy(seconds=67)
def test_mavsdk_connects_reads_telemetry_and_flies(tmp_path):
    """MAVSDK-Python's gRPC server listens on all interfaces, so the whole session (vehicle,
    mavsdk_server, client) runs in a network namespace of its own: nothing is reachable from
    outside the machine, and the namespace's loopback is the only network it has."""
    cmd = ["unshare", "-n", sys.executable, str(MAVSDK_SESSION), str(tmp_path)]
    if not _is_root():
        cmd.insert(1, "-r")  # a user namespace maps us to root inside, for the network one
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in ("attitude", "position", "home", "flight_mode", "armed", "landed_state", "health"):
        assert result["first_s"][name] < 5.0, (name, result["first_s"])
    assert result["flight_mode"] == "HOLD" and result["health_all_ok"]
    assert result["home_lat"] == pytest.approx(47.397742, abs=1e-6)
    for step in ("arm", "takeoff", "hold", "land", "disarm"):
        assert result["actions"][step] == "ok", result["actions"]
    assert result["max_rel_alt_m"] > 2.0 and result["landed"] == "ON_GROUND"
    table = vehicle_params(
        airframe_values(load_vehicle(default_urdf_path())), rate_hz=100, physics_hz=1000
    )
    assert result["params"] == len(table)  # every parameter, floats and ints
    assert result["version"]["flight_sw_minor"] >= 0 and result["version_type"] == "DEV"
    # the Offboard plugin: a position setpoint flown, stop -> Hold; an attitude setpoint too
    off = result["offboard"]
    assert off["start_position"] == "ok" and off["mode_after_start"] == "OFFBOARD"
    assert off["position_error_m"] < 0.1 and off["mode_after_stop"] == "HOLD"
    assert off["start_attitude"] == "ok" and abs(off["yaw_change_deg"] - 30.0) < 5.0
    assert off["mode_after_attitude_stop"] == "HOLD"
    # from the ground: set_attitude at thrust 0.42 (hover 0.37) lifts HR01, set_position_ned
    # holds it at 2.5 m (PX4's position controller); then it lands and disarms
    lift = result["lift"]
    assert lift["landed_first"] and lift["start"] == "ok", lift
    assert lift["lifted_m"] > 0.3 and lift["hold_error_m"] < 0.3, lift
    assert lift["disarmed_after_landing"], lift


def _is_root() -> bool:
    import os

    return os.geteuid() == 0


def _odometry_times_across_a_stall(gcs: _Client, veh: Proc, stall_s: float) -> list[int]:
    """ODOMETRY's timestamps at 100 Hz for half a second, the vehicle stopped (SIGSTOP) for
    ``stall_s``, then half a second more."""
    ack = gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 331, 10_000)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
    times: list[int] = []

    def collect(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = gcs.wait("ODOMETRY", 0.2)
            if m is not None:
                times.append(m.time_usec)

    gcs.drain()
    collect(0.5)
    veh.popen.send_signal(19)  # SIGSTOP: the host does not run the vehicle
    time.sleep(stall_s)
    veh.popen.send_signal(18)  # SIGCONT
    collect(0.5)
    return times


def test_a_lockstep_vehicle_slows_its_clock_for_a_slow_host_and_never_jumps_it(tmp_path):
    """Before OFFBOARD a lockstep vehicle runs on the wall clock, but, as PX4 SITL's clock
    follows its simulator, a host that does not run it on time slows its time: ODOMETRY keeps
    its period whatever the load, so the stack's rate check measures the configuration and not
    the host (a campaign's lockstep flight was once refused at 100 Hz on a busy machine).  A
    real-time vehicle keeps the wall clock's pace instead: the same stall is a jump."""
    period_us = 10_000
    stall_s = 0.3  # under MAX_CATCH_UP_S: a real-time vehicle catches it up in one tick
    for lockstep in (True, False):
        gcs = _Client(255, 190)
        veh = gcs.vehicle("--rate-hz", "100", *(("--lockstep",) if lockstep else ()))
        try:
            times = _odometry_times_across_a_stall(gcs, veh, stall_s)
        finally:
            veh.kill()
            gcs.ep.close()
        steps = [b - a for a, b in zip(times, times[1:])]
        assert len(steps) > 40, times
        if lockstep:
            assert set(steps) == {period_us}, sorted(set(steps))
        else:
            assert max(steps) >= 0.8 * stall_s * 1e6, max(steps)


def test_indoors_px4_refuses_to_arm_in_hold_and_arms_in_offboard_after_its_stream(tmp_path):
    """The probe put to PX4 v1.14 SITL with vision only and no GPS (issue 35), put to the
    simulated vehicle: no GLOBAL_POSITION_INT; arming in Hold TEMPORARILY_REJECTED, in PX4's
    words; with SET_ATTITUDE_TARGET streaming at 20 Hz, OFFBOARD accepted, then arming there
    accepted (v1.14's mode_requirements.cpp: Hold needs a global position, OFFBOARD only the
    attitude, the rates and the offboard signal).  No RC either (COM_RC_IN_MODE 3: SITL's)."""
    params = tmp_path / "rc3.params"
    subprocess.run(
        [sys.executable, "-m", "flightstack", "px4-params", "--out", str(params)], check=True
    )
    text = params.read_text()
    params.write_text(re.sub(r"(\tCOM_RC_IN_MODE\t)4(\t)", r"\g<1>3\g<2>", text))
    assert "\tCOM_RC_IN_MODE\t3\t" in params.read_text()
    gcs = _Client(255, 190)
    veh = gcs.vehicle("--params", str(params), gps=False)
    try:
        assert gcs.wait("LOCAL_POSITION_NED", 3.0) is not None
        gcs.drain()
        assert gcs.wait("GLOBAL_POSITION_INT", 1.5) is None  # no global position indoors
        gcs.drain()
        ack = gcs.command(ARM, 1)
        assert ack is not None and ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        assert not gcs.armed()
        # the reason as v1.14 gives it: no STATUSTEXT, the events of its last check report,
        # which a client that came late asks for by sequence number (here: forced, as
        # MAV_CMD_RUN_PREARM_CHECKS does, then one asked for again with REQUEST_EVENT)
        gcs.drain()
        assert gcs.command(mavlink2.MAV_CMD_RUN_PREARM_CHECKS).result == 0
        gpos = px4_events.event_id("check_modes_global_pos")
        event = gcs.wait("EVENT", 2.0, id=gpos)
        assert event is not None, gcs.pending
        d = px4_events.decode(event)
        assert d.text == "No valid global position estimate" and d.modes >> 4 & 1  # Hold's
        assert not any(
            m.get_type() == "STATUSTEXT" and "global position" in str(m.text) for m in gcs.pending
        )
        gcs.drain()
        gcs.ep.send(dialect.MAVLink_request_event_message(1, 1, event.sequence, event.sequence))
        again = gcs.wait("EVENT", 2.0, sequence=event.sequence)
        assert again is not None and again.id == gpos
        assert gcs.wait("CURRENT_EVENT_SEQUENCE", 4.0) is not None  # every 3 s
        stop = time.monotonic() + 1.0
        while time.monotonic() < stop:  # the setpoint stream OFFBOARD needs, 20 Hz
            gcs.ep.send(
                codec.encode_attitude_target(np.array([1.0, 0, 0, 0]), np.zeros(3), 0)
            )
            gcs.pending = (gcs.pending + gcs.ep.poll(0.05))[-5000:]
        ack = gcs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0)
        assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
        gcs.ep.send(codec.encode_attitude_target(np.array([1.0, 0, 0, 0]), np.zeros(3), 0))
        ack = gcs.command(ARM, 1)
        assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
        assert gcs.armed()
    finally:
        veh.kill()
        gcs.ep.close()
