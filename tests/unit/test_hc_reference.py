"""The product HC (float arithmetic) against the NumPy vector form of the same law."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.simulator import Simulator
from flightstack.control.gains import PRESETS
from flightstack.control.hc import HCOptions, HierarchicalController
from flightstack.tasks import ReferenceSampler, make_task, reference_row
from tests.reference.hc_numpy import ReferenceHC


@pytest.mark.parametrize("variant", ["hc", "hc-revised", "hc-original"])
@pytest.mark.parametrize("w_d_dot", ["filtered", "zero", "analytic"])
@pytest.mark.parametrize("omega_delta", ["plain", "rotated"])
def test_float_and_vector_forms_agree_along_a_flight(hr01, variant, w_d_dot, omega_delta):
    dt = 1e-3
    opts = HCOptions(variant=variant, w_d_dot=w_d_dot, omega_delta=omega_delta)
    fast = HierarchicalController(hr01, PRESETS["numerical"].hc, dt, opts)
    slow = ReferenceHC(hr01, PRESETS["numerical"].hc, dt, opts)
    task = make_task("nt01")
    n = 1500
    t = 11.5 + np.arange(n) * dt  # across the 45 deg yaw step at 12 s
    table = ReferenceSampler(task, "numeric", dt).sample(t)
    sim = Simulator(hr01)
    s0 = task.initial_state
    sim.reset(s0, u_hz2=sim.allocation.hover_u(hr01.mass_kg, 9.81))
    fast.reset(t[0], sim.state, reference_row(table, 0))
    slow.reset(t[0], sim.state, reference_row(table, 0))
    worst = 0.0
    for k in range(n):
        ref = reference_row(table, k)
        state = sim.state
        u_fast = fast.update(t[k], state, ref)
        u_slow = slow.update(t[k], state, ref)
        scale = max(1.0, float(np.abs(u_slow).max()))
        worst = max(worst, float(np.abs(u_fast - u_slow).max()) / scale)
        sim.step(u_fast)
    assert worst < 1e-9
    np.testing.assert_allclose(fast.q_d, slow.q_d, atol=1e-10)
    assert fast.f_c == pytest.approx(slow.f_c, rel=1e-10)
