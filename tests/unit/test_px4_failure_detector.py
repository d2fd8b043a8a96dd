"""PX4 v1.14's motor-failure detector and the allocator's removal of a failed motor
(mavlink_bridge/px4/failure_detector.py, ControlAllocator.remove_motors), alone."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.vehicle import default_urdf_path, load_vehicle
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.failure_detector import MotorFailureDetector, removal
from mavlink_bridge.px4.inner_loop import ControlAllocator, effectiveness

ALL = (1 << 6) - 1
HOVER_A = np.full(6, 4.26)  # HR01's ESC current at hover (mavlink_bridge.px4.esc's model)
HOVER_X = np.full(6, 0.366)  # and its throttle (thrust fraction)


def _run(det, t0, t1, online, current, throttle, armed=True, dt=0.004):
    """Feed the detector from t0 to t1 (exclusive); the times at which its mask changed."""
    changes, mask = [], det.mask
    for t in np.arange(t0, t1, dt):
        m = det.update(float(t), armed, online, current, throttle)
        if m != mask:
            changes.append((round(float(t), 3), m))
            mask = m
    return changes


def test_a_silent_esc_is_failed_after_300_ms_and_well_again_when_it_reports():
    det = MotorFailureDetector(6)
    assert _run(det, 0.0, 1.0, ALL, HOVER_A, HOVER_X) == []
    silent = ALL & ~(1 << 2)
    changes = _run(det, 1.0, 2.0, silent, HOVER_A, HOVER_X)
    # the last report at 0.996 s; failed once more than 300 ms old
    assert len(changes) == 1 and changes[0][1] == 1 << 2
    assert 1.292 <= changes[0][0] <= 1.304  # (one sample either way)
    assert _run(det, 2.0, 2.1, ALL, HOVER_A, HOVER_X)[0] == (2.0, 0)


def test_a_motor_drawing_no_current_is_failed_after_fd_act_mot_tout_and_stays_failed():
    det = MotorFailureDetector(6)
    _run(det, 0.0, 0.5, ALL, HOVER_A, HOVER_X)
    dead = HOVER_A.copy()
    dead[4] = 0.0
    changes = _run(det, 0.5, 1.0, ALL, dead, HOVER_X)
    assert len(changes) == 1 and changes[0][1] == 1 << 4
    assert 0.596 <= changes[0][0] <= 0.608  # 100 ms below 0.366 x 2 A (one sample either way)
    # not cleared while armed (PX4: the motor is stopped, its throttle then below threshold)
    assert _run(det, 1.0, 1.5, ALL, HOVER_A, HOVER_X) == []
    _run(det, 1.5, 1.6, ALL, HOVER_A, HOVER_X, armed=False)
    assert det.mask == 0  # disarmed: the under-current state is reset


@pytest.mark.parametrize(
    ("current", "throttle"),
    [(np.full(6, 0.5), np.full(6, 0.1)), (np.full(6, 0.8), HOVER_X)],
    ids=["below the throttle threshold", "above throttle x C2T"],
)
def test_no_failure_where_the_rule_does_not_apply(current, throttle):
    det = MotorFailureDetector(6)
    assert _run(det, 0.0, 2.0, ALL, current, throttle) == []


def test_an_esc_that_never_reported_a_current_is_not_judged():
    det = MotorFailureDetector(6)
    assert _run(det, 0.0, 1.0, ALL, np.zeros(6), HOVER_X) == []  # never valid, never current
    assert _run(det, 1.0, 2.0, 0, np.zeros(6), HOVER_X) == []  # silent, but never valid


def test_fd_act_en_0_judges_nothing():
    det = MotorFailureDetector(6)
    det.params = type(det.params)(enabled=False)
    assert _run(det, 0.0, 1.0, ALL, np.zeros(6) + 0.01, HOVER_X) == []


def test_ca_failure_mode_removes_the_first_failing_motor_only():
    assert removal(0, 0, 1 << 3) is None  # IGNORE
    assert removal(1, 0, 1 << 3) == 1 << 3
    assert removal(1, 0, (1 << 3) | (1 << 1)) is None  # two at once: not handled
    assert removal(1, 1 << 3, (1 << 3) | (1 << 1)) is None  # a second one: not handled
    assert removal(1, 1 << 3, 1 << 3) is None  # unchanged
    assert removal(1, 1 << 3, 0) == 0  # every motor back
    assert removal(1, 0, 0) is None


@pytest.fixture(scope="module")
def values():
    return airframe_values(load_vehicle(default_urdf_path()))


@pytest.mark.parametrize("motor", range(6))
def test_the_allocation_without_a_motor_keeps_the_scale_and_meets_what_the_others_can(
    values, motor
):
    alloc = ControlAllocator(values)
    mix0, scale0 = alloc.mix.copy(), alloc.scale.copy()
    alloc.remove_motors(1 << motor)
    assert alloc.failed == 1 << motor
    assert np.array_equal(alloc.scale, scale0)  # the normalisation of six motors kept
    assert np.all(alloc.mix[motor] == 0.0)  # its output is 0: stopped
    E = effectiveness(values)
    E5 = E.copy()
    E5[:, motor] = 0.0
    # a wrench the five can give (one they would give for some outputs) is allocated exactly
    rng = np.random.default_rng(motor)
    for _ in range(5):
        w = E5 @ rng.uniform(0.2, 0.6, 6)
        x = alloc.mix @ (w * scale0)
        assert np.allclose(E5 @ x, w, rtol=1e-9, atol=1e-9)
    alloc.remove_motors(0)
    assert np.array_equal(alloc.mix, mix0) and alloc.failed == 0
