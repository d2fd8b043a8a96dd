"""Closed-loop flights in process: the claims a control researcher checks first.

Tolerances: 1 cm position RMSE and 0.5 deg attitude error 2 s after a step are the issue's
acceptance figures; the thesis' own numbers (Tables 4.10-4.11) are well inside them.
"""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.control import CONTROLLERS
from flightstack.kpi import attitude_error_rad
from flightstack.runtime.runner import RunConfig, run_closed_loop
from flightstack.tasks import make_task


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize(("task", "duration_s"), [("nt01", 50.0), ("nt02", 20.0)])
def test_ideal_tracking(controller, task, duration_s, hr01):
    r = run_closed_loop(RunConfig(controller=controller, task=task, duration_s=duration_s), hr01)
    assert r.diverged is None
    rm = r.kpi.rmse
    assert max(rm.x_m, rm.y_m, rm.z_m) < 0.01
    ea = np.degrees(attitude_error_rad(r.q_WB, r.q_r))
    steps = list(make_task(task, duration_s).steps.times_s)
    ends = steps[1:] + [duration_s]
    windows = [(ts + 2.0, end) for ts, end in zip(steps, ends) if ts + 2.0 < end] or [
        (2.0, duration_s)
    ]
    assert len(windows) >= (5 if task == "nt01" else 1)
    for lo, hi in windows:
        sel = (r.t_s >= lo) & (r.t_s < hi)
        assert ea[sel].max() < 0.5, f"attitude error {ea[sel].max():.3f} deg in [{lo}, {hi}) s"


def test_integral_action_rejects_a_heavier_plant(hr01):
    cfg = RunConfig(task="nt01", duration_s=60.0, mass_scale=1.2)
    hc = run_closed_loop(cfg, hr01)
    orig = run_closed_loop(
        RunConfig(controller="hc-original", task="nt01", duration_s=60.0, mass_scale=1.2), hr01
    )
    assert hc.kpi.rmse.z_m < 0.01
    # hc-original has no integral: a steady altitude sag of about dm g / k_pp
    late = orig.t_s > 30.0
    sag = float(np.mean(orig.p_r[late, 2] - orig.p_W[late, 2]))
    assert sag > 0.02
    assert orig.kpi.rmse.z_m > 3 * hc.kpi.rmse.z_m


def test_constant_force_is_rejected(hr01):
    r = run_closed_loop(RunConfig(task="nt01", duration_s=20.0, force_n=0.5), hr01)
    assert max(r.kpi.rmse.x_m, r.kpi.rmse.y_m, r.kpi.rmse.z_m) < 0.01


def test_noisy_runs_are_reproducible_bit_for_bit_and_bounded(hr01):
    cfg = RunConfig(controller="hc", task="nt02", duration_s=4.0, noise=True, seed=11)
    a, b = run_closed_loop(cfg, hr01), run_closed_loop(cfg, hr01)
    assert np.array_equal(a.p_W, b.p_W) and np.array_equal(a.u_hz2, b.u_hz2)
    c = run_closed_loop(
        RunConfig(controller="hc", task="nt02", duration_s=4.0, noise=True, seed=12), hr01
    )
    assert not np.array_equal(a.p_W, c.p_W)
    assert a.diverged is None and a.kpi.ep_norm_m < 0.01


def test_divergence_stops_the_run_with_a_message(hr01, tmp_path):
    gains = tmp_path / "bad.toml"
    gains.write_text("[gc]\nk_p1 = [0, 0, 0]\nk_p2 = [0, 0, 0]\nk_p3 = [0, 0, 0]\n")
    r = run_closed_loop(
        RunConfig(
            controller="gc", task="nt01", gains=str(gains), mass_scale=1.5, divergence_bound_m=0.5
        ),
        hr01,
    )
    assert r.diverged and "divergence bound" in r.diverged
    assert len(r.t_s) < 60_000 and r.kpi is not None
