"""Flights with bounded, lagging rotors: the acceptance of actuator protection (issue: real
actuators).  Tolerance: 2 cm mean ‖e_p‖ on NT01 with saturation and lag for HC and FC is the
issue's figure; every protected flight measured in the campaign stays under 3 mm (report)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from flightstack.campaign.plan import ACTUATOR_GROUP, plan
from flightstack.runtime.offboard import OffboardConfig
from flightstack.runtime.runner import RunConfig, run_closed_loop

BOTH = dict(task="nt01", saturate=True, motor_lag=True)


@pytest.mark.parametrize("controller", ["hc", "fc", "gc"])
def test_protected_controllers_fly_nt01_on_saturating_lagging_rotors(controller, hr01):
    r = run_closed_loop(RunConfig(controller=controller, **BOTH), hr01)
    assert r.config.protected
    assert r.diverged is None
    assert r.kpi.ep_norm_m < 0.02
    assert 0.0 < r.saturated_share < 0.05  # the steps do reach the bounds


def test_unprotected_hc_winds_up_on_the_last_yaw_step(hr01):
    """The diagnosis: with the thesis' law the 48 s yaw step (7° roll, 7° pitch) ends it."""
    r = run_closed_loop(RunConfig(controller="hc", actuator_protection=False, **BOTH), hr01)
    assert r.diverged is not None and 48.0 < r.t_s[-1] < 52.0


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", *args], capture_output=True, text=True, timeout=300
    )


def test_sim_turns_protection_on_with_real_rotors_and_off_on_request():
    common = ("sim", "--controller", "gc", "--saturate", "--motor-lag", "--duration-s", "8")
    on = run(*common, "--json")
    assert on.returncode == 0, on.stderr
    obj = json.loads(on.stdout)
    assert obj["actuator_protection"] is True and obj["diverged"] is None
    off = run(*common, "--actuator-protection", "off")
    assert off.returncode == 1 and "diverged" in off.stderr  # GC's lag instability (4.8 s)
    bad = run(*common, "--actuator-protection", "maybe")
    assert bad.returncode == 2 and "--actuator-protection" in bad.stderr


def test_offboard_and_campaign_options():
    assert OffboardConfig().run_config().protected  # a vehicle's rotors are real
    assert not OffboardConfig(actuator_protection=False).run_config().protected
    runs, index = plan(quick=True, policies=("exact", "numeric"), protection=False)
    by_key = {r.key: r for r in runs}
    actuator = {k for (g, _, _, _), k in index.items() if g == ACTUATOR_GROUP}
    assert {
        k for (g, _, p, _), k in index.items() if g == ACTUATOR_GROUP and p == "numeric"
    } == set()
    for key, run_ in by_key.items():
        if key not in actuator:
            assert run_.config.protected is False, key
    flags = {by_key[k].config.protected for k in actuator}
    assert flags == {True, False}
    # protection asked as the rule sets it is the rule's run (ideal rotors, off): one key
    ideal_off = [
        k
        for (g, row, _, _), k in index.items()
        if g == ACTUATOR_GROUP and row.endswith("/ideal/off")
    ]
    assert ideal_off and all(by_key[k].config.actuator_protection is None for k in ideal_off)
    assert all("actuator_protection" not in k for k in ideal_off)


def test_tune_lag_fit_writes_the_preset_it_documents(tmp_path):
    from flightstack.control.gains import PRESETS, load_gains

    out = tmp_path / "gc_lag.toml"
    proc = run("tune", "--lag-fit", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "attitude x: k_r1 1500 -> 228.215" in proc.stdout and "-0.235 -> 0.500" in proc.stdout
    assert load_gains(out).gc == PRESETS["numerical-lag"].gc
    at_100 = run("tune", "--lag-fit", "--rate-hz", "100", "--gains", "physics",
                 "--out", str(tmp_path / "p.toml"))  # fmt: skip
    assert (
        at_100.returncode == 0 and load_gains(tmp_path / "p.toml").gc == PRESETS["physics-lag"].gc
    )
    bad = run("tune", "--lag-fit", "--controller", "fc")
    assert bad.returncode == 2 and "--lag-fit fits the GC" in bad.stderr
