"""Whole flights over a serial line: the vehicle on one pseudo-terminal, the stack on the
other (tests/integration/ptyline.py joins them like a cable), both through the product's
``serial:`` link and pyserial, with the vehicle's 921 600-baud UART budget (``--baud``): the
Raspberry Pi's TELEM2 link to the Pixhawk, as far as it can be had without the hardware."""

from __future__ import annotations

import time

import psutil
import pytest

from flightstack.runtime.two_process import (
    LOCKSTEP_ODOMETRY_TIMEOUT_S,
    LOCKSTEP_PRESTREAM_S,
    LOCKSTEP_SPIN_WAIT_MS,
    mavlink_flight,
)
from tests.integration.procs import HOST_CEILING, HostProbe, Proc, assert_real_time
from tests.integration.ptyline import PtyLine

BAUD = "921600"


def _stack(device: str, log, *extra: str, lockstep: bool = True) -> Proc:
    """The offboard stack on ``device``: NT03, the physics gains, 100 Hz, with the lockstep
    settings of mavlink_flight when ``lockstep``."""
    settings = (
        ["--odometry-timeout-s", str(LOCKSTEP_ODOMETRY_TIMEOUT_S), "--spin-wait-ms",
         str(LOCKSTEP_SPIN_WAIT_MS), "--prestream-s", str(LOCKSTEP_PRESTREAM_S)]
        if lockstep
        else []
    )  # fmt: skip
    return Proc(
        "offboard", "--link", f"serial:{device}:{BAUD}", "--controller", "hc", "--task", "nt03",
        "--gains", "physics", "--rate-hz", "100", "--log", str(log), "--json",
        "--actuator-protection", "on", "--mocap", "none", *settings, *extra,
    )  # fmt: skip


def _vehicle(device: str, *extra: str) -> Proc:
    return Proc(
        "vehicle", "--link", f"serial:{device}:{BAUD}", "--rate-hz", "100", "--exit-when-landed",
        "--mocap", "internal", *extra,
    )  # fmt: skip


def _end(off: Proc, veh: Proc, timeout_s: float = 300.0) -> tuple[int, int]:
    try:
        rc = off.wait(timeout_s)
        return rc, veh.wait(60)  # the vehicle lands and exits without the stack
    finally:
        off.kill()
        veh.kill()


@pytest.mark.parametrize("setpoint", ["motors", "attitude"])
def test_a_lockstep_flight_over_a_serial_line_flies_the_udp_flight(tmp_path, setpoint):
    """NT03 over the pseudo-terminals gives the UDP flight's KPIs to the last digit (lockstep:
    vehicle time waits for the stack, so the line's timing cannot change a number), and the
    vehicle, left alone on the line when the stack has gone, lands and exits."""
    udp, _, _ = mavlink_flight(tmp_path / "udp", setpoint=setpoint)
    with PtyLine() as line:
        veh = _vehicle(line.a, "--lockstep")
        off = _stack(line.b, tmp_path / "serial", "--setpoint", setpoint)
        rc, veh_rc = _end(off, veh)
    assert rc == 0, "".join(off.err)[-2000:]
    assert veh_rc == 0, "".join(veh.err)[-2000:]
    result = off.stdout_json()
    assert result["kpi"] == udp["kpi"] and result["link"]["bad_data"] == 0
    exit_event = veh.wait_event("exit", 5)
    assert exit_event["mode"] == "AUTO.LAND" and not exit_event["armed"]
    assert exit_event["z_m"] < 0.05


def _realtime(tmp_path, line: PtyLine, name: str, *stack: str) -> tuple[Proc, Proc]:
    """A real-time NT03 flight of 12 s over ``line`` at the 921 600-baud budget (vehicle
    ``--baud``; the stack's side is the Pi's UART, which the vehicle's budget already paces)."""
    veh = _vehicle(line.a, "--baud", BAUD)
    off = _stack(line.b, tmp_path / name, "--duration-s", "12", *stack, lockstep=False)
    return off, veh


