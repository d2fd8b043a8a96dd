"""One conformance test over every controller, plus the HC's own design properties."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.allocation import Allocation
from dynamics.frames import quat_from_euler_zyx, quat_to_rot
from dynamics.state import State
from flightstack.control import CONTROLLERS, ControllerError, make_controller
from flightstack.control.gains import PRESETS, GainSet, HCGains
from flightstack.reference import Reference
from flightstack.tasks import ReferenceSampler, make_task, reference_row


def hover_ref(p=(0.0, 0.0, 1.0), yaw=0.0) -> Reference:
    z = np.zeros(3)
    return Reference(np.array(p), z, z, z, quat_from_euler_zyx(np.array([0, 0, yaw])), z, z, z)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_at_the_reference_every_controller_commands_the_hover_solution(hr01, name):
    c = make_controller(name, hr01, PRESETS["numerical"], 1e-3)
    ref = hover_ref(yaw=0.7)
    state = State(ref.p_W, np.zeros(3), ref.q_WB, np.zeros(3))
    c.reset(0.0, state, ref)
    u_hover = Allocation(hr01).hover_u(hr01.mass_kg, 9.81)
    for k in range(50):
        u = c.update(k * 1e-3, state, ref)
        assert u.shape == (6,)
        np.testing.assert_allclose(u, u_hover, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_pushes_back_against_a_position_error(hr01, name):
    c = make_controller(name, hr01, PRESETS["numerical"], 1e-3)
    ref = hover_ref()
    state = State(ref.p_W + np.array([0.1, -0.1, 0.1]), np.zeros(3), ref.q_WB, np.zeros(3))
    c.reset(0.0, state, ref)
    alloc = Allocation(hr01)
    for k in range(20):
        u = c.update(k * 1e-3, state, ref)
    if hasattr(c, "q_d"):
        # the HC's body force stays along d*: it answers by turning q_d and changing f_c
        f_W = quat_to_rot(c.q_d) @ np.array([0.0, 0.0, c.f_c])
    else:
        f_W = quat_to_rot(state.q_WB) @ (alloc.F @ u)
    f_W = f_W - np.array([0, 0, hr01.mass_kg * 9.81])
    assert f_W[0] < 0 and f_W[1] > 0 and f_W[2] < 0


def test_unknown_options_and_controllers_are_refused(hr01):
    g = PRESETS["numerical"]
    with pytest.raises(ControllerError, match="unknown controller"):
        make_controller("pid", hr01, g, 1e-3)
    with pytest.raises(ControllerError, match="unknown options"):
        make_controller("gc", hr01, g, 1e-3, schedule=True)
    with pytest.raises(ControllerError, match="w_d_dot must be one of"):
        make_controller("hc", hr01, g, 1e-3, w_d_dot="raw")


def test_gain_condition_with_the_integral_is_checked(hr01):
    bad = GainSet(hc=HCGains(k_pp=10, k_pd=1, k_pi=100))
    with pytest.raises(ControllerError, match=r"k_pd\*k_pp > m\*k_pi"):
        make_controller("hc", hr01, bad, 1e-3)
    make_controller("hc-revised", hr01, bad, 1e-3)  # no integral: no condition


@pytest.mark.parametrize("variant", ["hc", "hc-revised", "hc-original"])
def test_force_mismatch_decays_at_rate_k_delta_with_an_ideal_attitude_loop(hr01, variant):
    """With q = q_d the design gives f_Delta' = -k_Delta f_Delta (thesis eq. 3.32-3.33)."""
    dt = 1e-4
    c = make_controller(variant, hr01, PRESETS["numerical"], dt)
    ref = hover_ref()
    m = hr01.mass_kg
    q0 = quat_from_euler_zyx(np.radians([6.0, -4.0, 0.0]))
    p, v = ref.p_W + np.array([0.05, -0.02, 0.03]), np.array([0.1, 0.0, -0.05])
    c.reset(0.0, State(p, v, q0, np.zeros(3)), ref)
    norms = []
    for k in range(int(0.5 / dt)):
        q_d = c.q_d.copy()
        f_c = c.f_c
        c.update(k * dt, State(p, v, q_d, np.zeros(3)), ref)
        norms.append(np.linalg.norm(c.last["f_delta"]))
        d_star = np.array([0.0, 0.0, 1.0])
        acc = quat_to_rot(q_d) @ d_star * f_c / m - np.array([0, 0, 9.81])
        p, v = p + dt * v, v + dt * acc
    norms = np.array(norms)
    t = np.arange(len(norms)) * dt
    assert norms[0] > 0.5  # a real mismatch to start with
    slope = np.polyfit(t, np.log(norms), 1)[0]
    assert slope == pytest.approx(-6.5, rel=0.02)


def test_fc_lqr_gain_is_stabilizing_and_scheduling_changes_it(hr01):
    from flightstack.control.fc import lqr_gain

    J = np.array(hr01.inertia_kg_m2)
    K = lqr_gain(hr01.mass_kg, J, PRESETS["numerical"].fc)
    A = np.zeros((12, 12))
    A[0:3, 3:6] = A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 6))
    B[3:6, 0:3] = np.eye(3) / hr01.mass_kg
    B[9:12, 3:6] = np.linalg.inv(J)
    assert np.max(np.linalg.eigvals(A - B @ K).real) < 0
    c = make_controller("fc", hr01, PRESETS["numerical"], 1e-3, schedule=True)
    ref = reference_row(ReferenceSampler(make_task("nt01"), "exact").sample(np.array([0.0])), 0)
    c.reset(0.0, State(ref.p_W, ref.v_W, ref.q_WB, np.zeros(3)), ref)
    c.update(0.0, State(ref.p_W, ref.v_W, ref.q_WB, np.zeros(3)), ref)
    assert not np.allclose(c.K, K)


def test_hc_applies_the_f_c_floor_and_counts_it(hr01, caplog):
    c = make_controller("hc-revised", hr01, PRESETS["numerical"], 1e-3)
    ref = hover_ref()
    # far above the reference and climbing: the loop wants less than the floor
    state = State(ref.p_W + np.array([0, 0, 3.0]), np.array([0, 0, 5.0]), ref.q_WB, np.zeros(3))
    c.reset(0.0, state, ref)
    with caplog.at_level("WARNING"):
        for k in range(200):
            c.update(k * 1e-3, state, ref)
    assert c.floor_hits > 0 and c.f_c == pytest.approx(c.f_c_floor_n)
    assert "f_c floor" in caplog.text
