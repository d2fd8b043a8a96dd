"""The estimator stand-in (mavlink_bridge.px4.estimator) and the simulated motion capture."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.frames import quat_angle_rad, quat_from_axis_angle, quat_mul
from dynamics.sensors import NoiseConfig
from dynamics.state import State
from mavlink_bridge import codec
from mavlink_bridge.mocap import MocapConfig, MotionCapture
from mavlink_bridge.px4.estimator import (
    G_NED,
    Estimator,
    EstimatorParams,
    Imu,
    ImuNoise,
    VisionSample,
)

DT_US = 10_000  # a 100 Hz vehicle: one IMU sample per control period


def _trajectory(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A smooth NED motion with a turning attitude: position, velocity, acceleration, q."""
    w = 1.3
    p = np.array([0.5 * math.sin(w * t), 0.3 * math.cos(w * t), -1.0 - 0.2 * math.sin(2 * t)])
    v = np.array([0.5 * w * math.cos(w * t), -0.3 * w * math.sin(w * t), -0.4 * math.cos(2 * t)])
    a = np.array(
        [-0.5 * w * w * math.sin(w * t), -0.3 * w * w * math.cos(w * t), 0.8 * math.sin(2 * t)]
    )
    axis = np.array([0.3, -0.2, 1.0])
    q = quat_from_axis_angle(axis / np.linalg.norm(axis), 0.4 * math.sin(0.7 * t))
    return p, v, a, q


def _fly(est: Estimator, imu: Imu, seconds: float, vision_every: int = 1, delay_us: int = 0,
         vision_until_s: float | None = None, rng=None):  # fmt: skip
    """Feed the estimator the trajectory's IMU samples and (delayed, stamped with their
    capture time) vision poses; returns [(t_s, estimate, true p, true q)]."""
    out = []
    pending: list[tuple[int, VisionSample]] = []
    n = int(round(seconds * 1e6 / DT_US))
    p0, v0, _, q0 = _trajectory(0.0)
    for k in range(1, n + 1):
        t_us = k * DT_US
        t = t_us * 1e-6
        p, v, _, q = _trajectory(t)
        sample = imu.sample(t_us, DT_US * 1e-6, q0, q, v0, v)
        q0, v0 = q, v
        if k % vision_every == 0 and (vision_until_s is None or t < vision_until_s):
            noisy = p + (rng.normal(0, 0.001, 3) if rng is not None else 0.0)
            pending.append((t_us + delay_us, VisionSample(t_us, noisy, q.copy())))
        while pending and pending[0][0] <= t_us:
            est.push_vision(pending.pop(0)[1])
        out.append((t, est.predict(sample), p, q))
    return out


def test_imu_integrates_the_motion_it_is_given():
    """Noise off: the delta angle turns q0 into q1 and the delta velocity, rotated back and
    with gravity added, is the velocity change (identities of the integration)."""
    imu = Imu(None, np.random.default_rng(0))
    q0 = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.1)
    q1 = quat_mul(q0, quat_from_axis_angle(np.array([0.0, 0.6, 0.8]), 0.02))
    v0, v1 = np.array([1.0, 0.0, -0.5]), np.array([1.1, 0.05, -0.45])
    s = imu.sample(10_000, 0.01, q0, q1, v0, v1)
    assert np.allclose(s.delta_angle, 0.02 * np.array([0.0, 0.6, 0.8]), atol=1e-12)
    from mavlink_bridge.px4.estimator import _quat_exp

    q_mid = quat_mul(q0, _quat_exp(0.5 * s.delta_angle))
    from dynamics.frames import quat_to_rot

    assert np.allclose(quat_to_rot(q_mid) @ s.delta_velocity + G_NED * 0.01, v1 - v0, atol=1e-12)


def test_imu_noise_has_the_datasheet_density():
    """Over many samples the delta angle's spread is the density times sqrt(dt)."""
    noise = ImuNoise()
    imu = Imu(noise, np.random.default_rng(1))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    z = np.zeros(3)
    d = np.array([imu.sample(k, 0.004, q, q, z, z).delta_angle for k in range(20_000)])
    want = noise.gyro_rad_s_rthz * math.sqrt(0.004)
    assert np.std(d) == pytest.approx(want, rel=0.03)


def test_without_vision_the_position_is_invalid_and_says_so():
    est = Estimator(EstimatorParams(), DT_US)
    out = _fly(est, Imu(None, np.random.default_rng(0)), 1.0, vision_every=10**9)
    last = out[-1][1]
    assert not last.xy_valid and not last.z_valid
    assert last.eph_m >= 10.0  # EKF2_NOAID_NOISE: what fake-position fusion keeps it at


def test_vision_fusion_tracks_the_truth_and_resets_once():
    """Noise-free IMU and vision: after the start-up reset the estimate follows the truth to
    well under a millimetre (a linear filter with exact inputs has no steady error)."""
    est = Estimator(EstimatorParams(), DT_US)
    out = _fly(est, Imu(None, np.random.default_rng(0)), 3.0)
    t, e, p, q = out[-1]
    assert e.xy_valid and e.z_valid
    assert np.linalg.norm(e.p_ned - p) < 1e-3
    assert quat_angle_rad(e.q, q) < 1e-3
    assert e.reset_counter == 1


