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


def _max_error_m(run_csv) -> float:
    import numpy as np

    data = np.genfromtxt(run_csv, delimiter=",", names=True)
    p = np.stack([data[f"p_{a}_m"] for a in "xyz"], axis=-1)
    p_ref = np.stack([data[f"p_ref_{a}_m"] for a in "xyz"], axis=-1)
    return float(np.max(np.linalg.norm(p - p_ref, axis=-1), initial=0.0))


@pytest.mark.realtime
def test_old_odometry_stops_the_fc_before_it_loses_the_vehicle(tmp_path):
    """60 ms of latency, a sample every period all the same: the FC loses the vehicle there
    (the sweep: it flies at 20 ms, not at 50). The stack's age check (TIMESYNC) finds every
    sample ~60 ms old, past the FC's 35 ms, warns, answers none, and stops on stale odometry
    naming their age; the vehicle's failsafe lands it, never near the 10 m bound."""
    import re

    r = link_flight(tmp_path, "old", "fc", latency_ms=60.0, duration_s=12.0)
    assert r["stale_odometry_stop"], r
    m = re.search(r"the samples that came were (\d+) ms old \(limit 35 ms\)", r["stderr"])
    assert m and 55 <= int(m.group(1)) <= 90, r["stderr"]
    assert r["vehicle_failsafe"]
    assert _max_error_m(tmp_path / "old" / "offboard.csv") < 10.0


@pytest.mark.realtime
def test_ten_ms_of_latency_is_measured_and_never_judged_stale(tmp_path):
    import json

    r = link_flight(tmp_path, "late", "fc", latency_ms=10.0, duration_s=12.0)
    assert r["exit_code"] == 0, r["stderr"]
    age = json.loads((tmp_path / "late" / "summary.json").read_text())["odometry_age"]
    # the stop never fires; a sample the stack only reads after a late wake-up of its own
    # (the host did not run it for 25 ms) is older than 35 ms, and left for the next: on a
    # quiet machine none, under load a few in a thousand
    assert age["vehicle_clock_real_time"] and age["too_old"] <= 0.01 * age["judged"], age
    # the 10 ms of the link, plus the time a sample waits for the stack to wake
    assert 9.0 <= age["median_ms"] <= 15.0, age
    # most samples are judged (none if TIMESYNC broke); on a noisy host the clock's rate is
    # not trusted over windows whose round trips jitter, and their samples go unjudged: 67 %
    # judged in one clean-clone run of 2026-12-21 (ages p99 22 ms), over 90 % on quiet days
    assert age["judged"] > 0.5 * r["cycles"], age
