"""Pinocchio free-flyer dynamics against an independent Newton-Euler, and physical invariants."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dynamics import integrate as integ
from dynamics.frames import quat_to_rot, xyzw_to_wxyz
from dynamics.rigid_body import RigidBody
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State


def newton_euler(m, J, q_xyzw, v_B, w_B, f_B, tau_B, g_W):
    """d/dt of the body twist for a rigid body with CoM at the origin (written independently)."""
    R = quat_to_rot(xyzw_to_wxyz(q_xyzw))
    dv = f_B / m + R.T @ g_W - np.cross(w_B, v_B)
    dw = np.linalg.solve(J, tau_B - np.cross(w_B, J @ w_B))
    return np.r_[dv, dw]


def test_aba_matches_newton_euler_for_random_states(hr01):
    rb = RigidBody(hr01)
    J = np.array(hr01.inertia_kg_m2)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = pin.randomConfiguration(rb.model, -np.ones(7), np.ones(7))
        q[3:] /= np.linalg.norm(q[3:])
        v = rng.normal(size=6) * 3
        wrench = rng.normal(size=6) * 20
        a = rb.acceleration(q, v, wrench)
        ref = newton_euler(
            hr01.mass_kg, J, q[3:], v[:3], v[3:], wrench[:3], wrench[3:], np.array([0, 0, -9.81])
        )
        np.testing.assert_allclose(a, ref, atol=1e-10)


def test_generalized_force_equals_external_force_on_the_free_flyer(hr01):
    rb = RigidBody(hr01)
    rng = np.random.default_rng(1)
    q = pin.randomConfiguration(rb.model, -np.ones(7), np.ones(7))
    v, wrench = rng.normal(size=6), rng.normal(size=6)
    fext = pin.StdVec_Force()
    fext.append(pin.Force.Zero())
    fext.append(pin.Force(wrench))
    a_fext = pin.aba(rb.model, rb.data, q, v, np.zeros(6), fext).copy()
    np.testing.assert_allclose(rb.acceleration(q, v, wrench), a_fext, atol=1e-12)


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit"])
def test_hover_is_an_equilibrium(hr01, integrator):
    sim = Simulator(hr01, SimulatorConfig(integrator=integrator))
    u = sim.allocation.hover_u(hr01.mass_kg, 9.81)
    p0 = np.array([1.0, -2.0, 3.0])
    sim.reset(State.at_rest(p0), u_hz2=u)
    for _ in range(10_000):
        sim.step(u)
    assert np.linalg.norm(sim.state.p_W - p0) < 1e-9


def test_free_fall_matches_the_closed_form(hr01):
    sim = Simulator(hr01)
    v0 = np.array([1.0, 0.5, 2.0])
    sim.reset(
        State(
            np.zeros(3),
            v0,
            np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2]),
            np.zeros(3),
        )
    )
    for _ in range(2000):
        sim.step(np.zeros(6))
    t = sim.t_s
    np.testing.assert_allclose(
        sim.state.p_W, v0 * t + 0.5 * np.array([0, 0, -9.81]) * t**2, atol=1e-10
    )
    np.testing.assert_allclose(sim.state.v_W, v0 + np.array([0, 0, -9.81]) * t, atol=1e-10)


def _tumble(rb, J, step, seconds=10.0, dt=1e-3):
    q = pin.neutral(rb.model)
    v = np.array([0.3, -0.2, 0.1, 1.0, -2.0, 1.5])
    zero = np.zeros(6)

    def momentum(q_, v_):
        return quat_to_rot(xyzw_to_wxyz(q_[3:])) @ (J @ v_[3:])

    E0, L0 = 0.5 * v[3:] @ J @ v[3:], momentum(q, v)
    for _ in range(int(round(seconds / dt))):
        q, v = step(q, v, dt, lambda a, b: rb.acceleration(a, b, zero), rb.integrate)
    E = 0.5 * v[3:] @ J @ v[3:]
    return abs(E - E0) / E0, np.linalg.norm(momentum(q, v) - L0) / np.linalg.norm(L0)


def _naive_tangent_rk4(q, v, dt, accel, integrate):
    """RK4 in the tangent space without the Lie-bracket terms (for comparison only)."""
    h = dt / 2
    a1 = accel(q, v)
    v2 = v + h * a1
    a2 = accel(integrate(q, h * v), v2)
    v3 = v + h * a2
    a3 = accel(integrate(q, h * v2), v3)
    v4 = v + dt * a3
    a4 = accel(integrate(q, dt * v3), v4)
    return integrate(q, dt / 6 * (v + 2 * v2 + 2 * v3 + v4)), v + dt / 6 * (
        a1 + 2 * a2 + 2 * a3 + a4
    )


def test_torque_free_tumbling_keeps_energy_and_angular_momentum(hr01):
    rb = RigidBody(hr01, g_m_s2=0.0)
    J = np.array(hr01.inertia_kg_m2)
    dE, dL = _tumble(rb, J, integ.rk4_step)
    assert dE < 1e-8 and dL < 1e-8
    # the bracket terms matter: without them the momentum drifts by orders of magnitude more
    _, dL_naive = _tumble(rb, J, _naive_tangent_rk4)
    assert dL_naive > 100 * max(dL, 1e-12)
    # symplectic Euler is first order: bounded but visibly worse
    dE_si, _ = _tumble(rb, J, integ.semi_implicit_step, seconds=2.0)
    assert 1e-6 < dE_si < 1e-1


def test_rk4_is_fourth_order(hr01):
    """Halving dt cuts the state error of a fast tumble under gravity by ~16 (order 4)."""
    rb = RigidBody(hr01, g_m_s2=9.81)

    def final(dt):
        q = pin.neutral(rb.model)
        v = np.array([0.5, -0.2, 0.1, 3.0, -4.0, 2.5])
        for _ in range(int(round(0.4 / dt))):
            q, v = integ.rk4_step(
                q, v, dt, lambda a, b: rb.acceleration(a, b, np.zeros(6)), rb.integrate
            )
        return q, v

    q_ref, v_ref = final(1e-3 / 8)
    errs = []
    for dt in (1e-2, 5e-3):
        q, v = final(dt)
        errs.append(np.linalg.norm(pin.difference(rb.model, q_ref, q)) + np.linalg.norm(v - v_ref))
    assert errs[0] / errs[1] > 12.0


def test_unknown_integrator_is_refused():
    with pytest.raises(ValueError, match="rk4"):
        SimulatorConfig(integrator="euler")
