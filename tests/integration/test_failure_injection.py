"""MAV_CMD_INJECT_FAILURE and ESC telemetry on the simulated PX4, from a ground station over a
real socket: refused while SYS_FAILURE_EN is 0 (as PX4's MAVLink receiver refuses it), then a
motor stopped in the air, seen in ESC_STATUS and ESC_INFO as v1.14's injector shows it, made
to lie (FAILURE_TYPE_WRONG), and working again (FAILURE_TYPE_OK)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as m2

from mavlink_bridge.px4 import esc
from mavlink_bridge.px4.params import INT32, decode_value, encode_value
from tests.integration.test_ground_stations import MAVSDK_SESSION, _Client, _is_root

INJECT = m2.MAV_CMD_INJECT_FAILURE
MOTOR = m2.FAILURE_UNIT_SYSTEM_MOTOR


def _enable_injection(gcs: _Client) -> None:
    """SYS_FAILURE_EN = 1, an INT32 parameter sent bytewise as PX4 expects."""
    gcs.ep.send(
        m2.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", encode_value(1, INT32), INT32)
    )
    answer = gcs.wait("PARAM_VALUE", 2.0)
    assert answer is not None and decode_value(answer.param_value, INT32) == 1


def _esc(gcs: _Client, timeout_s: float = 2.0) -> tuple[list[int], int]:
    """The next complete ESC_STATUS batch (rpm of all six) and ESC_INFO's online bits."""
    gcs.drain()
    rpm: dict[int, list[int]] = {}
    info: dict[int, int] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and (len(rpm) < 2 or len(info) < 2):
        for m in gcs.ep.poll(0.05):
            if m.get_type() == "ESC_STATUS":
                rpm[m.index] = list(m.rpm)
            elif m.get_type() == "ESC_INFO":
                assert m.count == 6 and m.connection_type == esc.dialect.ESC_CONNECTION_TYPE_DSHOT
                info[m.index] = m.info
    assert set(rpm) == {0, 4} and set(info) == {0, 4}, (rpm, info)
    return rpm[0] + rpm[4][:2], info[0] | (info[4] << 4)


def test_a_motor_stopped_in_the_air_shows_in_esc_telemetry_and_comes_back(tmp_path):
    gcs = _Client()
    veh = gcs.vehicle("--rate-hz", "100")
    try:
        # ESC_STATUS and ESC_INFO at 20 Hz on this (Normal) link, where the default is 1 Hz
        for msg_id in (290, 291):
            ack = gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 50_000)
            assert ack is not None and ack.result == m2.MAV_RESULT_ACCEPTED
        rpm, online = _esc(gcs)
        assert rpm == [0] * 6 and online == 0b111111  # on the ground, disarmed
        # refused with PX4's default SYS_FAILURE_EN 0
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_OFF, 2).result == m2.MAV_RESULT_DENIED
        assert gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m2.MAV_RESULT_ACCEPTED
        ack = gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"),
                          float("nan"), float("nan"))  # fmt: skip
        assert ack.result == m2.MAV_RESULT_ACCEPTED
        time.sleep(4.0)  # climbing to MIS_TAKEOFF_ALT
        hover, online = _esc(gcs)
        assert all(r > 1000 for r in hover) and online == 0b111111, hover
        _enable_injection(gcs)
        # bad requests are named, not obeyed
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_OFF, 7).result == (
            m2.MAV_RESULT_UNSUPPORTED
        )
        assert gcs.command(INJECT, m2.FAILURE_UNIT_SENSOR_GYRO, m2.FAILURE_TYPE_OFF, 1).result == (
            m2.MAV_RESULT_UNSUPPORTED
        )
        # motor 3's telemetry lies first, in a steady hover: rpm x 10 (v1.14's
        # manipulateEscStatus), the motor itself unchanged
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_WRONG, 3).result == (
            m2.MAV_RESULT_ACCEPTED
        )
        lying, _ = _esc(gcs)
        assert lying[2] > 5 * max(lying[0], lying[3]), lying
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_OK, 3).result == m2.MAV_RESULT_ACCEPTED
        true_again, _ = _esc(gcs)
        assert true_again[2] < 2 * max(true_again[0], true_again[3]), true_again
        # motor 2 off: its ESC goes silent (zeros, offline); what the others do next is PX4's
        # allocator's affair (HR01 tumbles without CA_FAILURE_MODE), so only motor 2 is judged
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_OFF, 2).result == m2.MAV_RESULT_ACCEPTED
        rpm, online = _esc(gcs)
        assert rpm[1] == 0 and online == 0b111101, (rpm, online)
        # every motor well again (instance 0): every ESC reports again
        assert gcs.command(INJECT, MOTOR, m2.FAILURE_TYPE_OK, 0).result == m2.MAV_RESULT_ACCEPTED
        _, online = _esc(gcs)
        assert online == 0b111111
    finally:
        veh.popen.terminate()
        exit_event = veh.wait_event("exit", 10)
        veh.kill()
        gcs.ep.close()
    whats = [f["what"] for f in exit_event["stats"]["rotor_failures"]]
    assert whats == [
        "CMD_INJECT_FAILURE, motor 3 esc telemetry wrong",
        "CMD_INJECT_FAILURE, motor 3 ok",
        "CMD_INJECT_FAILURE, motor 2 off",
        "CMD_INJECT_FAILURE, motor 1, 2, 3, 4, 5, 6 ok",
    ]


