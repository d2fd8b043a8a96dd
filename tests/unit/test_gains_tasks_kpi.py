"""Gains presets and files, task references (derivatives, C^3 joins, policies), KPIs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.allocation import Allocation
from dynamics.frames import quat_from_euler_zyx
from flightstack.control.base import ControllerError
from flightstack.control.gains import PRESETS, gains_to_toml, load_gains
from flightstack.kpi import attitude_error_rad, compute_kpis
from flightstack.tasks import ReferenceSampler, Septic, TaskError, make_task, nt03, waypoints

# --- gains -----------------------------------------------------------------------------------


def test_presets_hold_the_thesis_tables():
    hc = PRESETS["numerical"].hc
    assert (hc.k_pp, hc.k_pd, hc.k_ap, hc.k_ad, hc.k_delta, hc.k_q, hc.k_pi) == (
        264,
        25,
        25,
        10,
        6.5,
        200,
        200,
    )
    phys = PRESETS["physics"].hc
    assert (phys.k_pp, phys.k_pd, phys.k_ap, phys.k_ad, phys.k_delta, phys.k_q, phys.k_pi) == (
        20,
        3,
        20,
        1.5,
        2,
        1,
        1,
    )
    assert PRESETS["numerical"].fc.q_diag[6] == pytest.approx(1e5)
    assert PRESETS["physics"].fc.q_diag[6] == pytest.approx(8000)
    assert PRESETS["numerical"].gc.k_r1 == (1500, 1500, 1500)


def test_gains_file_round_trip_and_errors(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(gains_to_toml(PRESETS["physics"]))
    assert load_gains(path) == PRESETS["physics"]
    path.write_text("[hc]\nk_pp = 100\n")
    g = load_gains(path)
    assert g.hc.k_pp == 100 and g.hc.k_pd == 25  # the rest from the numerical base
    path.write_text("[hc]\nk_ppp = 1\n")
    with pytest.raises(ControllerError, match="unknown keys \\['k_ppp'\\]"):
        load_gains(path)
    path.write_text("[gc]\nk_p1 = [1, -2, 3]\n")
    with pytest.raises(ControllerError, match="k_p1 must be non-negative"):
        load_gains(path)
    with pytest.raises(ControllerError, match="neither a preset"):
        load_gains("nonsense")


# --- tasks -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["nt01", "nt02", "nt03"])
def test_position_derivatives_match_finite_differences(name):
    task = make_task(name)
    t = np.linspace(0.3, task.duration_s - 0.3, 400)
    h = 1e-4
    for nu in range(4):
        fd = (task.position(t + h, nu) - task.position(t - h, nu)) / (2 * h)
        np.testing.assert_allclose(task.position(t, nu + 1), fd, atol=2e-5)


def test_the_septic_is_scipy_s_hermite_curve_and_meets_its_ends():
    """Cross-check against an independent implementation (scipy's BPoly.from_derivatives, in
    the Bernstein basis) on uneven segments, every derivative, inside and past the ends; and
    the identity: each breakpoint's four given derivatives are met."""
    from scipy.interpolate import BPoly

    rng = np.random.default_rng(3)
    t = [0.0, 1.5, 4.0, 4.2, 9.0]
    derivs = [[rng.normal(size=3) * s for s in (1.0, 1.0, 3.0, 10.0)] for _ in t]
    curve = Septic(t, derivs)
    ref = [
        BPoly.from_derivatives(t, [[d[k][a] for k in range(4)] for d in derivs]) for a in range(3)
    ]
    tt = np.linspace(-0.5, 9.5, 1001)
    for nu in range(8):
        want = np.column_stack([p(tt, nu) for p in ref])
        np.testing.assert_allclose(curve(tt, nu), want, rtol=0, atol=1e-11 * np.abs(want).max())
    np.testing.assert_array_equal(curve(tt, 8), np.zeros((len(tt), 3)))
    for i, ti in enumerate(t):  # the jerk of the 0.2-s segment: rounding grows as 1 / h^3
        for k in range(4):
            got = curve(np.array([ti]), k)[0]
            np.testing.assert_allclose(got, derivs[i][k], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="must increase"):
        Septic([0.0, 0.0], derivs[:2])
    with pytest.raises(ValueError, match="four derivatives"):
        Septic([0.0, 1.0], [derivs[0], derivs[1][:3]])


def test_nt03_is_c3_at_every_join_and_meets_the_circle():
    task = nt03()
    for tj in (5.0, 10.0, 20.0):
        for nu in range(4):
            left, right = (
                task.position(np.array([tj - 1e-9]), nu),
                task.position(np.array([tj + 1e-9]), nu),
            )
            np.testing.assert_allclose(left, right, atol=1e-6)
    np.testing.assert_allclose(task.position(np.array([20.0]), 0)[0], [2, 0, 2], atol=1e-12)
    np.testing.assert_allclose(task.position(np.array([20.0]), 1)[0], [0, 0.62832, 0], atol=1e-12)
    np.testing.assert_allclose(task.position(np.array([0.0]), 0)[0], [2, 0, 0])
    assert task.ground_start


