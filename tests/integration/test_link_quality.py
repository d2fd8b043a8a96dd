"""Two points of the link-quality sweep (``bench/bench_link.py`` flies all fifty).

A mildly lossy, late link still flies NT03's take-off and roll step as well as a clean one;
a dying link (odometry mostly gone) trips both failsafes: the stack stops commanding with
exit code 3 and the vehicle, without commands, descends and disarms.
"""

from __future__ import annotations

import pytest

from tests.integration.procs import link_flight


@pytest.mark.realtime
def test_five_percent_loss_and_ten_ms_latency_still_fly(tmp_path):
    r = link_flight(tmp_path, "mild", "hc", loss=0.05, latency_ms=10.0, duration_s=12.0)
    assert r["exit_code"] == 0, r["stderr"]
    assert not r["vehicle_failsafe"] and not r["stale_odometry_stop"]
    # a clean 12-14 s flight gives ~2 cm and ~0.5 deg; 5 % of cycles without a command and
    # one cycle of delay on the odometry may not double that
    assert r["kpi"]["ep_norm_m"] < 0.04 and r["kpi"]["ea_deg"] < 1.0, r["kpi"]
    assert 0.90 * 1200 <= r["cycles"] <= 1200  # ~5 % of the samples lost, none invented


@pytest.mark.realtime
def test_a_dead_link_trips_both_failsafes(tmp_path):
    # 95 % of the odometry lost: enough samples (5 a second) for the stack to stream its
    # setpoints and enter OFFBOARD, as PX4 requires, far too few to fly on (gaps > 0.2 s)
    r = link_flight(tmp_path, "dead", "hc", loss=0.95, duration_s=12.0)
    assert r["stale_odometry_stop"], r
    assert "stale odometry" in r["stderr"]
    assert r["vehicle_failsafe"]
    assert r["vehicle"]["odometry_lost"] > 0
