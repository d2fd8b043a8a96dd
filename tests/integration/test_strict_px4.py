"""The simulated PX4 is as strict as the real one for the lab flight (SPEC §15): stock PX4 v1.14
values are refused for the reasons a Pixhawk gives, the generated parameter file flies, and
``flightstack preflight`` names each value that would stop the flight.  Real processes, UDP on
127.0.0.1."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.state import State
from mavlink_bridge import codec
from mavlink_bridge.link import free_udp_port
from tests.integration.procs import Proc, fly, fly_to_end

ROOT = Path(__file__).resolve().parents[2]


def _flightstack(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", *args], capture_output=True, text=True,
        timeout=timeout_s, cwd=ROOT,
    )  # fmt: skip


@pytest.fixture(scope="module")
def params_file(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("params") / "hr01.params"
    p = _flightstack("px4-params", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out


def _changed(src: Path, dst: Path, **values: float) -> Path:
    """``src`` (QGroundControl format) with some values changed."""
    lines = []
    for line in src.read_text().splitlines():
        parts = line.split("\t")
        if len(parts) == 5 and parts[2] in values:
            parts[3] = str(values[parts[2]])
        lines.append("\t".join(parts))
    dst.write_text("\n".join(lines) + "\n")
    return dst


def _preflight(
    vehicle_args: list[str], rate_hz: float = 100.0, gcs: bool = False
) -> tuple[int, dict]:
    """``flightstack preflight`` against a real-time vehicle; on its ground-station link if
    ``gcs`` (the companion's may be silent)."""
    main, ground = free_udp_port(), free_udp_port()
    veh = Proc(
        "vehicle", "--link", f"udpout:127.0.0.1:{main}", "--gcs-link", f"udpout:127.0.0.1:{ground}",
        "--mocap", "internal", *vehicle_args,
    )  # fmt: skip
    try:
        veh.wait_event("started", 30)
        port = ground if gcs else main
        p = _flightstack("preflight", "--link", f"udp:127.0.0.1:{port}", "--rate-hz", str(rate_hz),
                         "--json")  # fmt: skip
    finally:
        veh.kill()
    return p.returncode, json.loads(p.stdout) if p.stdout.strip() else {"stderr": p.stderr}


def _failed(report: dict) -> dict[str, dict]:
    return {c["name"]: c for c in report["checks"] if c["ok"] is False}


def test_preflight_accepts_the_generated_file_and_lists_every_fix_for_stock_values(params_file):
    rc, report = _preflight(["--params", str(params_file)])
    assert rc == 0 and report["accepted"], report
    assert report["params_read"] > 100
    # PX4 v1.14's stock values: the companion's port is silent (MAV_1_CONFIG 0) ...
    rc, report = _preflight(["--params", "px4-defaults"])
    assert rc == 1 and list(_failed(report)) == ["link"], report
    assert "MAV_1_CONFIG = 102" in report["checks"][0]["fix"]
    # ... and read through the ground station's link, every value that stops the flight
    rc, report = _preflight(["--params", "px4-defaults", "--rate-hz", "250"], rate_hz=250, gcs=True)
    failed = _failed(report)
    assert rc == 1, report
    for name, param in (
        ("manual control", "COM_RC_IN_MODE = 4"),
        ("RC loss in OFFBOARD", "COM_RCL_EXCEPT = 4"),
        ("offboard loss action", "COM_OBL_RC_ACT = 4"),
        ("companion port", "MAV_1_CONFIG = 102"),
        ("estimator rate", "IMU_INTEG_RATE = 250"),
        ("ODOMETRY rate", "IMU_INTEG_RATE"),
        ("motor outputs", "PWM_MAIN_FUNC1 = 101"),
        ("external vision", "EKF2_EV_CTRL = 11"),
    ):
        assert name in failed and param in failed[name]["fix"], (name, failed.get(name))
    # v1.14 fuses vision by default (EKF2_EV_CTRL 15): a local position; arming in Hold is
    # refused for the global position alone, which the stack's OFFBOARD does not need; no RC
    # is no reason (v1.14 fails only the modes that need sticks)
    checks = {c["name"]: c for c in report["checks"]}
    assert "local position" not in failed and "arming" not in failed, failed
    assert "refused in Hold" in checks["arming"]["text"], checks["arming"]


@pytest.mark.parametrize(
    ("param", "value", "line", "vehicle", "rate_hz"),
    [
        ("COM_RC_IN_MODE", 3, "manual control", [], 100),
        ("COM_RCL_EXCEPT", 0, "RC loss in OFFBOARD", [], 100),
        ("NAV_DLL_ACT", 2, "ground-station link", [], 100),
        ("COM_OBL_RC_ACT", 3, "offboard loss action", [], 100),
        ("MAV_1_MODE", 0, "companion streams", [], 100),
        ("IMU_INTEG_RATE", 200, "estimator rate", ["--rate-hz", "250"], 250),
        ("EKF2_PREDICT_US", 10_000, "estimator rate", ["--rate-hz", "250"], 250),
        ("MAV_1_RATE", 0, "link budget", ["--rate-hz", "250", "--baud", "921600"], 250),
        ("PWM_MAIN_FUNC3", 0, "motor outputs", [], 100),
        ("SER_TEL2_BAUD", 57600, "link", ["--baud", "921600"], 100),
        ("MAV_1_CONFIG", 0, "link", [], 100),
        ("EKF2_EV_CTRL", 0, "local position", [], 100),
        ("EKF2_HGT_REF", 1, "external vision", [], 100),
    ],
)
def test_one_wrong_value_fails_the_line_that_names_it(
    params_file, tmp_path, param, value, line, vehicle, rate_hz
):
    bad = _changed(params_file, tmp_path / "bad.params", **{param: value})
    rc, report = _preflight(["--params", str(bad), *vehicle], rate_hz=rate_hz)
    failed = _failed(report)
    assert rc == 1 and line in failed, report
    assert param in failed[line]["fix"] or param in failed[line]["text"], failed[line]


def _stack_against(
    vehicle_args: list[str], tmp_path: Path, rate_hz: int = 100, lockstep=True, task="takeoff",
    heartbeat_s: float = 30.0,
):
    """The stack's exit code and stderr against a vehicle; a refused flight never lands, so the
    vehicle is stopped once the stack has exited.  ``heartbeat_s``: the stack's wait for the
    vehicle's first HEARTBEAT, long enough for a busy machine to start the vehicle (a wait that
    is meant to end without one may be shorter: it ends the same way, sooner)."""
    lock = ["--lockstep"] if lockstep else []
    off, veh = fly(
        tmp_path,
        ["--task", task, "--duration-s", "2", "--rate-hz", str(rate_hz),
         "--heartbeat-timeout-s", str(heartbeat_s),
         "--odometry-timeout-s", "5", "--spin-wait-ms", "2", "--prestream-s", "0.3"],
        [*lock, "--rate-hz", str(rate_hz), "--exit-when-landed", "--max-sim-s", "60", *vehicle_args],
        "stack",
    )  # fmt: skip
    try:
        rc = off.wait(120)
        if rc == 0:
            veh.wait(60)  # a flight that flew lands and the vehicle exits on its own
    finally:
        off.kill()
        veh.kill()
    return rc, "".join(off.err)


def test_the_stack_refuses_a_task_that_starts_away_from_the_vehicle(params_file, tmp_path):
    # `hover` is at (0, 0, 1): 2.24 m from the vehicle standing at NT03's start, (2, 0, 0)
    rc, err = _stack_against(["--params", str(params_file)], tmp_path, task="hover")
    assert rc == 9, err
    assert "starts at (0.00, 0.00, 1.00) m, 2.24 m from the vehicle" in err
    assert "vehicle --start-m" in err


@pytest.mark.heavy(seconds=25)
def test_the_stack_refuses_with_px4_s_reasons_and_the_fix(params_file, tmp_path):
    # no RC and COM_RC_IN_MODE 3: PX4 v1.14 arms in OFFBOARD all the same (its SITL did), and
    # the stack flies; a ground station's link required (NAV_DLL_ACT 2) and none: refused with
    # PX4's words and the parameter that lifts it
    bad = _changed(params_file, tmp_path / "rc.params", COM_RC_IN_MODE=3)
    rc, err = _stack_against(["--params", str(bad)], tmp_path / "a")
    assert rc == 0, err
    bad = _changed(params_file, tmp_path / "dll.params", NAV_DLL_ACT=2)
    rc, err = _stack_against(["--params", str(bad)], tmp_path / "a2")
    assert rc == 5, err
    assert "No connection to the ground control station" in err and "NAV_DLL_ACT to 0" in err
    # as PX4 answers it (Commander: an arm it denies is TEMPORARILY_REJECTED), asked again
    assert re.search(r"refused arm \(MAV_RESULT_TEMPORARILY_REJECTED, \d+ times in", err), err
    # a 250 Hz stack on EKF2's default 10 ms at IMU_INTEG_RATE 250: EKF2 updates every 2 IMU
    # samples (v1.14's rounding), 125 Hz; refused before arming, naming both parameters.  In
    # lockstep the vehicle's clock keeps its period on a busy host: the rate is exact
    bad = _changed(params_file, tmp_path / "imu.params", EKF2_PREDICT_US=10_000)
    rc, err = _stack_against(["--params", str(bad)], tmp_path / "b", rate_hz=250)
    assert rc == 7, err
    got = re.search(r"ODOMETRY arrives at (\d+\.\d) Hz", err)
    assert got and "IMU_INTEG_RATE" in err and "EKF2_PREDICT_US" in err, err
    assert float(got[1]) == pytest.approx(125.0, abs=0.5), err
    # stock PX4: nothing on TELEM 2, however long the stack waits
    rc, err = _stack_against(["--params", "px4-defaults"], tmp_path / "c", heartbeat_s=5.0)
    assert rc == 4 and "no HEARTBEAT" in err, err
    # no motion capture at all: PX4 has no local position, and the stack says what gives one
    rc, err = _stack_against(["--mocap", "none"], tmp_path / "d")
    assert rc == 8 and "PX4 has no local position" in err and "--mocap" in err, err
    # motion capture forwarded, but EKF2 told not to fuse it
    bad = _changed(params_file, tmp_path / "ev.params", EKF2_EV_CTRL=0)
    rc, err = _stack_against(["--params", str(bad)], tmp_path / "e")
    assert rc == 8 and "EKF2_EV_CTRL must include bits 0 and 1" in err, err


def _slow_vehicle(
    port: int, odometry_hz: float, stop: threading.Event, skipped: frozenset[int] = frozenset()
) -> None:
    """A vehicle of a few lines: HEARTBEAT at 1 Hz, every command accepted, ODOMETRY at
    ``odometry_hz`` (its own timestamps, exact), to the stack on ``port``; the samples numbered
    in ``skipped`` are not sent, as by a vehicle a host woke late."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.01)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        t_usec, next_hb, next_odo, n = 0, 0.0, 0.0, 0
        at_rest = State.at_rest(np.array([0.0, 0.0, 0.0]))
        while not stop.is_set():
            now = time.monotonic()
            out = []
            if now >= next_hb:
                out.append(mavlink2.MAVLink_heartbeat_message(13, 12, 0, 0, 3, 3))
                next_hb = now + 1.0
            if now >= next_odo:
                if n not in skipped:
                    out.append(codec.encode_odometry(at_rest, t_usec))
                t_usec, n = t_usec + int(1e6 / odometry_hz), n + 1
                next_odo = now + 1.0 / odometry_hz
            for msg in out:
                s.sendto(msg.pack(mav), ("127.0.0.1", port))
                mav.seq = (mav.seq + 1) % 256  # pack() leaves the sequence to send()
            try:
                data = s.recv(4096)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG":
                    ack = mavlink2.MAVLink_command_ack_message(m.command, 0, 0, 0, 0, 0)
                    s.sendto(ack.pack(mav), ("127.0.0.1", port))
                    mav.seq = (mav.seq + 1) % 256


def _against_fake(tmp_path, odometry_hz: float, skipped=frozenset()) -> tuple[int, str]:
    """The stack (``--prestream-s 0.1``, a task that starts 2 m away) against
    :func:`_slow_vehicle`: its exit code and stderr."""
    off = Proc("offboard", "--link", "udp:127.0.0.1:0", "--log", str(tmp_path / "log"),
               "--mocap", "none", "--task", "takeoff", "--prestream-s", "0.1")  # fmt: skip
    stop = threading.Event()
    port = off.wait_event("listening")["local_port"]
    fake = threading.Thread(
        target=_slow_vehicle, args=(port, odometry_hz, stop, skipped), daemon=True
    )
    fake.start()
    try:
        rc = off.wait(60)
    finally:
        stop.set()
        off.kill()
        fake.join(5)
    return rc, "".join(off.err)


def test_a_slow_stream_is_measured_before_it_is_refused(tmp_path):
    # a prestream shorter than the samples a rate needs goes on until it has them: the
    # refusal then names the 4 Hz the vehicle streams (it once said "0.0 Hz")
    rc, err = _against_fake(tmp_path, 4.0)
    got = re.search(r"ODOMETRY arrives at (\d+\.\d) Hz", err)
    assert rc == 7 and got and float(got[1]) == pytest.approx(4.0, rel=0.05), err


def test_two_samples_a_late_host_skipped_do_not_refuse_a_full_rate_stream(tmp_path):
    # 100 Hz with samples 3 and 6 not sent: over 0.1 s the stack measured 71 Hz and refused
    # (exit 7); over the 1-s window it measures 98 Hz, flies on, and stops at the next check:
    # the task starts 2 m from the vehicle (exit 9)
    rc, err = _against_fake(tmp_path, 100.0, frozenset({3, 6}))
    assert rc == 9 and "starts at (2.00, 0.00, 0.00) m" in err, err


@pytest.mark.parametrize(("state", "code"), [("mocap", 3), ("px4", 8)])
def test_losing_the_motion_capture_in_flight_lands_as_px4_does(tmp_path, state, code):
    """The motion capture goes blind 8 s into NT03.  On --state mocap the stack stops at once
    (exit 3); on --state px4 it flies on PX4's dead reckoning until PX4's uncertainty passes
    1 m (exit 8).  Then PX4: the offboard-loss failsafe lands it, and once EKF2_NOAID_TOUT
    has passed without vision the local position is invalid and the landing goes on as
    Descend (no position held); it touches down gently and disarms."""
    off, veh, rc = fly_to_end(
        tmp_path,
        ["--task", "nt03", "--duration-s", "30", "--state", state, "--odometry-timeout-s", "5",
         "--spin-wait-ms", "2", "--prestream-s", "0.3"],
        ["--lockstep", "--exit-when-landed", "--mocap-stop-s", "8", "--max-sim-s", "120"],
        state,
    )  # fmt: skip
    err = "".join(off.err)
    assert rc == code, err[-1500:]
    assert ("motion capture lost" if state == "mocap" else "PX4 lost its local position") in err
    events = veh.all_events()
    kinds = [e["event"] for e in events]
    assert "mocap_stopped" in kinds
    touch = [e for e in events if e["event"] == "touchdown"]
    assert touch and touch[0]["speed_m_s"] < 1.0, touch
    assert any(e["event"] == "disarmed" and e.get("reason") == "landed" for e in events)
    stopped = next(e["t_s"] for e in events if e["event"] == "mocap_stopped")
    blind = [e for e in events if e["event"] == "failsafe" and e.get("action") == "Descend"]
    if blind:  # still in the air EKF2_NOAID_TOUT after the vision stopped
        assert blind[0]["t_s"] >= stopped + 4.9, (blind, stopped)


def test_the_generated_file_flies_and_a_swapped_motor_output_crashes(params_file, tmp_path):
    rc, err = _stack_against(["--params", str(params_file)], tmp_path / "ok")
    assert rc == 0, err
    # outputs 1 and 2 swapped: PX4 would arm and fly it (no check looks at the mapping), and
    # the allocation's torques go to the wrong rotors; preflight's "motor outputs" line is the guard
    bad = _changed(params_file, tmp_path / "swap.params", PWM_MAIN_FUNC1=102, PWM_MAIN_FUNC2=101)
    rc, err = _stack_against(["--params", str(bad)], tmp_path / "swap")
    result = json.loads((tmp_path / "swap" / "stack" / "summary.json").read_text())
    assert rc != 0 or result["kpi"]["ep_norm_m"] > 0.5, (rc, err[-500:])


def test_a_lockstep_step_is_the_next_odometry_sample_at_the_requested_rate(tmp_path):
    """The stack asks 100 Hz from a vehicle whose estimator publishes at 200 Hz: each lockstep
    step runs to the next ODOMETRY sample the stream sends (two ticks), so the flight is the
    one a 100 Hz vehicle flies, to the last digit, at the rate the stack measured."""
    results = []
    for vehicle_hz in (100, 200):
        off, veh, rc = fly_to_end(
            tmp_path,
            ["--task", "nt03", "--rate-hz", "100", "--duration-s", "6", "--odometry-timeout-s", "5",
             "--spin-wait-ms", "2", "--prestream-s", "0.3"],
            # on ground truth: an estimator at 200 Hz integrates its IMU (and draws its noise)
            # twice as often as one at 100 Hz, which is another flight
            ["--lockstep", "--rate-hz", str(vehicle_hz), "--exit-when-landed", "--odometry", "truth"],
            f"v{vehicle_hz}",
        )  # fmt: skip
        assert rc == 0, "".join(off.err)[-1000:]
        results.append(off.stdout_json())
    a, b = results
    assert a["cycles"] == b["cycles"] == 600
    # the prestream runs on the wall clock (lockstep starts at OFFBOARD): a loaded host's late
    # wake-up of a few periods is caught up with one sample, an interval under the stall filter
    # (2.5x the median) that lowers the mean (98.3 Hz in one CI-like run, 96.55 Hz beside a
    # nice-19 stress-ng on both cores). The stack itself flies on down to 95 % of the rate it
    # asked (below, it measures longer, then refuses: exit 7), so that is the lower bound; the
    # upper one tells the requested 100 Hz from the estimator's 200 Hz
    assert 95.0 <= b["odometry_rate"]["measured_hz"] <= 105.0, b["odometry_rate"]
    assert a["kpi"] == b["kpi"]
