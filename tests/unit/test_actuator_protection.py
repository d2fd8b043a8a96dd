"""Actuator protection (SPEC section 14): the bounded allocation, the lag-fit gains, and the
thesis' laws unchanged with protection off."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog

from dynamics.allocation import Allocation, BoundedAllocation
from flightstack.control.gains import (
    LAG_DAMPING,
    PRESETS,
    GCGains,
    fit_gc_for_lag,
    lag_loop_damping,
    lag_time_constant_s,
)
from flightstack.runtime.runner import RunConfig, run_closed_loop
from tests.conftest import DATA
from tests.spread import golden_run


@pytest.fixture(scope="module")
def bounded(hr01):
    return BoundedAllocation(Allocation(hr01), np.array([r.max_u_hz2 for r in hr01.rotors]))


def _wrenches(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        f = rng.normal(size=3) * rng.choice([5.0, 20.0, 60.0]) + np.array([0.0, 0.0, 34.3])
        tau = rng.normal(size=3) * rng.choice([0.3, 3.0, 30.0])
        yield f, tau


def _lp_shares(u_f, u_tau, u_max):
    """(s, r) by two linear programmes (SciPy's HiGHS): max r, then max s at that r."""
    A = np.vstack([np.column_stack([u_f, u_tau]), -np.column_stack([u_f, u_tau])])
    b = np.concatenate([u_max, np.zeros_like(u_max)])
    first = linprog([0.0, -1.0], A_ub=A, b_ub=b, bounds=[(0, 1), (0, 1)], method="highs")
    r = first.x[1]
    second = linprog(
        [-1.0, 0.0], A_ub=A, b_ub=b, bounds=[(0, 1), (r - 1e-9 * max(r, 1e-3), 1)], method="highs"
    )
    return second.x[0], r


def test_a_feasible_wrench_gets_exactly_the_inverse_allocation(bounded):
    A_inv = np.linalg.inv(bounded.alloc.A)
    feasible = 0
    for f, tau in _wrenches(400, 1):
        u = A_inv @ np.concatenate([f, tau])
        if bounded.inside(u):
            feasible += 1
            out = bounded.bound(u, f, tau)
            assert out is u  # untouched: bit for bit
            np.testing.assert_allclose(bounded.alloc.A @ out, np.concatenate([f, tau]), atol=1e-9)
    assert feasible > 40


def test_bounded_commands_meet_the_box_exactly_and_keep_both_directions(bounded):
    infeasible = 0
    for f, tau in _wrenches(400, 2):
        u = bounded.alloc.wrench_to_u(f, tau)
        out = bounded.bound(u, f, tau)
        assert np.all(out >= 0.0) and np.all(out <= bounded.u_max)  # exactly, no tolerance
        if out is u:
            continue
        infeasible += 1
        s, r = bounded.last_shares
        f_a, tau_a = bounded.alloc.u_to_wrench(out)
        # the wrench produced is the demanded one, each part scaled: directions are kept
        np.testing.assert_allclose(f_a, s * f, atol=1e-6 * np.linalg.norm(f))
        np.testing.assert_allclose(tau_a, r * tau, atol=1e-6 * max(np.linalg.norm(tau), 1.0))
    assert infeasible > 100


def test_the_shares_are_the_lexicographic_optimum_of_a_linear_programme(bounded):
    """Torque share first, then force share: cross-checked against SciPy's LP solver."""
    checked = 0
    for f, tau in _wrenches(150, 3):
        u = bounded.alloc.wrench_to_u(f, tau)
        if bounded.bound(u, f, tau) is u:
            continue
        s, r = bounded.last_shares
        u_f = bounded.alloc.A_pinv[:, :3] @ f
        u_tau = bounded.alloc.A_pinv[:, 3:] @ tau
        s_lp, r_lp = _lp_shares(u_f, u_tau, bounded.u_max)
        assert r == pytest.approx(r_lp, abs=1e-8)
        assert s == pytest.approx(s_lp, abs=1e-5)
        checked += 1
    assert checked > 30


def test_torque_is_kept_whole_when_only_the_force_is_out_of_reach(bounded, hr01):
    f = np.array([0.0, 0.0, 6.0 * hr01.mass_kg * 9.81])  # six times the weight: beyond reach
    tau = np.array([0.5, -0.3, 0.2])
    out = bounded.bound(bounded.alloc.wrench_to_u(f, tau), f, tau)
    s, r = bounded.last_shares
    assert r == 1.0 and 0.1 < s < 1.0
    np.testing.assert_allclose(bounded.alloc.M @ out, tau, atol=1e-9)
    assert np.isclose(out, bounded.u_max).any()  # some rotor at full speed


def test_bad_bounds_are_refused(hr01):
    with pytest.raises(ValueError, match="6 positive bounds"):
        BoundedAllocation(Allocation(hr01), np.ones(4))


# --- gains fit for lag ------------------------------------------------------------------------


def test_pole_damping_agrees_with_routh_hurwitz():
    """Stable (damping > 0) exactly when Routh's conditions on
    tau s^4 + s^3 + k_d s^2 + k_p s + k_i hold: k_d > tau k_p and (k_d - tau k_p) k_p > k_i."""
    rng = np.random.default_rng(4)
    for _ in range(400):
        tau = rng.uniform(0.001, 0.05)
        k_p, k_d, k_i = rng.uniform(1, 2000), rng.uniform(0.1, 100), rng.uniform(0.1, 50)
        b1 = k_d - tau * k_p
        routh = b1 > 0 and b1 * k_p > k_i
        z = lag_loop_damping(k_p, k_d, k_i, tau)
        if abs(z) > 1e-6:
            assert (z > 0) == routh, (tau, k_p, k_d, k_i)


def test_the_thesis_gc_attitude_loop_is_unstable_behind_hr01s_lag(hr01):
    """The diagnosis of GC's divergence with motor lag (docs/actuators.md)."""
    tau = lag_time_constant_s(hr01, 1000.0)
    assert tau == pytest.approx(0.0255)
    g = GCGains()
    assert g.k_r2[0] < tau * g.k_r1[0]  # Routh: k_d > tau k_p fails
    assert lag_loop_damping(g.k_r1[0], g.k_r2[0], g.k_r3[0], tau) < 0
    # without the lag (half a control period only) the same loop is stable
    assert lag_loop_damping(g.k_r1[0], g.k_r2[0], g.k_r3[0], 0.0005) > 0


def test_fit_damps_every_axis_and_the_presets_hold_hr01s_fit(hr01):
    for preset, rate in (("numerical", 1000.0), ("physics", 100.0)):
        tau = lag_time_constant_s(hr01, rate)
        fitted = fit_gc_for_lag(PRESETS[preset].gc, tau)
        assert fitted == PRESETS[f"{preset}-lag"].gc
        for p, d, i in (("k_p1", "k_p2", "k_p3"), ("k_r1", "k_r2", "k_r3")):
            for ax in range(3):
                z = lag_loop_damping(
                    getattr(fitted, p)[ax], getattr(fitted, d)[ax], getattr(fitted, i)[ax], tau
                )
                assert z >= LAG_DAMPING - 1e-3
                # the stiffness is never raised, the integral never touched
                assert getattr(fitted, p)[ax] <= getattr(PRESETS[preset].gc, p)[ax]
                assert getattr(fitted, i)[ax] == getattr(PRESETS[preset].gc, i)[ax]
        assert fit_gc_for_lag(fitted, tau) == fitted  # a fit gain set stays as it is


def test_protection_follows_the_actuators_unless_asked():
    assert not RunConfig().protected
    assert RunConfig(saturate=True).protected and RunConfig(motor_lag=True).protected
    assert RunConfig(setpoint="attitude").protected
    assert not RunConfig(saturate=True, motor_lag=True, actuator_protection=False).protected
    assert RunConfig(actuator_protection=True).protected


# --- protection off: the thesis' laws as they were ------------------------------------------


GOLDEN = json.loads((DATA / "laws_golden.json").read_text())


@pytest.mark.parametrize("case", sorted(GOLDEN))
def test_protection_off_flies_the_laws_as_recorded(case):
    """tests/data/laws_golden.json holds rotor commands of each law recorded before actuator
    protection existed (12.5 s of NT01, every 250th cycle, 17 digits).  With protection off
    the same flights give the same numbers, to the tolerance stored beside them: 100 times the
    largest difference seen when the flight's initial state is nudged by a few ulps or when it
    flies on other BLAS kernels and CPU settings (python -m tests.spread).  The steady laws
    stay within ~1e-13 of their largest command; the GC behind saturating, lagging rotors
    amplifies its last bits to ~1e-7."""
    g = GOLDEN[case]
    r = golden_run(g)
    got = r.u_hz2[g["rows"]]
    want = np.array(g["u_hz2"])
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=g["tolerance_u_hz2"])
    np.testing.assert_allclose(r.p_W[-1], g["p_W_end"], rtol=0, atol=g["tolerance_p_m"])


def test_the_golden_tolerances_say_where_they_come_from():
    for case, g in GOLDEN.items():
        assert "nudged" in g["tolerance_from"] and "BLAS" in g["tolerance_from"], case
        # a tolerance that lets a law's change through is no test: the steady laws' are below
        # a billionth of their largest command, the saturating flights' below 1e-4 of it
        largest = np.max(np.abs(g["u_hz2"]))
        assert 0 < g["tolerance_u_hz2"] < (1e-4 if "sat" in case else 1e-9) * largest, case


def test_protection_on_changes_nothing_while_nothing_saturates():
    """NT02 (no attitude steps) never reaches the box: protection on flies the same numbers."""
    off = run_closed_loop(RunConfig(task="nt02", duration_s=10.0, actuator_protection=False))
    on = run_closed_loop(RunConfig(task="nt02", duration_s=10.0, actuator_protection=True))
    assert off.saturated_share == 0.0
    assert np.array_equal(off.u_hz2, on.u_hz2) and np.array_equal(off.p_W, on.p_W)
