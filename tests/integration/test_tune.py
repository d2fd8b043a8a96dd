"""Effort matching from the thesis gains (SPEC: within 0.1 %)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flightstack.campaign.effort import match_effort
from flightstack.control.gains import gains_to_toml, load_gains
from flightstack.runtime.runner import RunConfig, run_closed_loop

# NT01 just past its first yaw step (12 s): before a step every controller spends the hover effort.
DURATION_S = 12.5


@pytest.mark.parametrize("controller", ["fc", "gc"])
def test_effort_matching_converges_from_the_thesis_gains(controller, tmp_path):
    res = match_effort(controller, "hc", "nt01", duration_s=DURATION_S)  # smooth references
    assert res.relative_error < 1e-3
    path = tmp_path / "g.toml"
    path.write_text(gains_to_toml(res.gains))
    check = run_closed_loop(
        RunConfig(
            controller=controller,
            gains=str(path),
            duration_s=DURATION_S,
            reference_derivatives="smooth",
        )
    )
    assert check.kpi.u_norm_hz == pytest.approx(res.reference_u_norm_hz, rel=1e-3)


def test_gc_needs_a_real_search_under_step_references():
    res = match_effort("gc", "hc", "nt01", duration_s=DURATION_S, reference_derivatives="exact")
    assert res.relative_error < 1e-3 and abs(res.scale - 1.0) > 0.5 and res.evaluations > 4


def test_an_unreachable_effort_is_a_clear_error():
    with pytest.raises(RuntimeError, match="cannot match.*fc stays between"):
        match_effort(
            "fc",
            "hc",
            "nt01",
            duration_s=DURATION_S,
            reference_derivatives="exact",
            bracket=(0.5, 2.0),
        )


def test_tune_cli_writes_a_loadable_gains_file(tmp_path):
    out = tmp_path / "gc.toml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightstack",
            "tune",
            "--match-effort",
            "--reference",
            "hc",
            "--controller",
            "gc",
            "--task",
            "nt01",
            "--duration-s",
            str(DURATION_S),
            "--reference-derivatives",
            "exact",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "scale" in proc.stdout and load_gains(out).gc.k_p1 != load_gains("numerical").gc.k_p1
