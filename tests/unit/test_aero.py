"""Rotor aerodynamics (Gazebo's motor model), wind and turbulence, and the simulated delays."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynamics.aero import ZERO_THRUST_AIRSPEED_M_S, RotorAero
from dynamics.allocation import Allocation
from dynamics.vehicle import load_vehicle
from dynamics.wind import Wind, WindConfig, dryden_parameters
from flightstack.runtime.runner import RunConfig, RunError, physics_nt03, run_closed_loop
from tests.helpers import multirotor_urdf, write
from tests.spread import AERO, aero_config

AERO_KPIS = json.loads(AERO.read_text())

vec3 = st.lists(st.floats(-5, 5), min_size=3, max_size=3).map(np.array)


def _hand_wrench(vehicle, u, v_B, w_B, wind_B):
    """The plugin's per-rotor formulas written out rotor by rotor (independent of RotorAero)."""
    f, tau = np.zeros(3), np.zeros(3)
    for r, ui in zip(vehicle.rotors, u):
        v_a = v_B + np.cross(w_B, r.position_m) - wind_B
        axial = float(v_a @ r.axis)
        scale = min(max(1.0 - abs(axial) / 25.0, 0.0), 1.0)
        thrust = r.thrust_coeff_n_per_hz2 * ui * scale * r.axis
        v_perp = v_a - axial * r.axis
        w_rad = 2 * math.pi * math.sqrt(abs(ui))
        drag = -w_rad * r.rotor_drag_coeff * v_perp
        f += thrust + drag
        tau += np.cross(r.position_m, thrust + drag) + r.torque_coeff_nm_per_hz2 * ui * r.axis
        tau += -w_rad * r.rolling_moment_coeff * v_perp
    return np.concatenate([f, tau])


@pytest.fixture(scope="module")
def hover_u(hr01):
    return Allocation(hr01).hover_u(hr01.mass_kg, 9.81)


def test_the_urdf_coefficients_are_read(hr01):
    assert all(r.rotor_drag_coeff == pytest.approx(8.06428e-05) for r in hr01.rotors)
    assert all(r.rolling_moment_coeff == pytest.approx(1e-06) for r in hr01.rotors)


def test_a_hovering_vehicle_feels_no_aerodynamics(hr01, hover_u):
    aero = RotorAero(hr01)
    z = np.zeros(3)
    np.testing.assert_allclose(
        aero.wrench(hover_u, z, z, z), Allocation(hr01).A @ hover_u, atol=1e-12
    )


@settings(max_examples=50, deadline=None)
@given(v=vec3, w=vec3, wind=vec3)
def test_the_wrench_matches_the_plugin_formulas_rotor_by_rotor(hr01, hover_u, v, w, wind):
    got = RotorAero(hr01).wrench(hover_u, v, w / 5, wind)
    np.testing.assert_allclose(got, _hand_wrench(hr01, hover_u, v, w / 5, wind), atol=1e-12)


def test_translation_gives_the_drag_of_the_formula(tmp_path):
    # flat rotors (axis +z) moving along +x at 2 m/s: each feels -|w| c_d v, the total n times
    flat = load_vehicle(
        write(tmp_path, multirotor_urdf(n=6, alpha_deg=0.0, beta_deg=0.0)), check_actuation=False
    )
    c_d = 8.06428e-05
    flat = dataclasses.replace(
        flat,
        rotors=tuple(dataclasses.replace(r, rotor_drag_coeff=c_d) for r in flat.rotors),
    )
    u = np.full(6, 4000.0)
    got = RotorAero(flat).wrench(u, np.array([2.0, 0, 0]), np.zeros(3), np.zeros(3))
    w_rad = 2 * math.pi * math.sqrt(4000.0)
    assert got[0] == pytest.approx(-6 * w_rad * c_d * 2.0)
    assert got[1] == pytest.approx(0.0, abs=1e-12)
    # drag acts at the rotors, all in the body plane: no pitch moment from it
    assert abs(got[4]) < 1e-12


