"""The compiled loop (flightstack.runtime.kernels) flies exactly the flights of the Python loop
on the same compiled plant: every series equal to the last bit, for every option it takes."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.runtime.runner import RunConfig, RunError, fused, run_closed_loop

CASES = {
    "hc, noise": dict(controller="hc", noise=True, seed=3, duration_s=10.0),
    "hc, numeric references with a filter, 5 kHz, steps shifted": dict(
        controller="hc",
        reference_derivatives="numeric",
        derivative_filter_hz=30.0,
        control_hz=5000.0,
        physics_hz=5000.0,
        step_shift_s=0.3,
        duration_s=13.0,
    ),  # fmt: skip
    "gc, both delays": dict(controller="gc", delay_ms=2.0, command_delay_ms=3.0, duration_s=10.0),
    "fc, scheduled gain": dict(controller="fc", fc_schedule=True, duration_s=20.0),
    "hc-revised, mismatch, disturbance, semi-implicit": dict(
        controller="hc-revised",
        task="nt02",
        mass_scale=1.2,
        inertia_scale=0.8,
        force_n=1.0,
        torque_nm=0.1,
        integrator="semi_implicit",
        duration_s=10.0,
    ),  # fmt: skip
    "hc-original, zero w_d_dot, rotors saturate and lag (protected)": dict(
        controller="hc-original", w_d_dot="zero", saturate=True, motor_lag=True, duration_s=20.0
    ),
    "fc, smooth references, rotors saturate and lag (protected)": dict(
        controller="fc",
        reference_derivatives="smooth",
        saturate=True,
        motor_lag=True,
        duration_s=20.0,
    ),  # fmt: skip
    "gc, physics NT03 at 100 Hz, aero, wind and turbulence": dict(
        controller="gc",
        task="nt03",
        gains="physics",
        control_hz=100.0,
        physics_hz=1000.0,
        saturate=True,
        motor_lag=True,
        aero=True,
        wind_m_s=(2.0, -1.0, 0.0),
        turbulence="light",
        seed=5,
        duration_s=20.0,
    ),  # fmt: skip
}


def _same(a, b) -> None:
    assert a.diverged == b.diverged
    for name in ("t_s", "p_W", "v_W", "q_WB", "w_B", "u_hz2"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y), name
    assert (a.kpi is None) == (b.kpi is None)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_compiled_loop_flies_the_python_loop_bit_for_bit(case, hr01):
    cfg = RunConfig(**CASES[case])
    assert fused(cfg)
    _same(run_closed_loop(cfg, hr01), run_closed_loop(cfg, hr01, loop="python"))


def test_a_diverging_flight_stops_at_the_same_period_with_the_same_message(hr01):
    # the unprotected HC with saturating rotors tips over after the 48 s step (docs/actuators.md)
    cfg = RunConfig(controller="hc", saturate=True, actuator_protection=False)
    got = run_closed_loop(cfg, hr01)
    assert got.diverged is not None and 48.0 < got.t_s[-1] < 52.0, got.diverged
    _same(got, run_closed_loop(cfg, hr01, loop="python"))


def test_the_loop_is_chosen_by_the_options_it_takes():
    assert fused(RunConfig())
    assert not fused(RunConfig(engine="pinocchio"))
    assert not fused(RunConfig(w_d_dot="analytic"))  # see fused()
    assert not fused(RunConfig(setpoint="attitude", saturate=True, motor_lag=True))
    with pytest.raises(RunError, match="loop must be"):
        run_closed_loop(RunConfig(duration_s=0.1), loop="fused")


def test_progress_is_reported_while_the_compiled_loop_flies(hr01):
    seen: list[float] = []
    run_closed_loop(RunConfig(duration_s=5.0), hr01, progress=seen.append)
    assert len(seen) == 5 and seen == sorted(seen) and seen[-1] == pytest.approx(4.999)