def test_waypoint_file_is_smoothed_to_c3(tmp_path):
    csv = tmp_path / "wp.csv"
    csv.write_text("t_s,x_m,y_m,z_m,yaw_deg\n0,0,0,1,0\n4,1,0,1.5,30\n8,1,1,1,90\n")
    task = waypoints(csv)
    for tj in (4.0,):
        for nu in range(4):
            np.testing.assert_allclose(
                task.position(np.array([tj - 1e-9]), nu),
                task.position(np.array([tj + 1e-9]), nu),
                atol=1e-6,
            )
    np.testing.assert_allclose(task.position(np.array([8.0]), 0)[0], [1, 1, 1])
    np.testing.assert_allclose(task.position(np.array([0.0, 8.0]), 1), 0.0, atol=1e-12)
    toml = tmp_path / "wp.toml"
    toml.write_text(
        "[[waypoint]]\nt_s = 0\nx_m = 0\ny_m = 0\nz_m = 1\n[[waypoint]]\nt_s = 2\nx_m = 1\ny_m = 0\nz_m = 1\n"
    )
    assert waypoints(toml).duration_s == 2.0
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m,y_m,z_m\n0,0,0,1\n0,1,0,1\n")
    with pytest.raises(TaskError, match="increase strictly"):
        waypoints(bad)
    with pytest.raises(TaskError, match="unknown task"):
        make_task("nt09")


def test_body_rates_of_the_yaw_ramp_and_their_derivative():
    s = ReferenceSampler(make_task("nt02"), "exact").sample(np.linspace(0, 60, 50))
    Om, phi = 0.31416, math.radians(7)
    np.testing.assert_allclose(
        s["w"], np.tile([0, math.sin(phi) * Om, math.cos(phi) * Om], (50, 1)), atol=1e-12
    )
    np.testing.assert_allclose(s["w_dot"], 0.0, atol=1e-12)
    text = ReferenceSampler(make_task("nt02", nt02_attitude="text"), "exact").sample(
        np.array([0.0])
    )
    np.testing.assert_allclose(text["q"][0], quat_from_euler_zyx(np.radians([0, 7, 0])), atol=1e-12)


def test_reference_derivative_policies_on_a_yaw_step():
    task = make_task("nt01")
    dt = 1e-3
    t = 12.0 + np.arange(-10, 10) * dt
    exact = ReferenceSampler(task, "exact", dt).sample(t)
    numeric = ReferenceSampler(task, "numeric", dt).sample(t)
    smooth = ReferenceSampler(task, "smooth", dt, 10.0).sample(t)
    k = int(np.argmin(np.abs(t - 12.0)))
    assert np.abs(exact["w"]).max() < 1e-12  # exact: no impulse
    # numeric: one sample of 45 deg / dt about the body z axis, then zero again
    assert np.linalg.norm(numeric["w"][k]) == pytest.approx(math.radians(45) / dt, rel=1e-9)
    assert np.linalg.norm(numeric["w"][k + 1]) < 1e-9 and np.linalg.norm(numeric["w"][k - 1]) < 1e-9
    # smooth: finite rates, and the filtered attitude starts where the step starts
    assert 0 < np.abs(smooth["w"]).max() < 10.0
    assert attitude_error_rad(smooth["q"][k : k + 1], exact["q"][k - 1 : k])[0] < 1e-6


def test_smooth_policy_rates_are_derivatives_of_the_filtered_attitude():
    task = make_task("nt01")
    s = ReferenceSampler(task, "smooth", 1e-3, 8.0)
    t = np.array([12.05, 12.3, 20.2, 40.4])
    h = 1e-5
    qa, qb = s.sample(t + h)["q"], s.sample(t - h)["q"]
    from tests.unit.test_gains_tasks_kpi import _rate  # noqa: PLC0415 - local helper

    ref = s.sample(t)
    np.testing.assert_allclose(ref["w"], _rate(qb, qa, 2 * h), atol=1e-5)
    wa, wb = s.sample(t + h)["w"], s.sample(t - h)["w"]
    np.testing.assert_allclose(ref["w_dot"], (wa - wb) / (2 * h), atol=1e-3)


def _rate(q0, q1, dt):
    from dynamics.frames import quat_conj, quat_mul

    return np.array([2 * quat_mul(quat_conj(a), b)[1:] / dt for a, b in zip(q0, q1)])