def test_without_esc_telemetry_nothing_streams(tmp_path):
    gcs = _Client()
    veh = gcs.vehicle("--esc-telemetry", "off")
    try:
        gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, 291, 50_000)
        gcs.drain()
        got: list[str] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            got += [m.get_type() for m in gcs.ep.poll(0.05)]
        assert "HEARTBEAT" in got and "ESC_STATUS" not in got and "ESC_INFO" not in got
    finally:
        veh.popen.terminate()
        veh.wait_event("exit", 10)
        veh.kill()
        gcs.ep.close()


@pytest.mark.parametrize("kind", [m2.FAILURE_TYPE_STUCK])
def test_a_stuck_motor_keeps_reporting_its_speed(tmp_path, kind):
    """A stuck rotor (SPEC §16; v1.14 answers UNSUPPORTED for a motor) holds its speed: its
    ESC keeps reporting it while the others change."""
    gcs = _Client()
    veh = gcs.vehicle("--rate-hz", "100")
    try:
        gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, 291, 50_000)
        gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, 290, 50_000)
        _enable_injection(gcs)
        assert gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m2.MAV_RESULT_ACCEPTED
        gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                    float("nan"))  # fmt: skip
        time.sleep(1.0)  # climbing: the rotors above hover
        assert gcs.command(INJECT, MOTOR, kind, 4).result == m2.MAV_RESULT_ACCEPTED
        first, _ = _esc(gcs)
        samples = [_esc(gcs)[0] for _ in range(5)]
        assert all(s[3] == first[3] for s in samples) and first[3] > 0
        assert any(s[0] != first[0] for s in samples)  # the others are still being steered
    finally:
        veh.popen.terminate()
        veh.wait_event("exit", 10)
        veh.kill()
        gcs.ep.close()


def test_mavsdk_s_failure_plugin_stops_a_motor_only_when_allowed(tmp_path):
    """MAVSDK-Python's Failure plugin against the vehicle (in a network namespace of its own,
    as test_ground_stations' MAVSDK session: its gRPC server listens on all interfaces)."""
    cmd = ["unshare", "-n", sys.executable, str(MAVSDK_SESSION), str(tmp_path), "failure"]
    if not _is_root():
        cmd.insert(1, "-r")
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["after_disable"] == "DENIED", out  # the vehicle's answer, through MAVSDK
    assert out["off"] == out["well_again"] == out["stuck"] == out["cleared"] == "ok", out
    assert out["no_such_motor"] == "UNSUPPORTED" and out["garbage"] == "UNSUPPORTED", out
    events = [json.loads(line) for line in (tmp_path / "mavsdk_vehicle.log").read_text().splitlines()
              if line.startswith("{")]  # fmt: skip
    whats = [e["what"] for e in events if e.get("event") == "rotor_failure"]
    assert whats[:2] == [
        "CMD_INJECT_FAILURE, motor 2 off",
        "CMD_INJECT_FAILURE, motor 1, 2, 3, 4, 5, 6 ok",
    ]
    assert "CMD_INJECT_FAILURE, motor 3 stuck" in whats


def _failure_flight(tmp_path, setpoint: str, failure: list[str]):
    from flightstack.runtime.two_process import mavlink_flight

    res, events, _ = mavlink_flight(
        tmp_path, setpoint=setpoint, duration_s=16.0, stack_args=["--rotor-loss", "detect"],
        vehicle_args=[f for x in failure for f in ("--rotor-failure", x)],
    )  # fmt: skip
    start = next(e["t_s"] for e in events if e.get("event") == "offboard")
    return res["rotor_loss"], start


