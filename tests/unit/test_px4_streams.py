"""PX4's streams of one link: the modes' default rates, SET_MESSAGE_INTERVAL, the estimator's
rate as ODOMETRY's ceiling, and the data-rate budget (mavlink_main.cpp, mavlink_stream.cpp)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as m2

from mavlink_bridge.px4 import streams as st
from mavlink_bridge.px4.estimator import ekf2_update_hz
from mavlink_bridge.px4.params import IMU_INTEG_RATES, ekf2_predict_us_for, imu_integ_rate_for

ATT, SYS, HOME = (
    m2.MAVLINK_MSG_ID_ATTITUDE,
    m2.MAVLINK_MSG_ID_SYS_STATUS,
    m2.MAVLINK_MSG_ID_HOME_POSITION,
)


def _count(s: st.StreamSet, t0: float, seconds: float, tick_hz: float) -> dict[int, int]:
    sent: dict[int, int] = {}
    n = int(round(seconds * tick_hz))
    for k in range(n):
        for msg_id in s.due(t0 + k / tick_hz):
            sent[msg_id] = sent.get(msg_id, 0) + 1
    return sent


def test_normal_and_onboard_modes_stream_px4_s_defaults():
    normal = _count(st.StreamSet(st.MODE_NORMAL, topic_hz=250), 0.0, 10.0, 250)
    assert normal[ATT] in (150, 151) and normal[SYS] in (10, 11) and normal[HOME] == 5
    assert st.ODOMETRY not in normal  # a ground station's link has no ODOMETRY
    onboard = _count(st.StreamSet(st.MODE_ONBOARD, topic_hz=250), 0.0, 10.0, 250)
    assert onboard[st.ODOMETRY] in (300, 301)  # 30 Hz until someone asks
    assert onboard[ATT] in (1000, 1001) and onboard[SYS] in (50, 51)


def test_set_message_interval_changes_one_stream_and_zero_restores_the_default():
    s = st.StreamSet(st.MODE_ONBOARD, topic_hz=250)
    assert s.set_interval(st.ODOMETRY, 10_000) and s.interval_us(st.ODOMETRY) == 10_000
    assert _count(s, 0.0, 10.0, 250)[st.ODOMETRY] in (1000, 1001)
    assert s.set_interval(SYS, -1) and s.interval_us(SYS) == -1
    assert SYS not in _count(s, 10.0, 2.0, 250)
    assert s.set_interval(st.ODOMETRY, 0) and s.interval_us(st.ODOMETRY) == round(1e6 / 30)
    assert not s.set_interval(12345, 1000) and not s.set_interval(ATT, float("nan"))


def test_odometry_goes_no_faster_than_the_estimator_publishes():
    """Asked for 250 Hz with IMU_INTEG_RATE 200: a new sample 200 times a second, so 200."""
    s = st.StreamSet(st.MODE_ONBOARD, topic_hz=200)
    s.set_interval(st.ODOMETRY, 4000)
    sent = 0
    tick, imu = 1 / 1000, 200
    last_k = -1
    for k in range(10_000):  # 10 s of a 1 kHz loop, the estimator publishing at 200 Hz
        t = k * tick
        kk = int(t * imu + 1e-9)
        new, last_k = kk > last_k, max(last_k, kk)
        sent += st.ODOMETRY in s.due(t, new)
    assert sent == pytest.approx(2000, abs=2)
    assert s.effective_hz(st.ODOMETRY) == 200


def test_a_uart_budget_slows_every_stream_but_the_heartbeat():
    """921600 baud, MAV_1_RATE 0: 46 080 B/s (baud / 20).  Onboard's streams (v1.14's list,
    as far as this vehicle publishes their topics) and ODOMETRY at 250 Hz ask ~80 kB/s, so
    PX4 slows them all by one factor; with MAV_1_RATE 92160 they fit."""
    half = st.default_datarate(921600, 0)
    assert half == 46080.0 and st.default_datarate(None, 0) is None
    s = st.StreamSet(st.MODE_ONBOARD, topic_hz=250, datarate_b_s=half)
    assert s.rate_mult == 1.0
    s.set_interval(st.ODOMETRY, 4000)
    demand = s.demand_b_s()
    assert 78_000 < demand < 82_000
    assert s.rate_mult == pytest.approx((half - st.HEARTBEAT_B) / (demand - st.HEARTBEAT_B))
    assert 140 < s.effective_hz(st.ODOMETRY) < 150
    # what goes out is coarser still: on the estimator's 4-ms grid an interval of 6.9 ms (less
    # the slack) is met mostly by every second sample, the grid kept until a send is more
    # than half an interval late (PX4's stream update): 134.6 Hz, between 125 and 144
    sent = _count(s, 0.0, 10.0, 250)[st.ODOMETRY]
    assert sent == pytest.approx(1346, abs=2)
    full = st.StreamSet(
        st.MODE_ONBOARD, topic_hz=250, datarate_b_s=st.default_datarate(921600, 92160)
    )
    full.set_interval(st.ODOMETRY, 4000)
    assert full.rate_mult == 1.0 and full.effective_hz(st.ODOMETRY) == 250


def test_sizes_are_px4_s_full_payload_and_framing():
    assert st.wire_size(st.ODOMETRY) == 233 + 12 and st.wire_size(ATT) == 28 + 12


def test_minimal_streams_only_odometry_until_asked():
    s = st.StreamSet(st.MODE_ONBOARD, topic_hz=100, minimal=True)
    sent = _count(s, 0.0, 5.0, 100)
    assert set(sent) == {st.ODOMETRY}
    assert s.set_interval(SYS, 0)  # the mode's default: 5 Hz on Onboard
    assert _count(s, 5.0, 5.0, 100)[SYS] in (25, 26)


def test_the_measured_rate_is_a_mean_without_the_host_s_stalls():
    # 200 Hz published, sent on a 250 Hz loop: 4, 4, 4, 8 ms apart; the median would say 250
    times: list[int] = []
    for k in range(1000):
        t_s = k / 250
        if int(t_s * 200 + 1e-9) > int((k - 1) / 250 * 200 + 1e-9) or k == 0:
            times.append(int(round(t_s * 1e6)))
    assert st.measured_rate_hz(times) == pytest.approx(200, rel=0.01)
    steady = [k * 10_000 for k in range(200)]
    stalled = steady[:100] + [x + 80_000 for x in steady[100:]]  # one 90-ms gap: a stall
    assert st.measured_rate_hz(stalled) == pytest.approx(100, rel=1e-9)
    assert st.measured_rate_hz(steady[:4]) is None


class _DownSampler:
    """v1.14's ``ImuDownSampler`` (src/modules/ekf2/EKF/imu_down_sampler.cpp) sample by sample,
    written apart from the closed form under test: a running average of the IMU's interval
    (0.9 old + 0.1 new, from 5 ms), the required count and the minimum summed time set again
    after each output, in float32."""

    def __init__(self, predict_us: int) -> None:
        self.f = np.float32
        self.predict_us = predict_us
        self.dt_avg = self.f(0.005)
        self.reset()

    def reset(self) -> None:
        f = self.f
        target = f(min(max(self.predict_us, 1000), 100_000)) * f(1e-6)
        self.required = max(int(np.floor(f(target / self.dt_avg) + f(0.5))), 1)
        self.target_dt = f(self.required) * self.dt_avg
        self.min_dt = max(self.dt_avg * f(self.required - 1), self.dt_avg * f(0.5))
        self.n, self.summed = 0, self.f(0.0)

    def update(self, dt: float) -> bool:
        f = self.f
        self.dt_avg = f(0.9) * self.dt_avg + f(0.1) * f(dt)
        self.summed = self.summed + f(dt)
        self.n += 1
        if (self.n >= self.required and self.summed > self.min_dt) or self.summed > self.target_dt:
            self.reset()
            return True
        return False


@pytest.mark.parametrize(
    ("imu_hz", "predict_us", "ekf_hz"),
    [
        (200, 10_000, 100.0),  # PX4's defaults
        (400, 10_000, 100.0),
        (100, 10_000, 100.0),
        # 2.4999998 samples rounded to 2: v1.14 SITL gave ODOMETRY at 123 Hz when 250 was
        # asked with the file's IMU_INTEG_RATE 250 and no EKF2_PREDICT_US (issue 35)
        (250, 10_000, 125.0),
        (250, 4_000, 250.0),  # what `px4-params` writes for a 250 Hz stack
        (200, 5_000, 200.0),
        (400, 2_500, 400.0),
        (250, 500, 250.0),  # below PX4's 1 ms: constrained, then at least one sample
    ],
)
def test_ekf2_updates_on_whole_imu_samples_as_v1_14_s_down_sampler(imu_hz, predict_us, ekf_hz):
    assert ekf2_update_hz(imu_hz, predict_us) == ekf_hz
    d = _DownSampler(predict_us)
    outputs = sum(d.update(1.0 / imu_hz) for _ in range(10 * imu_hz))  # 10 s of steady IMU
    # the first updates follow the running average from its 5 ms start: one or two off
    assert abs(outputs - 10 * ekf_hz) <= 2, outputs


@pytest.mark.parametrize("rate_hz", [30, 50, 100, 120, 150, 200, 250, 300, 400])
def test_px4_params_pairs_the_imu_and_ekf2_rates_to_reach_the_control_rate(rate_hz):
    imu, predict = imu_integ_rate_for(rate_hz), ekf2_predict_us_for(rate_hz)
    assert imu in IMU_INTEG_RATES and 1_000 <= predict <= 20_000  # ekf2_params.c's range
    assert ekf2_update_hz(imu, predict) >= min(rate_hz, max(IMU_INTEG_RATES))
    # EKF2 left at PX4's 100 Hz where that is enough (a Pixhawk's CPU is not spent for nothing)
    assert (predict == 10_000) == (rate_hz <= 100)


def test_px4_starts_the_clock_exchange_at_10_hz_on_onboard_links_only():
    """mavlink_main.cpp: TIMESYNC 10 Hz in Onboard's defaults, none in Normal's."""
    onboard = _count(st.StreamSet(st.MODE_ONBOARD, topic_hz=250), 0.0, 10.0, 250)
    normal = _count(st.StreamSet(st.MODE_NORMAL, topic_hz=250), 0.0, 10.0, 250)
    assert onboard[m2.MAVLINK_MSG_ID_TIMESYNC] in (100, 101)
    assert m2.MAVLINK_MSG_ID_TIMESYNC not in normal
