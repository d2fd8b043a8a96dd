"""The Pixhawk path end to end: our stack flies SET_ATTITUDE_TARGET (3-D thrust) through the
simulated vehicle's emulation of PX4's inner loop, in lockstep, two real processes."""

from __future__ import annotations

import dataclasses

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.runtime.runner import physics_nt03, run_closed_loop
from mavlink_bridge import codec
from mavlink_bridge.link import read_tlog
from tests.integration.procs import fly


def _attitude_flight(tmp_path, controller: str, name: str, vehicle=(), stack=()):
    off, veh = fly(
        tmp_path,
        ["--controller", controller, "--task", "nt03", "--setpoint", "attitude", *stack],
        [
            "--lockstep",
            "--exit-when-landed",
            "--tlog",
            str(tmp_path / f"{name}-vehicle.tlog"),
            *vehicle,
        ],  # fmt: skip
        name,
    )
    try:
        assert off.wait(300) == 0, "".join(off.err)[-2000:]
        veh.wait(60)
    finally:
        off.kill()
        veh.kill()
    return off.stdout_json(), veh


@pytest.mark.parametrize("controller", ["hc", "fc"])
def test_nt03_through_the_emulated_px4_meets_the_gazebo_figures(tmp_path, controller):
    """On ground truth, as the thesis' Gazebo flights and the in-process flight fly."""
    result, veh = _attitude_flight(tmp_path, controller, controller, ["--odometry", "truth"])
    kpi = result["kpi"]
    assert result["cycles"] == 6000
    # the thesis' Gazebo HC: 0.146 m, 0.433 deg; the issue's bound 0.15 m and 1 deg
    assert kpi["ep_norm_m"] <= 0.15 and kpi["ea_deg"] <= 1.0, kpi
    # the in-process flight through the same inner loop agrees (same laws, same gains)
    ref = run_closed_loop(dataclasses.replace(physics_nt03(controller), setpoint="attitude"))
    assert kpi["ep_norm_m"] == pytest.approx(ref.kpi.ep_norm_m, rel=0.1)
    assert kpi["ea_deg"] == pytest.approx(ref.kpi.ea_deg, rel=0.1)
    # what the stack sent: SET_ATTITUDE_TARGET with bit 32, never HIL_ACTUATOR_CONTROLS
    kinds: dict[str, int] = {}
    bit32 = 0
    heard: set[str] = set()  # what the vehicle sent once the flight's setpoints flowed
    for _, m in read_tlog(tmp_path / controller / "offboard.tlog"):
        if m.get_srcComponent() != 191:
            if bit32 and m.get_srcComponent() == codec.VEHICLE_COMPONENT:
                heard.add(m.get_type())
            continue
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        if m.get_type() == "SET_ATTITUDE_TARGET":
            bit32 += bool(m.type_mask & codec.ATT_THRUST_BODY_SET) and any(m.thrust_body)
    assert "HIL_ACTUATOR_CONTROLS" not in kinds, kinds
    assert kinds["SET_ATTITUDE_TARGET"] >= 6000 and bit32 >= 6000
    # every message the stack sent is one PX4 v1.14+ takes from an offboard computer (TIMESYNC:
    # the clock exchange PX4's mavlink module answers, mavlink_timesync.cpp)
    assert set(kinds) <= {"HEARTBEAT", "COMMAND_LONG", "SET_ATTITUDE_TARGET", "TIMESYNC"}, kinds
    # the v1.14 Onboard streams it does not read were turned off before the flight
    off_ids = {
        mavlink2.mavlink_map[i].msgname for i in codec.STREAMS_NOT_READ if i in mavlink2.mavlink_map
    }
    assert "HIGHRES_IMU" in off_ids and heard and not heard & off_ids, heard & off_ids
    assert veh.wait_event("descent", 1)["reason"] == "land commanded"


