"""MAVLink over real UDP sockets between real processes (ephemeral ports on 127.0.0.1)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.runtime.runner import physics_nt03, run_closed_loop
from tests.integration.procs import Proc, assert_real_time, fly


def _flight(tmp_path, name, extra_vehicle=(), extra_off=()):
    off, veh = fly(
        tmp_path,
        ["--controller", "hc", "--task", "nt03", "--rate-hz", "100", *extra_off],
        ["--lockstep", "--rate-hz", "100", "--exit-when-landed", *extra_vehicle],
        name,
    )
    try:
        assert off.wait(180) == 0, "".join(off.err)
        veh.wait(60)
    finally:
        off.kill()
        veh.kill()
    return off, veh


@pytest.mark.heavy(seconds=24)
def test_lockstep_nt03_takes_off_tracks_matches_in_process_and_repeats(tmp_path):
    off, veh = _flight(tmp_path, "a")
    result = off.stdout_json()
    assert result["cycles"] == 6000
    # every answered cycle is in the budget (the first dropped), each phase took CPU time, and
    # no phase's worst is above the whole cycle's worst
    b = result["cycle_budget"]
    assert b["cycles"] == 5999 and b["period_us"] == 10_000.0, b
    for name in ("receive", "law", "send", "log"):
        assert 0 < b[name]["median_us"] <= b[name]["max_us"] <= b["cycle"]["max_us"], b
    csv_a = (tmp_path / "a" / "offboard.csv").read_text()
    data = np.loadtxt(tmp_path / "a" / "offboard.csv", delimiter=",", skiprows=1)
    t, z = data[:, 0], data[:, 3]
    assert z[t < 0.05].max() < 0.01 and z[(t > 6) & (t < 20)].min() > 1.9  # took off and holds 2 m
    ref = run_closed_loop(physics_nt03("hc"))
    for key in ("u_norm_hz", "omega_norm_rad_s", "ep_norm_m", "ea_deg", "msi"):
        ours, theirs = result["kpi"][key], getattr(ref.kpi, key)
        assert abs(ours - theirs) <= 0.10 * abs(theirs), (
            f"{key}: MAVLink {ours} vs in-process {theirs}"
        )
    landed = veh.wait_event("touchdown", 1)
    assert landed["speed_m_s"] < 1.0
    veh.wait_event("disarmed", 1)
    # PX4's own TIMESYNC requests, 10 Hz of vehicle time on the Onboard link (on past the
    # flight, through the landing), each of the flight's answered by the stack with its ts1
    # echoed, within a control period of lockstep vehicle time (the landing's, on the
    # vehicle's own clock, may take longer on a busy host: a loaded run saw 100 ms)
    ts = veh.wait_event("exit", 5)["stats"]["timesync"]
    assert ts["requests"] >= 600 and ts["answered"] >= 595, ts
    assert ts["flight_answered"] >= 590 and ts["flight_rtt_ms_max"] <= 10.0, ts
    off2, _ = _flight(tmp_path, "b")
    assert (tmp_path / "b" / "offboard.csv").read_text() == csv_a  # lockstep is deterministic
    # the tlog is readable by pymavlink's mavlogdump.py
    dump = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--types",
            "ODOMETRY,HIL_ACTUATOR_CONTROLS",
            str(tmp_path / "a" / "offboard.tlog"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        dump.returncode == 0
        and dump.stdout.count("ODOMETRY") > 5000
        and "HIL_ACTUATOR_CONTROLS" in dump.stdout
    )


# NT03's first 30 s: the climb, the roll to 30 deg and half the circle (3000 and 7500 cycles;
# 0.5 % of them is 15 and 37 misses, where the worst quiet flight of bench/bench_realtime.py
# missed 0.093 %)
RT_FLIGHT_S = 30


@pytest.mark.realtime
@pytest.mark.parametrize("rate_hz", [100, 250])
def test_real_time_nt03_answers_nearly_every_control_cycle(tmp_path, rate_hz):
    """The stack answers every odometry sample in time, but for isolated host stalls.

    This VM's host now and then does not run a process for 3-80 ms (bench/bench_realtime.py
    measures it beside the flights), so zero misses is not a property of our code (1 of 20 quiet
    250 Hz flights had none).  What is: misses stay at or below 0.5 % of the cycles (20 quiet
    flights: median 0.03 %, worst 0.093 %, so 5x margin), and no run of them is longer than
    100 ms (worst seen 5 cycles, 20 ms; the longest host stall seen, 78 ms); a stack that falls
    behind systematically (an update slower than the period: ~100 %; telemetry blocking 10 ms
    every second: ~0.8 %) or blocks for longer than 100 ms at a time (a synchronous download,
    a blocking flush) fails.  The vehicle's own late wake-ups are counted apart and bounded at
    1 % (worst seen 0.19 %).  On a day when the host stalls more, each bound grows by what the
    other process saw of it (``procs.assert_real_time``), up to 25 %.
    """
    # as on a flight computer, both loops ask for a real-time scheduling class
    rt = ["--rt-priority", "10"]
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--rate-hz", str(rate_hz), "--duration-s", str(RT_FLIGHT_S), *rt],
        ["--rate-hz", str(rate_hz), "--exit-when-landed", *rt],
        f"rt{rate_hz}",
    )
    try:
        assert off.wait(120) == 0, "".join(off.err)
        veh.wait(30)
    finally:
        off.kill()
        veh.kill()
    stats = veh.wait_event("exit", 1)["stats"]
    cycles = off.stdout_json()["cycles"]
    # every period of the flight flew: answered by the stack, missed by it (a host stall: 5 in
    # a row once in CI), or advanced in one late tick of the vehicle with one odometry sample
    flown = cycles + stats["missed_cycles"] + stats["overrun_periods"]
    assert flown >= RT_FLIGHT_S * rate_hz - 2, stats
    print(
        f"{rate_hz} Hz: {stats['missed_cycles']} missed of {cycles} cycles "
        f"(longest run {stats['longest_miss_run']}), vehicle late {stats['late_ticks']}, "
        f"round trip {stats['round_trip_ms']}, missed at {stats.get('missed_at_s')}, gc {stats.get('gc')}"
    )
    # net of the host's stalls on the day (procs.assert_real_time: the other process's share)
    assert_real_time(stats, cycles, 0.005, late_share=0.01)
    assert stats["longest_miss_run"] <= int(0.100 * rate_hz), stats


@pytest.mark.realtime
def test_killing_the_offboard_stack_lands_and_disarms_the_vehicle(tmp_path):
    off, veh = fly(tmp_path, ["--task", "nt03"], ["--exit-when-landed"], "kill_off")
    try:
        veh.wait_event("offboard", 30)  # the flight starts (slowly on a loaded machine)
        time.sleep(7.0)  # climbed to 2 m by t = 5 s of flight, rolled at 5 s
        assert off.popen.poll() is None
        off.popen.send_signal(signal.SIGKILL)
        descent = veh.wait_event("descent", 5)
        assert descent["z_m"] > 1.5 and "no actuator command" in descent["reason"]
        touchdown = veh.wait_event("touchdown", 20)
        assert touchdown["speed_m_s"] < 1.0
        assert veh.wait_event("disarmed", 5)["reason"] == "landed"
    finally:
        off.kill()
        veh.kill()


@pytest.mark.realtime
def test_killing_the_vehicle_stops_the_stack_within_half_a_second(tmp_path):
    off, veh = fly(tmp_path, ["--task", "nt03"], [], "kill_veh")
    try:
        # in flight first (a loaded machine may take seconds to start both processes)
        veh.wait_event("offboard", 30)
        time.sleep(1.0)
        veh.popen.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        rc = off.wait(10)
        elapsed = time.monotonic() - t_kill
    finally:
        off.kill()
        veh.kill()
    assert rc == 3 and "stale odometry" in "".join(off.err)
    # 0.2 s stale-odometry limit + process exit; the issue asks for <= 0.5 s
    assert elapsed < 0.5 + 0.25, f"offboard took {elapsed:.2f} s to exit"
    assert (tmp_path / "kill_veh" / "offboard.csv").stat().st_size > 1000  # logs closed cleanly


class _Sink:
    def __init__(self) -> None:
        self.buf = b""

    def write(self, b: bytes) -> None:
        self.buf += b


def _foreign_and_garbage(n: int, rng: np.random.Generator) -> list[bytes]:
    out = []
    sink = _Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=42, srcComponent=1)
    for i in range(n):
        if i % 2:
            out.append(rng.bytes(int(rng.integers(1, 280))))
        else:
            msg = (
                mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3)
                if i % 4
                else mavlink2.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 129, 0)
            )
            out.append(bytes(msg.pack(mav)))
    return out


@pytest.mark.realtime
@pytest.mark.alone
def test_random_datagrams_and_foreign_systems_do_not_disturb_the_flight(tmp_path):
    off, veh = fly(
        tmp_path, ["--task", "nt03", "--duration-s", "12"], ["--exit-when-landed"], "fuzz"
    )
    try:
        off_port = off.wait_event("listening")["local_port"]
        veh_port = veh.wait_event("started")["local_port"]
        time.sleep(2.0)
        rng = np.random.default_rng(5)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        datagrams = _foreign_and_garbage(10_000, rng)
        for i, d in enumerate(datagrams):
            s.sendto(d, ("127.0.0.1", off_port))
            s.sendto(d, ("127.0.0.1", veh_port))
            if i % 100 == 0:
                time.sleep(0.01)
        # a non-finite ODOMETRY from the vehicle's own system id, sent to the stack
        sink = _Sink()
        bad = mavlink2.MAVLink_odometry_message(
            10**9,
            1,
            12,
            float("nan"),
            0,
            0,
            [1, 0, 0, 0],
            0,
            0,
            0,
            0,
            0,
            0,
            [float("nan")] * 21,
            [float("nan")] * 21,
            0,
            0,
            0,
        )
        bad_bytes = bytes(bad.pack(mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1)))
        for _ in range(5):
            s.sendto(bad_bytes, ("127.0.0.1", off_port))
        s.close()
        assert off.wait(60) == 0, "".join(off.err)
        veh.wait(30)
    finally:
        off.kill()
        veh.kill()
    result = off.stdout_json()
    assert result["kpi"]["ep_norm_m"] < 0.2  # still flew the task
    # 5000 messages from system 42 and 5000 random datagrams went to each side, from an
    # address that is not the peer's: all counted, as what they are when read, or as shed
    # (unread past the strangers' budget, mavlink_bridge.link.StrangerBudget) by message id.
    # The stack hears only the vehicle (system 1); the vehicle, like PX4, hears every system
    # but takes motor commands only from its offboard computer: the 2500 HIL_ACTUATOR_CONTROLS
    # of system 42 are its foreign traffic, its 2500 heartbeats ordinary traffic.
    olink, vlink = result["link"], veh.wait_event("exit", 1)["link"]
    for link in (olink, vlink):
        assert link["shed"] > 0  # the budget was used up: 10 000 in ~1 s
        assert link["foreign"] + link["bad_data"] + link["shed"] >= 0.98 * 10_000 + 5 - 2500 * (
            link is vlink
        )  # the vehicle reads system 42's heartbeats as ordinary traffic

    def shed(link, msg_id: int) -> int:
        return int(link["shed_by_id"].get(str(msg_id), 0))

    heartbeat, actuators = mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
    assert olink["foreign"] + shed(olink, heartbeat) + shed(olink, actuators) >= 4900
    assert vlink["foreign"] + shed(vlink, actuators) >= 2450
    # the non-finite ODOMETRY never reached the controller: refused, or shed unread
    assert result["rejected_odometry"] + shed(olink, mavlink2.MAVLINK_MSG_ID_ODOMETRY) == 5


def test_bad_link_busy_port_and_no_peer_errors(tmp_path):
    bad = Proc("offboard", "--link", "udp:127.0.0.1:port")
    assert bad.wait(60) == 2 and "bad link string" in "".join(bad.err)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        busy = Proc("offboard", "--link", f"udp:127.0.0.1:{port}")
        assert busy.wait(60) == 2 and f"port {port} is busy" in "".join(busy.err)
    lonely = Proc("offboard", "--link", "udp:127.0.0.1:0", "--heartbeat-timeout-s", "1")
    assert lonely.wait(60) == 4
    err = "".join(lonely.err)
    assert "no HEARTBEAT" in err and "udpout" in err
    vbad = Proc("vehicle", "--link", "udpout:127.0.0.1")
    assert vbad.wait(60) == 2 and "bad link string" in "".join(vbad.err)


@pytest.mark.realtime
def test_latency_loss_and_noise_options(tmp_path):
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--duration-s", "8"],
        [
            "--latency-ms",
            "3",
            "--loss",
            "0.02",
            "--noise",
            "--seed",
            "3",
            "--exit-when-landed",
            "--odometry",
            "truth",
        ],  # --noise: Table 4.12 on ground truth
        "lossy",
    )
    try:
        assert off.wait(60) == 0, "".join(off.err)
        veh.wait(30)
    finally:
        off.kill()
        veh.kill()
    stats = veh.wait_event("exit", 1)["stats"]
    assert 0 < stats["odometry_lost"] < 60  # about 2 % of ~1000 samples
    result = off.stdout_json()
    assert result["cycles"] < 800 and result["kpi"]["ep_norm_m"] < 0.1  # flew through the gaps
    # released 3 ms after the tick began; the round trip starts when the sample is queued, after
    # the ~0.3 ms of physics, so it is at least 3 ms minus one tick
    assert stats["round_trip_ms"]["median"] > 2.5


@pytest.mark.realtime
@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_on_the_stack_lands_and_keeps_the_logs(tmp_path, presses):
    # pressed twice, the second Ctrl-C lands while the first hands over and writes the logs:
    # it must cancel neither (before, the logs were lost and PX4 landed on its own failsafe)
    off, veh = fly(tmp_path, ["--task", "nt03"], [], "ctrl_c")
    try:
        veh.wait_event("armed", 20)
        time.sleep(2.0)
        for _ in range(presses):  # back to back: the second comes before any handler has run
            off.popen.send_signal(signal.SIGINT)
        try:  # generous: a loaded 2-core machine may be slow to write the logs on the way out
            rc = off.wait(30)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"the stack did not exit on SIGINT; stderr: {''.join(off.err)}"
            ) from None
        # PX4 refuses a disarm in the air: the stack hands over to the vehicle's landing
        descent = veh.wait_event("descent", 10)
        disarmed = veh.wait_event("disarmed", 30)
    finally:
        off.kill()
        veh.kill()
    assert rc == 130 and descent["reason"] == "land commanded"
    assert disarmed["reason"] == "landed"
    log = tmp_path / "ctrl_c"
    assert len((log / "offboard.csv").read_text().splitlines()) > 100
    assert (log / "offboard.tlog").stat().st_size > 10_000 and (log / "summary.json").exists()


def _late_flight(tmp_path, name, latency_ms):
    off, _ = _flight(tmp_path, name, ["--latency-ms", str(latency_ms)], ["--duration-s", "12"])
    return off.stdout_json()["kpi"], (tmp_path / name / "offboard.csv").read_text()


def test_lockstep_latency_is_vehicle_time(tmp_path):
    # Before, --latency-ms held samples on the wall clock, which lockstep ignores: the flight
    # was the same with or without it.  Now it is a line of whole periods in vehicle time: the
    # flight changes, and stays deterministic.
    kpi_0, csv_0 = _late_flight(tmp_path, "l0", 0)
    kpi_30, csv_30 = _late_flight(tmp_path, "l30", 30)
    _, csv_30b = _late_flight(tmp_path, "l30b", 30)
    assert csv_30 == csv_30b
    assert csv_30 != csv_0 and kpi_30["ep_norm_m"] != kpi_0["ep_norm_m"]


@pytest.mark.realtime
def test_the_round_trip_includes_the_latency_of_the_sample_it_answers(tmp_path):
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--rate-hz", "100", "--duration-s", "6"],
        ["--rate-hz", "100", "--exit-when-landed", "--latency-ms", "20"],
        "rt_late",
    )
    try:
        assert off.wait(60) == 0, "".join(off.err)
        veh.wait(30)
    finally:
        off.kill()
        veh.kill()
    rt = veh.wait_event("exit", 1)["stats"]["round_trip_ms"]
    assert 20.0 <= rt["median"] < 25.0, rt


def test_lockstep_survives_lost_samples_and_flies_the_same_flight(tmp_path):
    # Each lost ODOMETRY would stall lockstep until the stack's odometry timeout: the vehicle
    # sends the same sample again after LOCKSTEP_RESEND_S.  Lockstep waits for every answer,
    # so the flight is the lossless one, row for row.
    _, veh = _flight(tmp_path, "lossy", ["--loss", "0.02", "--seed", "4"], ["--duration-s", "6"])
    stats = veh.wait_event("exit", 1)["stats"]
    # ~2 % of ~700 samples lost: some in lockstep for sure (P(none) ~ 1e-5)
    assert stats["odometry_lost"] >= 1 and stats["lockstep_resends"] >= 1
    _flight(tmp_path, "clean", ["--seed", "4"], ["--duration-s", "6"])  # the same sensor noise
    assert (tmp_path / "lossy" / "offboard.csv").read_text() == (
        tmp_path / "clean" / "offboard.csv"
    ).read_text()
