"""Effort matching converges for FC and GC from the thesis gains."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flightstack.control.gains import load_gains
from flightstack.runner import RunConfig, run_closed_loop
from flightstack.tune import match_effort

# NT01 through the first yaw step (12 s): long enough for the effort to depend on the gains.
DURATION_S = 13.0


@pytest.mark.parametrize("controller", ["fc", "gc"])
def test_effort_matching_converges(controller, tmp_path):
    res = match_effort(controller, "hc", "nt01", duration_s=DURATION_S)
    assert res.relative_error < 1e-3
    path = tmp_path / "g.toml"
    from flightstack.control.gains import gains_to_toml

    path.write_text(gains_to_toml(res.gains))
    check = run_closed_loop(
        RunConfig(controller=controller, gains=str(path), duration_s=DURATION_S)
    )
    assert check.kpi.u_norm_hz == pytest.approx(res.reference_u_norm_hz, rel=1e-3)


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
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "scale" in proc.stdout and load_gains(out).gc.k_p1 != load_gains("numerical").gc.k_p1
