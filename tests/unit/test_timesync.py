"""The stack's view of the vehicle's clock (flightstack/runtime/timesync.py), on synthetic
TIMESYNC exchanges with a known offset, delay and clock rate."""

from __future__ import annotations

import pytest

from flightstack.runtime.timesync import RATE_SPAN_S, ClockSync

S = 1_000_000_000  # ns


def _exchange(sync: ClockSync, t_ns: int, vehicle_ns: int, up_ns: int, down_ns: int) -> None:
    """Our request at ``t_ns``; the vehicle reads its clock after ``up_ns``, answers in
    ``down_ns``."""
    sync.add(t_ns, vehicle_ns, t_ns + up_ns + down_ns)


def test_offset_and_age_of_a_real_time_vehicle():
    offset = 123 * S + 456_789  # the vehicle booted long after us
    sync = ClockSync()
    for k in range(6):
        t = 10 * S + k * S // 2
        delay = 2_000_000 if k % 2 else 500_000  # jittery link; the fastest exchange wins
        _exchange(sync, t, t + delay + offset, delay, delay)
    assert sync.real_time
    assert sync.offset_ns == pytest.approx(offset, abs=1)
    # a sample stamped 60 ms before now (the vehicle's clock), in µs
    now = 14 * S
    stamp_us = (now + offset - 60_000_000) // 1000
    assert sync.age_s(stamp_us, now) == pytest.approx(0.060, abs=1e-6)


def test_an_asymmetric_link_biases_the_age_by_half_its_asymmetry():
    """The midpoint guess assumes equal delays both ways: 10 ms up and 2 ms down reads 4 ms
    off (NTP's known limit), far below the limits judged."""
    sync = ClockSync()
    for k in range(4):
        t = k * S // 2
        _exchange(sync, t, t + 10_000_000, 10_000_000, 2_000_000)
    assert sync.offset_ns == pytest.approx(4_000_000, abs=1)


@pytest.mark.parametrize("rate", [0.0, 0.5, 20.0])
def test_a_clock_that_is_not_real_time_is_not_judged(rate):
    """A lockstep vehicle's clock stands still, crawls or races: no age then."""
    sync = ClockSync()
    for k in range(8):
        t = k * S // 2
        _exchange(sync, t, 5 * S + int(rate * t), 100_000, 100_000)
    assert not sync.real_time and sync.age_s(0, 4 * S) is None


def test_a_change_of_pace_is_seen_within_one_exchange():
    sync = ClockSync()
    v = 0
    for k in range(8):  # real time first
        t = k * S // 2
        v = 7 * S + t
        _exchange(sync, t, v, 100_000, 100_000)
    assert sync.real_time
    t_last = 7 * S // 2
    t = t_last + int(RATE_SPAN_S * S)
    _exchange(sync, t, v + int(0.5 * (t - t_last)), 100_000, 100_000)  # now at half pace
    assert not sync.real_time


@pytest.mark.parametrize("step_ms", [-120, -3, 40])
def test_a_step_of_the_vehicles_clock_is_followed_at_the_next_exchange(step_ms):
    """A simulated vehicle that skipped time after a stall (or a clock set anew) moves its
    offset: the old, faster exchanges no longer hold, and ages are not judged until the rate is
    known again, then judged on the new offset."""
    sync = ClockSync()
    for k in range(8):
        t = k * S // 2
        _exchange(sync, t, 3 * S + t + 50_000, 50_000, 50_000)  # a fast link
    assert sync.real_time and sync.offset_ns == pytest.approx(3 * S, abs=1)
    step = step_ms * 1_000_000
    t = 4 * S
    _exchange(sync, t, 3 * S + step + t + 1_000_000, 1_000_000, 1_000_000)  # slower, after it
    assert sync.steps == 1 and not sync.real_time
    assert sync.offset_ns == pytest.approx(3 * S + step, abs=1)
    _exchange(sync, t + S // 2, 3 * S + step + t + S // 2 + 1_000_000, 1_000_000, 1_000_000)
    assert sync.real_time and sync.steps == 1
    now = t + S
    assert sync.age_s((now + 3 * S + step - 20_000_000) // 1000, now) == pytest.approx(0.020)


def test_jitter_within_the_round_trips_is_not_a_step():
    sync = ClockSync()
    for k in range(16):
        t = k * S // 2
        up = 100_000 if k % 3 else 4_000_000  # the vehicle answered late now and then
        _exchange(sync, t, 3 * S + t + up, up, 100_000)
    assert sync.steps == 0 and sync.real_time


def test_too_few_or_bogus_answers_judge_nothing():
    sync = ClockSync()
    assert sync.offset_ns is None and sync.age_s(0, 0) is None
    assert not sync.add(5 * S, 1 * S, 4 * S)  # back before it was sent
    assert not sync.add(0, 0, 1000)  # no clock in the answer
    _exchange(sync, 0, S, 1000, 1000)
    assert not sync.real_time  # one exchange cannot tell a rate


def test_a_new_clock_knows_nothing():
    sync = ClockSync()
    assert not sync.real_time and sync.round_trip_ns is None