def test_the_stack_finds_a_rotor_stopped_in_flight_by_residual_and_by_esc(tmp_path):
    """Lockstep NT03 on the motors path, rotor 3 stopped at vehicle time 14 s: the residual
    names it within 0.12 s, the ESC telemetry (10 Hz, PX4's Onboard default) within 0.3 s."""
    found, start = _failure_flight(tmp_path, "motors", ["3@14"])
    failed = 14.0 - start  # flight time
    assert found["residual"]["rotor"] == 3 and 0 < found["residual"]["t_s"] - failed <= 0.12, found
    assert found["esc"]["rotor"] == 3 and 0 < found["esc"]["t_s"] - failed <= 0.3, found


@pytest.mark.parametrize("setpoint", ["motors", "attitude"])
def test_the_stack_raises_nothing_on_a_fault_free_flight(tmp_path, setpoint):
    found, _ = _failure_flight(tmp_path, setpoint, [])
    assert found["esc"] is None, found
    assert (
        found["residual"] is None if setpoint == "motors" else found["residual"].startswith("n/a")
    )


def test_the_stack_flies_on_after_a_rotor_stops_and_lands(tmp_path):
    """``offboard --rotor-loss fly-on``: rotor 3 stopped mid-flight (lockstep NT03, per motor),
    the stack finds it, flies the cascade on the other five within 0.3 m of its braking-and-
    holding reference (measured 0.13 m), lands at <= 1 m/s (measured 0.50 m/s) and PX4's land
    detector disarms it."""
    from flightstack.runtime.two_process import mavlink_flight

    res, events, _ = mavlink_flight(
        tmp_path, duration_s=16.0, vehicle_args=["--rotor-failure", "3@14"],
        stack_args=["--rotor-loss", "fly-on"],
    )  # fmt: skip
    fly_on = res["rotor_loss"]["fly_on"]
    assert fly_on["rotor"] == 3 and fly_on["hold_error_max_m"] < 0.3, fly_on
    assert fly_on["landed_s"] > 16.0  # it flew on past the task's end, to the ground
    touch = next(e for e in events if e.get("event") == "touchdown")
    assert touch["speed_m_s"] <= 1.0, touch
    assert any(e.get("event") == "disarmed" and e.get("reason") == "landed" for e in events)


def test_on_px4_s_path_px4_removes_the_motor_and_the_stack_flies_on_and_lands(tmp_path):
    """``offboard --setpoint attitude --rotor-loss fly-on``: rotor 1 stops (lockstep NT03,
    through PX4's attitude interface). The vehicle's PX4 finds it by its ESC's current
    (FailureDetector::updateMotorStatus, FD_ACT_MOT_TOUT 100 ms) and removes it from its
    allocation (CA_FAILURE_MODE 1, written by px4-params); the stack names it from ESC_STATUS,
    which it asked for at 50 Hz, and sends the cascade's attitude and thrust: held within 0.3 m
    (in process: 0.07 m), landed at <= 1 m/s, disarmed by PX4's land detector."""
    from flightstack.runtime.two_process import mavlink_flight

    res, events, _ = mavlink_flight(
        tmp_path, duration_s=16.0, setpoint="attitude", vehicle_args=["--rotor-failure", "1@14"],
        stack_args=["--rotor-loss", "fly-on"],
    )  # fmt: skip
    removed = [e for e in events if e.get("event") == "allocation"]
    assert len(removed) == 1 and removed[0]["removed"] == [1], removed
    assert 14.1 <= removed[0]["t_s"] <= 14.2, removed  # 100 ms under current, at 100 Hz
    found = res["rotor_loss"]
    assert found["esc"]["rotor"] == 1 and found["residual"].startswith("n/a"), found
    assert found["esc"]["share"] > 0.75, found  # it turned at under a quarter of the others
    fly_on = found["fly_on"]
    assert fly_on["rotor"] == 1 and fly_on["hold_error_max_m"] < 0.3, fly_on
    touch = [e for e in events if e.get("event") == "touchdown"][-1]
    assert touch["speed_m_s"] <= 1.0, touch
    assert any(e.get("event") == "disarmed" and e.get("reason") == "landed" for e in events)
