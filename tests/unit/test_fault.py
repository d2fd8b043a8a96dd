"""Rotor-loss detection (flightstack/fault.py): every rotor's loss found, and only it, within a
stated delay; no alarm on any fault-free condition of the campaign's Gazebo-effect and
actuator studies; the ESC detector on synthetic reports."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynamics.vehicle import default_urdf_path, load_vehicle
from flightstack.campaign.plan import GAZEBO_EFFECTS
from flightstack.fault import EscDetector, detect_in_flight, median_of_others
from flightstack.runtime.runner import RunConfig, physics_nt03, run_closed_loop


@pytest.fixture(scope="module")
def hr01():
    return load_vehicle(default_urdf_path())


def _detect(vehicle, cfg: RunConfig, seed: int = 5, config=None):
    """Fly ``cfg``, then run the detector over what a motion capture would have seen of it
    (Table 4.12 noise on the logged states, drawn here) and the controller's commands."""
    res = run_closed_loop(cfg, vehicle)
    return detect_in_flight(vehicle, cfg, res, seed, config), res


@pytest.mark.parametrize("rotor", range(6))
@pytest.mark.parametrize("controller", ["hc", "gc"])
def test_a_stopped_rotor_is_found_within_80_ms(hr01, controller, rotor):
    """On the circle of physics NT03 (100 Hz, saturation and motor lag on): the rotor that stops
    is the one found, within 80 ms (the 20 ms low-pass, the 30 ms hold and the sampling)."""
    cfg = dataclasses.replace(
        physics_nt03(controller, aero=False), saturate=True, motor_lag=True,
        rotor_failures=(f"{rotor + 1}@20",), duration_s=21.0,
    )  # fmt: skip
    det, _ = _detect(hr01, cfg)
    d = det.detection
    assert d is not None and d.rotor == rotor, d
    assert 0.0 < d.t_s - 20.0 <= 0.08, d
    assert 0.7 < d.share < 1.3  # the whole of its thrust is missing


@pytest.mark.parametrize(("kind", "within_s"), [("stuck", 0.3), ("0.3", 0.3)])
def test_a_stuck_or_damaged_rotor_is_found(hr01, kind, within_s):
    """Subtler losses take longer: a rotor stuck at its speed, or left with 30 % of its
    thrust (NT03 at 1 kHz, GC)."""
    cfg = RunConfig(controller="gc", task="nt03", duration_s=7.0, rotor_failures=(f"2@5:{kind}",))
    det, _ = _detect(hr01, cfg)
    d = det.detection
    assert d is not None and d.rotor == 1 and 0.0 < d.t_s - 5.0 <= within_s, d


FAULT_FREE = [(e.name, dict(e.changes)) for e in GAZEBO_EFFECTS] + [
    ("saturation+lag", {"saturate": True, "motor_lag": True}),
    ("mass and inertia +20 %", {"mass_scale": 1.2, "inertia_scale": 1.2}),
]


@pytest.mark.parametrize(("name", "changes"), FAULT_FREE, ids=[n for n, _ in FAULT_FREE])
@pytest.mark.parametrize("controller", ["hc", "fc", "gc"])
def test_no_alarm_on_any_fault_free_condition_of_the_campaign(hr01, controller, name, changes):
    """Physics NT03 under each effect of the Gazebo study (aero, wind with turbulence, delay up
    to 50 ms, noise, all at once), real actuators and a heavier plant: no rotor is judged lost,
    even in the runs whose delay makes the controller fail (they crash or wander)."""
    cfg = dataclasses.replace(physics_nt03(controller, aero=False), **changes)
    det, res = _detect(hr01, cfg)
    assert det.detection is None, (det.detection, det.peak_isolation, res.kpi)
    assert res.t_s[-1] > 59.0  # the whole flight was judged


