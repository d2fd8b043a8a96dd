"""The further streams of PX4 v1.14's Onboard mode (mavlink_main.cpp), from a real vehicle
process to a raw pymavlink client: present at their rates where their topics are published,
absent where they are not, and physically sound (the IMU at rest reads gravity)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.px4.telemetry import isa_pressure_hpa
from tests.integration.test_ground_stations import ARM, _Client


def _collect(gcs: _Client, seconds: float) -> dict[str, list]:
    got: dict[str, list] = {}
    end = time.monotonic() + seconds
    gcs.drain()
    while time.monotonic() < end:
        for m in gcs.ep.poll(0.05):
            got.setdefault(m.get_type(), []).append(m)
    return got


def _rate_hz(msgs: list, field: str = "time_usec", scale: float = 1e-6) -> float:
    """The stream's rate in vehicle time (its own timestamps).  The vehicles here run in
    lockstep: before a flight their clock slows for a late host instead of catching up, so
    no period (and no stream's turn) is skipped and a busy host cannot change the rate."""
    t = np.array([getattr(m, field) for m in msgs], dtype=float) * scale
    return (len(t) - 1) / (t[-1] - t[0])


@pytest.mark.realtime
def test_onboard_streams_of_v1_14_indoors_and_outdoors(tmp_path):
    gcs = _Client()
    veh = gcs.vehicle("--lockstep", gps=False)  # the lab: no GPS, vision only
    try:
        got = _collect(gcs, 4.0)
    finally:
        veh.kill()
    imu, alt = got["HIGHRES_IMU"], got["ALTITUDE"]
    assert _rate_hz(imu) == pytest.approx(50.0, rel=0.05)
    assert _rate_hz(alt) == pytest.approx(10.0, rel=0.05)
    assert _rate_hz(got["SERVO_OUTPUT_RAW"]) == pytest.approx(10.0, rel=0.05)
    # VFR_HUD carries no time: its count beside HIGHRES_IMU's, both on the vehicle's clock
    assert len(got["VFR_HUD"]) / len(imu) == pytest.approx(10 / 50, rel=0.2)
    for kind in ("ESTIMATOR_STATUS", "SCALED_PRESSURE", "PING", "VIBRATION"):
        assert kind in got, sorted(got)
    # no topic indoors or on the ground: no GPS (origin, clock) and nothing flown
    for kind in ("SYSTEM_TIME", "GPS_GLOBAL_ORIGIN", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED"):
        assert kind not in got, kind
    # at rest the accelerometer reads the specific force, -g along FRD's z; the gyro nothing;
    # the magnetometer the earth's field; the barometer ISA at the home's 488 m
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in imu])
    assert np.allclose(acc.mean(axis=0), [0.0, 0.0, -9.80665], atol=0.02)
    assert np.abs([[m.xgyro, m.ygyro, m.zgyro] for m in imu]).max() < 0.01
    assert math.hypot(imu[-1].xmag, imu[-1].ymag, imu[-1].zmag) == pytest.approx(0.478, abs=0.01)
    assert imu[-1].abs_pressure == pytest.approx(isa_pressure_hpa(488.0), abs=0.5)
    assert all(s.servo1_raw == 900 for s in got["SERVO_OUTPUT_RAW"])  # PWM_MAIN_DISn, disarmed
    assert alt[-1].altitude_local == pytest.approx(0.0, abs=0.05)

    # outdoors: a GPS sets the clock and the origin; armed in Hold and taking off, PX4's
    # position controller publishes its setpoints
    gcs = _Client()
    veh = gcs.vehicle("--lockstep", gps=True)
    try:
        assert gcs.command(ARM, 1.0).result == mavlink2.MAV_RESULT_ACCEPTED
        ack = gcs.command(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 3)
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
        time.sleep(1.0)
        got = _collect(gcs, 3.0)
    finally:
        veh.kill()
    assert "SYSTEM_TIME" in got and "GPS_GLOBAL_ORIGIN" in got, sorted(got)
    assert got["SYSTEM_TIME"][-1].time_unix_usec > 978307200 * 10**6
    att = got["ATTITUDE_TARGET"]
    assert _rate_hz(att, "time_boot_ms", 1e-3) == pytest.approx(10.0, rel=0.1)
    assert 0.2 < att[-1].thrust < 1.0  # the collective of a hover-ish climb
    pos = got["POSITION_TARGET_LOCAL_NED"]
    assert _rate_hz(pos, "time_boot_ms", 1e-3) == pytest.approx(10.0, rel=0.1)
    assert pos[-1].z < -1.0  # a take-off altitude above the ground (NED: up is negative)
    pwm = [s.servo1_raw for s in got["SERVO_OUTPUT_RAW"]]
    assert all(1000 < p < 2000 for p in pwm), pwm
