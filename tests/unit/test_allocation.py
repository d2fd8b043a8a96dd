"""Allocation identities of SPEC section 3 and HR01's fixed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynamics.allocation import Allocation, actuation_report, null_space, u_to_speed_hz
from dynamics.vehicle import load_vehicle
from tests.helpers import multirotor_urdf, write


@pytest.fixture(scope="module")
def alloc(hr01):
    return Allocation(hr01)


def test_hover_solution_of_hr01(alloc, hr01):
    u = alloc.hover_u(hr01.mass_kg, 9.81)
    np.testing.assert_allclose(u, 4274.3, atol=0.05)
    np.testing.assert_allclose(u_to_speed_hz(u), 65.38, atol=0.005)


def test_ranks_and_conditioning_of_both_spin_pairings(hr01):
    r = actuation_report(hr01)
    assert (r.rank_F, r.rank_M, r.rank_A, r.rank_M_Fbar) == (3, 3, 6, 3)
    assert r.cond_A == pytest.approx(5.00, abs=0.01)
    assert actuation_report(hr01.with_turning_directions_flipped()).cond_A == pytest.approx(
        7.20, abs=0.01
    )


def test_generalized_pseudo_inverse_identities(alloc):
    assert np.abs(alloc.F @ alloc.M_K_pinv).max() < 1e-12  # F M_K^+ = 0 (eq. 3.14)
    np.testing.assert_allclose(alloc.M @ alloc.M_K_pinv, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(alloc.F @ alloc.F_bar, 0.0, atol=1e-12)
    # with K = I (plain pseudo-inverse) eq. 3.14 is false
    assert np.linalg.norm(alloc.F @ np.linalg.pinv(alloc.M)) == pytest.approx(0.76, abs=0.01)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_u_bar_has_zero_moment_and_unit_force_along_d_star(alloc, d):
    d_star = np.array(d) / np.linalg.norm(d)
    ub = alloc.u_bar(d_star)
    np.testing.assert_allclose(alloc.M @ ub, 0.0, atol=1e-12)
    np.testing.assert_allclose(alloc.F @ ub, d_star, atol=1e-12)


def test_hierarchical_law_equals_the_wrench_inverse(alloc):
    rng = np.random.default_rng(3)
    d_star = rng.normal(size=3)
    d_star /= np.linalg.norm(d_star)
    tau_r, f_c = rng.normal(size=3), 30.0
    u = alloc.M_K_pinv @ tau_r + alloc.u_bar(d_star) * f_c
    np.testing.assert_allclose(u, np.linalg.solve(alloc.A, np.r_[d_star * f_c, tau_r]), rtol=1e-10)


def test_wrench_round_trip_and_independent_matrix(alloc, hr01):
    # independent build of A from the rotor frames
    cols = []
    for r in hr01.rotors:
        z = r.R_BP @ np.array([0.0, 0.0, 1.0])
        cols.append(
            np.r_[0.0015 * z, 0.0015 * np.cross(r.position_m, z) + r.torque_coeff_nm_per_hz2 * z]
        )
    np.testing.assert_allclose(alloc.A, np.array(cols).T, rtol=1e-6, atol=1e-12)
    w = np.array([1.0, -2.0, 30.0, 0.1, 0.2, -0.3])
    f, t = alloc.u_to_wrench(alloc.wrench_to_u(w[:3], w[3:]))
    np.testing.assert_allclose(np.r_[f, t], w, atol=1e-10)


def test_octorotor_allocation_identities(tmp_path):
    a = Allocation(load_vehicle(write(tmp_path, multirotor_urdf(n=8))))
    assert a.F_bar.shape == (8, 5)
    np.testing.assert_allclose(a.F @ a.M_K_pinv, 0.0, atol=1e-12)
    np.testing.assert_allclose(a.M @ a.M_K_pinv, np.eye(3), atol=1e-12)
    ub = a.u_bar(np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(a.A @ ub, [0, 0, 1, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("controller", ["hc", "fc", "gc"])
def test_one_run_builds_one_allocation_shared_by_plant_and_controller(
    controller, monkeypatch, hr01
):
    from dynamics import allocation as allocation_module
    from flightstack.runtime.runner import RunConfig, run_closed_loop

    built = []
    original = allocation_module.Allocation.__init__

    def counting(self, vehicle):
        built.append(vehicle)
        original(self, vehicle)

    monkeypatch.setattr(allocation_module.Allocation, "__init__", counting)
    result = run_closed_loop(RunConfig(controller=controller, task="hover", duration_s=0.01), hr01)
    assert result.kpi is not None and len(built) == 1


def test_an_allocation_of_another_vehicle_is_refused(hr01, tmp_path):
    from dynamics.allocation import shared_allocation

    other = load_vehicle(write(tmp_path, multirotor_urdf(n=8)))
    alloc = Allocation(hr01)
    assert shared_allocation(hr01, alloc) is alloc
    with pytest.raises(ValueError, match="built for"):
        shared_allocation(other, alloc)


def test_the_null_space_is_scipy_s_and_a_kernel():
    """Cross-check against scipy.linalg.null_space (the same rule; its basis may differ by a
    rotation where the kernel has more than one dimension, so the projectors are compared),
    and the identities: A N = 0, N^T N = I, dim = columns - rank."""
    import scipy.linalg

    rng = np.random.default_rng(7)
    rank2 = rng.normal(size=(4, 2)) @ rng.normal(size=(2, 6))
    for a in (rng.normal(size=(3, 6)), rank2, np.eye(4), np.zeros((2, 3))):
        n, ref = null_space(a), scipy.linalg.null_space(a)
        assert n.shape == ref.shape
        np.testing.assert_allclose(n @ n.T, ref @ ref.T, atol=1e-12)
        np.testing.assert_allclose(a @ n, 0.0, atol=1e-12)
        np.testing.assert_allclose(n.T @ n, np.eye(n.shape[1]), atol=1e-12)
