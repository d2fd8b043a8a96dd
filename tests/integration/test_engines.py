"""Both plant engines fly the same flights (the compiled kernels against Pinocchio)."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.control import CONTROLLERS
from flightstack.runtime.runner import RunConfig, run_closed_loop


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_both_engines_fly_nt01_to_the_same_states(controller, hr01):
    """The whole 60 s of NT01 with every controller: the state agrees to 1e-8 all along (the
    same integrator on both sides; the difference is round-off, ~1e-15 per step)."""
    runs = [
        run_closed_loop(RunConfig(controller=controller, engine=engine), hr01)
        for engine in ("pinocchio", "compiled")
    ]
    ref, got = runs
    assert ref.diverged is None and got.diverged is None
    assert len(ref.t_s) == len(got.t_s) == 60_000
    for name in ("p_W", "v_W", "w_B"):
        assert np.max(np.abs(getattr(got, name) - getattr(ref, name))) <= 1e-8, name
    # quaternions up to sign
    dots = np.abs(np.sum(got.q_WB * ref.q_WB, axis=1))
    assert np.max(1.0 - dots) <= 1e-12


def test_the_compiled_engine_with_real_rotors_and_ground(hr01):
    cfg = dict(task="nt03", gains="physics", control_hz=100.0, physics_hz=1000.0,
               saturate=True, motor_lag=True, duration_s=20.0)  # fmt: skip
    ref = run_closed_loop(RunConfig(**cfg), hr01)
    got = run_closed_loop(RunConfig(engine="compiled", **cfg), hr01)
    assert np.max(np.abs(got.p_W - ref.p_W)) <= 1e-8