def test_delayed_vision_is_fused_at_its_time_not_at_arrival():
    """Vision stamped when it reaches the companion, 30 ms after capture (what a companion
    that does not know the capture time does): with EKF2_EV_DELAY = 30 ms it is fused at the
    delayed horizon at its capture time, and the estimate stays exact; with EKF2_EV_DELAY = 0
    it is taken for 30 ms younger than it is, and the error is about the speed times 30 ms
    (~0.7 m/s here: ~2 cm)."""

    class OnArrival(Estimator):
        def push_vision(self, sample):
            return super().push_vision(VisionSample(sample.t_us + 30_000, sample.p_ned, sample.q))

    def worst(ev_delay_ms: float) -> float:
        est = OnArrival(EstimatorParams(ev_delay_ms=ev_delay_ms, gps_ctrl=0), DT_US)
        out = _fly(est, Imu(None, np.random.default_rng(0)), 3.0, delay_us=30_000)
        return max(np.linalg.norm(e.p_ned - p) for t, e, p, _ in out if t > 2.0)

    exact, stale = worst(30.0), worst(0.0)
    assert exact < 1e-3  # what is left of the start (velocity learnt from positions only)
    assert 0.01 < stale < 0.05


def test_horizon_is_ekf2s_largest_sensor_delay():
    base = EstimatorParams(ev_delay_ms=0.0, gps_ctrl=0)
    assert base.max_delay_ms == 10.0
    assert EstimatorParams(ev_delay_ms=25.0, gps_ctrl=0).max_delay_ms == 25.0
    assert EstimatorParams(ev_delay_ms=25.0).max_delay_ms == 110.0  # a GPS in use: its 110 ms


def test_losing_vision_dead_reckons_then_invalidates_after_noaid_tout():
    params = EstimatorParams(noaid_tout_us=1_000_000)
    est = Estimator(params, DT_US)
    out = _fly(est, Imu(ImuNoise(), np.random.default_rng(3)), 4.0, vision_until_s=2.0)
    by_t = {round(t, 2): e for t, e, _, _ in out}
    assert by_t[1.9].xy_valid
    assert by_t[2.5].xy_valid  # within EKF2_NOAID_TOUT: dead reckoning, still valid
    assert not by_t[3.5].xy_valid and by_t[3.5].eph_m >= 10.0


def test_ev_ctrl_without_position_bits_never_validates():
    est = Estimator(EstimatorParams(ev_ctrl=8), DT_US)  # yaw only
    out = _fly(est, Imu(None, np.random.default_rng(0)), 1.0)
    assert not out[-1][1].xy_valid


def test_gate_refuses_a_jump():
    est = Estimator(EstimatorParams(), DT_US)
    imu = Imu(None, np.random.default_rng(0))
    _fly(est, imu, 1.0)
    before = est.rejected
    _, _, _, q = _trajectory(1.0)
    p, v, _, _ = _trajectory(1.0)
    est.push_vision(VisionSample(1_000_000 + DT_US, p + np.array([5.0, 5.0, 5.0]), q))
    for k in range(30):  # past the horizon (EKF2_GPS_DELAY 110 ms: PX4's defaults)
        est.predict(imu.sample(1_010_000 + k * DT_US, 0.01, q, q, v, v))
    assert est.rejected == before + 3  # x, y and z innovations beyond EKF2_EV_POS_GATE


def test_motion_capture_rate_latency_and_noise():
    cfg = MocapConfig(rate_hz=50.0, latency_ms=20.0, noise=NoiseConfig())
    mc = MotionCapture(cfg, np.random.default_rng(0))
    state = State(np.array([1.0, 2.0, 3.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    sent = []
    for k in range(100):  # 1 s at 100 Hz ticks
        t = k * 0.01
        mc.capture(t, state)
        sent += [(t, m) for m in mc.released(t)]
    assert len(sent) == 49  # 50 Hz, the last one still on its way (20 ms)
    t0, m0 = sent[0]
    assert m0.time_usec == 0 and t0 == pytest.approx(0.02)  # stamped at capture, out after 20 ms
    p = np.array([codec.decode_odometry(m).state.p_W for _, m in sent])
    assert np.std(p[:, 0]) == pytest.approx(math.sqrt(4.099e-7), rel=0.35)  # Table 4.12
    mc.paused = True
    for k in range(100, 120):
        mc.capture(k * 0.01, state)
    assert mc.released(1.5) == [] or len(mc.released(1.5)) <= 1  # the one in flight only


def test_vision_codec_round_trip_and_refusals():
    state = State(np.array([1.0, 2.0, 3.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    msg = codec.encode_vision(state, 123_000)
    ev = codec.decode_vision(msg)
    assert ev.time_usec == 123_000
    assert np.allclose(ev.p_ned, [2.0, 1.0, -3.0])
    assert np.all(np.isnan(ev.p_var))
    truth = codec.encode_odometry(state, 5)  # LOCAL_NED: also external vision to PX4
    assert np.allclose(codec.decode_vision(truth).p_ned, [2.0, 1.0, -3.0])
    bad = codec.encode_vision(state, 1)
    bad.frame_id = 8  # MAV_FRAME_BODY_NED
    with pytest.raises(codec.CodecError, match="frame_id"):
        codec.decode_vision(bad)