def test_the_rolling_moment_opposes_the_motion(tmp_path):
    flat = load_vehicle(
        write(tmp_path, multirotor_urdf(n=6, alpha_deg=0.0, beta_deg=0.0)), check_actuation=False
    )
    flat = dataclasses.replace(
        flat,
        rotors=tuple(dataclasses.replace(r, rolling_moment_coeff=1e-6) for r in flat.rotors),
    )
    u = np.full(6, 4000.0)
    base = RotorAero(flat).wrench(u, np.zeros(3), np.zeros(3), np.zeros(3))
    moving = RotorAero(flat).wrench(u, np.array([0.0, 1.5, 0]), np.zeros(3), np.zeros(3))
    d_tau = moving[3:] - base[3:]
    assert d_tau[1] < 0 and abs(d_tau[0]) < 1e-12 and abs(d_tau[2]) < 1e-12


def test_axial_airspeed_scales_thrust_down_to_nothing_at_25_m_s(tmp_path):
    flat = load_vehicle(
        write(tmp_path, multirotor_urdf(n=6, alpha_deg=0.0, beta_deg=0.0)), check_actuation=False
    )
    u = np.full(6, 4000.0)
    aero, z = RotorAero(flat), np.zeros(3)
    full = aero.wrench(u, z, z, z)[2]
    half = aero.wrench(u, np.array([0, 0, ZERO_THRUST_AIRSPEED_M_S / 2]), z, z)[2]
    none = aero.wrench(u, np.array([0, 0, -30.0]), z, z)[2]
    assert half == pytest.approx(full / 2) and none == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(wind=vec3)
def test_wind_is_air_moving_past_a_vehicle_at_rest(hr01, hover_u, wind):
    aero, z = RotorAero(hr01), np.zeros(3)
    np.testing.assert_allclose(aero.wrench(hover_u, z, z, wind), aero.wrench(hover_u, -wind, z, z))


def test_rotor_drag_damps_rotation(hr01, hover_u):
    aero, z = RotorAero(hr01), np.zeros(3)
    still = aero.wrench(hover_u, z, z, z)[3:]
    for w in np.eye(3) * 2.0:
        assert (aero.wrench(hover_u, z, w, z)[3:] - still) @ w < 0


def test_dryden_turbulence_has_the_spec_intensity_and_is_seeded():
    sigma, L = dryden_parameters("moderate", 2.0)
    # MIL-F-8785C at the 10 ft floor: sigma_w = 0.1 W20 (30 kt), sigma_u = sigma_w / 0.185^0.4
    assert sigma[2] == pytest.approx(0.1 * 30 * 0.514444)
    assert sigma[0] == pytest.approx(sigma[2] / (0.177 + 0.000823 * 10) ** 0.4)
    assert L[2] == pytest.approx(10 * 0.3048)
    cfg = WindConfig((3.0, 0.0, 0.0), "moderate")
    draws = []
    for seed in range(6):
        w = Wind(cfg, 1e-2, np.random.default_rng(seed))
        draws.append(np.array([w.step() for _ in range(60_000)]))
    x = np.concatenate(draws)
    # 6 x 600 s over correlation times of 7.7 s (u, v) and 1 s (w): a few per cent of sampling
    # error on a standard deviation; the mean is the mean wind
    np.testing.assert_allclose(x.std(axis=0), sigma, rtol=0.08)
    np.testing.assert_allclose(x.mean(axis=0), [3.0, 0.0, 0.0], atol=0.35)
    a = Wind(cfg, 1e-2, np.random.default_rng(7))
    b = Wind(cfg, 1e-2, np.random.default_rng(7))
    assert all(np.array_equal(a.step(), b.step()) for _ in range(100))
    calm = Wind(WindConfig((1.0, 2.0, 0.0)), 1e-2, np.random.default_rng(0))
    assert np.array_equal(calm.step(), [1.0, 2.0, 0.0])
    assert np.array_equal(calm.steps(3), np.tile([1.0, 2.0, 0.0], (3, 1)))