# --- KPIs ------------------------------------------------------------------------------------


def test_level_hover_kpis(hr01):
    u = Allocation(hr01).hover_u(hr01.mass_kg, 9.81)
    n = 10
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    p = np.tile([0.0, 0, 1], (n, 1))
    k = compute_kpis(np.arange(n) * 1e-3, p, q, p, q, np.tile(u, (n, 1)), np.full(6, 108.0**2))
    assert k.u_norm_hz == pytest.approx(102.3, abs=0.05)
    assert k.msi == pytest.approx(0.134, abs=0.0005)
    assert k.omega_norm_rad_s == pytest.approx(65.378 * 2 * math.pi * math.sqrt(6), rel=1e-4)
    assert k.ep_norm_m == 0 and k.ea_deg == 0


def test_attitude_kpis_handle_double_cover_and_yaw_wrap():
    q_r = quat_from_euler_zyx(np.radians([0, 0, 179.0]))
    q = -quat_from_euler_zyx(np.radians([0, 0, -179.0]))  # 2 deg away, other hemisphere
    n = 4
    args = (
        np.arange(n) * 1.0,
        np.zeros((n, 3)),
        np.tile(q, (n, 1)),
        np.zeros((n, 3)),
        np.tile(q_r, (n, 1)),
        np.ones((n, 6)),
        np.ones(6),
    )
    k = compute_kpis(*args)
    assert k.ea_deg == pytest.approx(2.0, abs=1e-9)
    assert k.rmse.yaw_deg == pytest.approx(2.0, abs=1e-9)
    with pytest.raises(ValueError, match="from_s"):
        compute_kpis(*args, from_s=10.0)


def test_compiled_kpis_match_the_numpy_formulas_on_a_flight_and_on_noise():
    """The one-pass kernel against the vector NumPy copy (tests/reference/kpi_numpy.py): a
    recorded-like flight (NT01 reference, noisy states, negative and clipped commands) and
    pure noise with angle errors across the wrap, with and without a KPI window."""
    from flightstack.runtime.runner import RunConfig, run_closed_loop
    from tests.reference.kpi_numpy import compute_kpis as reference

    r = run_closed_loop(RunConfig(duration_s=8.0, noise=True, seed=3))
    rng = np.random.default_rng(4)
    n = 5000
    q = rng.normal(size=(n, 4))
    q_r = rng.normal(size=(n, 4))
    q_r /= np.linalg.norm(q_r, axis=1)[:, None]
    noise = (np.arange(n) * 1e-2, rng.normal(size=(n, 3)), q, rng.normal(size=(n, 3)), q_r,
             rng.normal(0, 3e3, (n, 6)), np.full(6, 1.2e4))  # fmt: skip
    flight = (r.t_s, r.p_W, r.q_WB, r.p_r, r.q_r, r.u_hz2, r.u_max_hz2)
    for args in (flight, noise):
        for from_s in (0.0, 5.0):
            got = compute_kpis(*args, from_s=from_s)
            want = reference(*args, from_s=from_s)
            flat = {**got.as_dict(), **got.as_dict()["rmse"]}
            for name, value in want.items():
                assert flat[name] == pytest.approx(value, rel=1e-11, abs=1e-13), name


def test_a_changed_waypoint_file_is_sampled_again(tmp_path):
    """Runs of one process share sampled references; a waypoint file is keyed by its content,
    so editing it between two runs flies the new path, and the shared arrays are read-only."""
    from flightstack.runtime.runner import RunConfig, _reference, run_closed_loop

    wp = tmp_path / "wp.csv"
    wp.write_text("t_s,x_m,y_m,z_m\n0,0,0,1\n2,0.5,0,1\n")
    first = run_closed_loop(RunConfig(task=str(wp), control_hz=200.0, physics_hz=200.0))
    wp.write_text("t_s,x_m,y_m,z_m\n0,0,0,1\n2,0,0.5,1\n")
    second = run_closed_loop(RunConfig(task=str(wp), control_hz=200.0, physics_hz=200.0))
    assert first.p_r[-1, 0] == pytest.approx(0.5) and first.p_r[-1, 1] == pytest.approx(0.0)
    assert second.p_r[-1, 1] == pytest.approx(0.5) and second.p_r[-1, 0] == pytest.approx(0.0)
    _, table = _reference(str(wp), None, "x0", 0.0, "exact", 200.0, 10.0, 0.0)
    assert table["p"] is _reference(str(wp), None, "x0", 0.0, "exact", 200.0, 10.0, 0.0)[1]["p"]
    with pytest.raises(ValueError, match="read-only"):
        table["p"][0, 0] = 1.0
    second.p_r[0, 0] = 7.0  # a result's arrays are its own
    assert table["p"][0, 0] != 7.0