@pytest.mark.realtime
@pytest.mark.parametrize("setpoint", ["motors", "attitude"])
def test_a_real_time_flight_over_a_921600_baud_serial_line(tmp_path, setpoint):
    with PtyLine() as line, HostProbe(100.0) as probe:
        off, veh = _realtime(tmp_path, line, setpoint, "--setpoint", setpoint)
        rc, veh_rc = _end(off, veh)
    assert rc == 0 and veh_rc == 0, "".join(off.err)[-2000:] + "".join(veh.err)[-2000:]
    result = off.stdout_json()
    exit_event = veh.wait_event("exit", 5)
    # the real-time bounds of the UDP flights (test_mavlink, test_px4_path)
    assert result["kpi"]["ep_norm_m"] < 0.15
    stats = exit_event["stats"]
    # a serial write or read that blocked would miss most cycles; a loaded 2-core host's stalls
    # miss a few (6 of 1198 in one CI run, in runs of up to 3), and no run of 0.1 s.  Judged
    # against the ceiling, not 2 %: the emulated UART hands each message over only when its
    # last byte is due, so a round trip needs four wake-ups of the vehicle and two of the pty
    # relay, and a host that runs Python at half its usual speed (2026-12-21: the n-body
    # benchmark 1.9x slower than on 12-18, the loop with no work late on 0.05-1.7 %) missed
    # 8-15 % with the code that had missed 0.2-1.4 % there
    assert_real_time(stats, result["cycles"], HOST_CEILING, probe=probe)
    assert stats["longest_miss_run"] <= 10, stats
    assert result["link"]["bad_data"] == 0 and exit_event["link"]["bad_data"] == 0


@pytest.mark.realtime
def test_line_noise_is_skipped_and_counted_and_the_flight_goes_on(tmp_path):
    """64 random bytes spliced into the line every 0.2 s, both ways: MAVLink's framing drops
    them (and the frames they fall into), both ends count them, and NT03 flies on, a sample
    or a setpoint lost in a burst being a missed cycle."""
    with PtyLine(noise_every_s=0.2, noise_bytes=64, seed=1) as line:
        off, veh = _realtime(tmp_path, line, "noisy")
        rc, veh_rc = _end(off, veh)
        bursts = line.noise_bursts
    assert rc == 0 and veh_rc == 0, "".join(off.err)[-2000:] + "".join(veh.err)[-2000:]
    result = off.stdout_json()
    assert bursts >= 40
    assert result["link"]["bad_data"] > 0 and veh.wait_event("exit", 5)["link"]["bad_data"] > 0
    assert result["kpi"]["ep_norm_m"] < 0.15


def _cpu_s(proc: Proc) -> float:
    t = psutil.Process(proc.popen.pid).cpu_times()
    return t.user + t.system


@pytest.mark.realtime
@pytest.mark.parametrize("how", ["pulled", "hung up"])
def test_a_cable_pulled_in_flight_trips_both_failsafes_and_nothing_hangs(tmp_path, how):
    """Mid-flight, nothing crosses any more (``pulled``: the devices stay, as a UART's do) or
    both far ends go (``hung up``: a pseudo-terminal's or USB adapter's peer closed).  The
    stack stops on stale odometry (exit 3) within its timeout, the vehicle's offboard-loss
    failsafe lands it and it exits; neither spins while it waits."""
    with PtyLine() as line:
        off, veh = _realtime(tmp_path, line, "cut", "--odometry-timeout-s", "1.0")
        try:
            veh.wait_event("offboard", 60)
            time.sleep(2.0)  # flying
            cpu0 = _cpu_s(off)
            t0 = time.monotonic()
            line.pull() if how == "pulled" else line.hang_up()
            time.sleep(0.8)  # waiting for odometry that no longer comes
            waiting_cpu = _cpu_s(off) - cpu0
            rc = off.wait(30)
            stopped_after = time.monotonic() - t0
            veh_rc = veh.wait(120)
        finally:
            off.kill()
            veh.kill()
    assert rc == 3 and "stale odometry" in "".join(off.err), "".join(off.err)[-2000:]
    assert stopped_after < 10.0  # within its 1-s timeout (and its landing request), not hung
    # the stack's 100-Hz loop costs ~0.2 s of CPU a second while it flies; a spinning wait
    # would cost the whole 0.8 s
    assert waiting_cpu < 0.5, waiting_cpu
    assert veh_rc == 0, "".join(veh.err)[-2000:]
    events = [e["event"] for e in veh.all_events()]
    assert "failsafe" in events and "exit" in events, events
    exit_event = veh.wait_event("exit", 1)
    assert not exit_event["armed"] and exit_event["z_m"] < 0.05


def test_a_missing_or_held_device_is_exit_2_naming_it(tmp_path):
    import serial

    missing = tmp_path / "ttyNOPE"
    for cmd in (
        ("offboard", "--link", f"serial:{missing}:{BAUD}", "--task", "hover", "--duration-s", "1"),
        ("vehicle", "--link", f"serial:{missing}:{BAUD}"),
    ):
        p = Proc(*cmd)
        assert p.wait(60) == 2
        assert f"no serial device {missing}" in "".join(p.err), "".join(p.err)
    with PtyLine() as line:
        holder = serial.Serial(line.a, int(BAUD), exclusive=True)
        try:
            p = Proc("vehicle", "--link", f"serial:{line.a}:{BAUD}")
            assert p.wait(60) == 2
            assert f"another process holds {line.a}" in "".join(p.err), "".join(p.err)
        finally:
            holder.close()