def test_the_wind_kernel_is_the_filter_recursion_and_steps_is_repeated_step():
    """Wind.steps (one kernel call) against the Dryden filters' state-space recursion written
    out in NumPy from the same discretised systems and the same noise draws; and steps(n) is
    n calls of step(), to the last bit, in any chunking."""
    import math

    cfg = WindConfig((2.0, 1.5, 0.0), "light")
    dt = 2e-3
    w = Wind(cfg, dt, np.random.default_rng(9))
    systems = [[a.copy(), b.copy(), c.copy(), d.copy(), x.copy()] for a, b, c, d, x in w._systems]
    assert sorted(sys_[0].shape[0] for sys_ in systems) == [
        1,
        2,
        2,
    ]  # H_u first, H_v, H_w second order
    rng = np.random.default_rng(9)
    Wind(cfg, dt, rng)  # the same stationary start draws
    got = w.steps(4000)
    want = []
    for _ in range(4000):
        e = rng.standard_normal(3) * math.sqrt(math.pi / dt)
        y = np.empty(3)
        for i, sys_ in enumerate(systems):
            a, b, c, d, x = sys_
            y[i] = (c @ x)[0] + d[0, 0] * e[i]
            sys_[4] = a @ x + b[:, 0] * e[i]
        want.append(w.mean_W + w.R_WT @ y)
    np.testing.assert_allclose(got, np.array(want), rtol=1e-12, atol=1e-12)
    a = Wind(cfg, dt, np.random.default_rng(5))
    b = Wind(cfg, dt, np.random.default_rng(5))
    chunks = np.concatenate([a.steps(7), a.steps(1), a.steps(992)])
    assert np.array_equal(chunks, np.array([b.step() for _ in range(1000)]))


def test_with_every_effect_off_the_physics_flights_are_unchanged():
    """KPIs of physics_nt03 recorded before the aerodynamics, wind and delays existed, on the
    Pinocchio engine (the compiled one agrees to round-off: test_engines), in
    tests/data/aero_kpis.json with a tolerance measured as the golden laws' are
    (python -m tests.spread): the FC's e_a moves by ~1e-9 of itself with its last bits."""
    for controller, rec in AERO_KPIS.items():
        k = run_closed_loop(aero_config(controller)).kpi
        for col, want in rec["kpi"].items():
            assert getattr(k, col) == pytest.approx(want, rel=0, abs=rec["tolerance"][col]), col


def test_aero_and_wind_change_the_physics_flight():
    off = run_closed_loop(physics_nt03("fc", aero=False)).kpi
    on = run_closed_loop(physics_nt03("fc")).kpi
    windy = run_closed_loop(
        dataclasses.replace(physics_nt03("fc"), wind_m_s=(3.0, 0.0, 0.0), duration_s=25.0)
    ).kpi
    # rotor drag at 0.63 m/s (~0.12 N against the circle) is felt; a 3 m/s wind more so
    assert on.ep_norm_m > 2 * off.ep_norm_m
    assert windy.ep_norm_m > on.ep_norm_m


def test_a_delay_is_a_whole_number_of_control_periods_and_acts():
    with pytest.raises(RunError, match="whole number of control periods"):
        RunConfig(control_hz=100.0, delay_ms=5.0)
    with pytest.raises(RunError, match="aero"):
        RunConfig(wind_m_s=(1.0, 0.0, 0.0))
    base = dataclasses.replace(physics_nt03("hc", aero=False), duration_s=12.0)
    plain = run_closed_loop(base)
    late = run_closed_loop(dataclasses.replace(base, delay_ms=30.0))
    # the controller sees the state three periods late: after the climb it lags the climb
    assert late.kpi.ep_norm_m != plain.kpi.ep_norm_m
    cmd = run_closed_loop(dataclasses.replace(base, command_delay_ms=30.0))
    # nothing commanded reaches the rotors for three periods: they start three periods later
    first = lambda r: int(np.argmax(r.p_W[:, 2] > 1e-6))  # noqa: E731
    assert first(cmd) == first(plain) + 3


def test_air_effects_fly_any_fully_actuated_urdf(tmp_path):
    octo = write(tmp_path, multirotor_urdf(n=8, alpha_deg=20.0, beta_deg=5.0))
    cfg = RunConfig(
        controller="hc",
        task="hover",
        duration_s=3.0,
        urdf=str(octo),
        aero=True,
        wind_m_s=(2.0, -1.0, 0.0),
        turbulence="light",
        seed=4,
    )
    vehicle = load_vehicle(octo)
    r = run_closed_loop(cfg, vehicle)
    assert r.diverged is None and r.kpi.ep_norm_m < 0.05
    # the wind pushed the vehicle: a still-air hover of the same vehicle tracks better
    calm = run_closed_loop(
        dataclasses.replace(cfg, wind_m_s=(0.0, 0.0, 0.0), turbulence="none"), vehicle
    )
    assert calm.kpi.ep_norm_m < r.kpi.ep_norm_m