def test_the_esc_detector_on_reports():
    n, u_hover = 6, 4000.0
    u = np.full(n, u_hover)
    rpm = np.full(n, 60.0 * np.sqrt(u_hover))
    esc = EscDetector(n, u_hover)
    for k in range(100):  # 1 s of true reports at 100 Hz: nothing
        assert esc.report(0.01 * k, rpm, 0b111111, u) is None
    slow = rpm.copy()
    slow[2] = 0.3 * rpm[2]  # motor 3 far below what it is asked for
    t = 1.0
    while esc.detection is None and t < 2.0:
        esc.report(t, slow, 0b111111, u)
        t += 0.01
    assert esc.detection.rotor == 2 and esc.detection.source == "esc"
    assert esc.detection.t_s == pytest.approx(1.05, abs=0.011)  # hold_s 50 ms
    # a motor commanded near zero is not judged; an ESC that goes silent is (PX4's 300 ms)
    quiet = EscDetector(n, u_hover)
    low = u.copy()
    low[0] = 0.1 * u_hover
    for k in range(50):
        quiet.report(0.01 * k, np.where(np.arange(n) == 0, 0.0, rpm), 0b111111, low)
    assert quiet.detection is None
    for k in range(50, 79):
        quiet.report(0.01 * k, rpm, 0b111011, u)  # ESC 3 silent after its report at 0.49 s
    assert quiet.detection is None  # 0.29 s of silence
    assert quiet.check(0.80) is not None and quiet.detection.rotor == 2


@pytest.mark.parametrize("failure", [("3@5",), ()])
def test_in_the_loop_with_noise_and_delay(hr01, failure):
    """``rotor_loss="detect"`` in the loop (the samples the HC flies on: Table 4.12 noise,
    10 ms old): the rotor that stops is named within 0.1 s of its failure, the 10 ms included;
    the same flight without a failure raises nothing."""
    cfg = RunConfig(controller="hc", task="nt03", duration_s=8.0, noise=True, delay_ms=10.0,
                    rotor_failures=failure, rotor_loss="detect")  # fmt: skip
    out = run_closed_loop(cfg, hr01).rotor_loss
    if failure:
        assert out["detected"]["rotor"] == 3 and 0.01 < out["delay_s"] <= 0.1, out
    else:
        assert out["detected"] is None and out["delay_s"] is None, out


def test_bad_detection_options_are_named():
    from flightstack.runtime.runner import RunError

    with pytest.raises(RunError, match="rotor_loss must be one of"):
        RunConfig(rotor_loss="fix-it")
    # both paths take it: on the attitude path the ESC telemetry tells (test_rotor_loss_flight)
    assert RunConfig(rotor_loss="fly-on", setpoint="attitude").rotor_loss == "fly-on"


def test_a_wrong_inertia_is_no_lost_rotor(hr01):
    """HC on NT01 with the plant's inertia 20 % above the model's: at each attitude step the
    model's J w' is wrong by the mismatch, a moment residual that A^-1 makes one rotor's deficit
    (its isolation passes the 0.45 margin many times over: 11.6 measured). The force residual
    holds none of that rotor's force, so no rotor is judged lost; without the force test this
    run raised an alarm (bench/detector_false_alarms.py)."""
    cfg = RunConfig(controller="hc", task="nt01", inertia_scale=1.2)
    det, res = _detect(hr01, cfg)
    assert det.detection is None, det.detection
    assert det.peak_isolation > 2.0, det.peak_isolation  # the case the force test decides
    off = dataclasses.replace(det.cfg, force_share=-1e9)  # the force test off: it would alarm
    det2 = detect_in_flight(hr01, cfg, res, 5, off)  # the same flight, the same noise
    assert det2.detection is not None


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False) | st.sampled_from([0.0, 1.0, -1.0]),
             min_size=2, max_size=9)
)  # fmt: skip
def test_the_median_of_the_others_is_numpy_s_to_the_bit(values):
    x = np.array(values)
    want = [np.median(np.delete(x, i)) for i in range(len(x))]
    assert median_of_others(x).tolist() == want  # ties (the sampled values) included


def test_the_median_of_the_others_needs_two_values():
    with pytest.raises(ValueError, match="two values or more"):
        median_of_others(np.array([1.0]))