@pytest.mark.parametrize("state", ["px4", "mocap"])
def test_nt03_on_px4_s_estimate_or_the_motion_capture_keeps_the_gazebo_bounds(tmp_path, state):
    """The strict vehicle: ODOMETRY from the estimator on the simulated IMU and the motion
    capture the stack forwards; the controller flies on PX4's estimate or on the motion
    capture directly.  Both keep the issue's bounds (0.15 m, 1 deg)."""
    result, veh = _attitude_flight(tmp_path, "hc", state, stack=["--state", state])
    kpi = result["kpi"]
    assert result["cycles"] == 6000 and result["state"] == state
    assert kpi["ep_norm_m"] <= 0.15 and kpi["ea_deg"] <= 1.0, kpi
    m = result["mocap"]
    assert m["forwarded"] >= 3000 and m["rejected"] == 0, m  # 50 Hz of the 100 Hz poses
    stats = veh.wait_event("exit", 1)["stats"]
    assert stats["vision_received"] >= 3000 and stats["vision_refused"] == 0
    kinds = {msg.get_type() for _, msg in read_tlog(tmp_path / state / "offboard.tlog")
             if msg.get_srcComponent() == 191}  # fmt: skip
    assert "ODOMETRY" in kinds  # the forwarded vision (PX4 takes ODOMETRY, LOCAL_FRD)


def test_offboard_is_refused_until_setpoints_stream(tmp_path):
    off, veh = fly(tmp_path, ["--task", "nt03", "--duration-s", "3"], ["--lockstep"], "rule")
    try:
        assert off.wait(120) == 0, "".join(off.err)[-2000:]
    finally:
        off.kill()
        veh.popen.terminate()
        veh.wait(30)
    events = veh.all_events()
    assert not any(e["event"] == "mode_refused" for e in events)  # the stack streamed first
    from tests.integration.test_ground_stations import _Client

    gcs = _Client(255, 190)
    veh = gcs.vehicle()
    try:
        assert gcs.command(codec.mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        ack = gcs.command(codec.mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0)
        assert ack.result == codec.mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        veh.kill()
        gcs.ep.close()


@pytest.mark.realtime
def test_the_attitude_path_fits_a_921600_baud_uart_in_real_time(tmp_path):
    """The Raspberry Pi's TELEM2 link: both directions through the UART emulation, 250 Hz."""
    off, veh = fly(
        tmp_path,
        ["--task", "nt03", "--duration-s", "12", "--rate-hz", "250", "--setpoint", "attitude",
         "--rt-priority", "10"],
        ["--rate-hz", "250", "--baud", "921600", "--exit-when-landed", "--rt-priority", "10"],
        "uart",
    )  # fmt: skip
    try:
        assert off.wait(120) == 0, "".join(off.err)[-2000:]
        veh.wait(60)
    finally:
        off.kill()
        veh.kill()
    result = off.stdout_json()
    exit_event = veh.wait_event("exit", 5)
    # the emulated UART buffers 1500 bytes each way, at ~3/4 of the line's rate; bursts that
    # overflow it now and then are dropped, as PX4 drops what its TX buffer has no room for:
    # 4 of ~20 000 messages measured at 250 Hz (BENCHMARKS.md), 7-19 of ~8 900 in the runs of
    # 2026-12-21 (none with the vehicle late), so 0.5 %, and one more per late tick of the
    # vehicle (a host stall sends its backlog in one burst); a budget gone wrong (a line
    # over capacity) drops a tenth or more
    link = exit_event["link"]
    late = exit_event["stats"]["late_ticks"]
    print(f"UART: {link['uart_dropped']} dropped, the vehicle late on {late} ticks")
    assert link["uart_dropped"] <= 0.005 * (link["sent"] + link["received"]) + late, link
    use = result["link_utilisation"]
    # ODOMETRY (~250 B) at 250 Hz and the PX4 streams fill about 3/4 of the line; the
    # setpoints (63 B, ~17 %), with the forwarded motion capture (~244 B at 50 Hz, ~13 %) when
    # the vehicle flies on its estimate, up to a third of the other direction
    assert 60 < use["received_pct_921600"] < 85 and 10 < use["sent_pct_921600"] < 40, use
    assert result["kpi"]["ep_norm_m"] < 0.15
