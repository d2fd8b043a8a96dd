"""``flightstack inspect`` as a user runs it (a real subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.helpers import multirotor_urdf, write


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", *args], capture_output=True, text=True, timeout=120
    )


def test_inspect_json_of_hr01():
    out = run("inspect", "--json")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    expected = {
        "mass_kg",
        "inertia_kg_m2",
        "rotors",
        "F",
        "M",
        "rank_F",
        "rank_M",
        "rank_A",
        "rank_M_Fbar",
        "cond_A",
        "hover_u_hz2",
        "hover_omega_hz",
    }
    assert expected <= set(info)
    assert info["mass_kg"] == 3.5 and info["rank_A"] == 6 and info["rank_M_Fbar"] == 3
    assert info["cond_A"] == pytest.approx(5.00, abs=0.01)
    assert all(abs(u - 4274.3) < 0.05 for u in info["hover_u_hz2"])
    assert all(abs(w - 65.38) < 0.005 for w in info["hover_omega_hz"])
    assert {"name", "position_m", "axis", "turning_direction"} <= set(info["rotors"][0])


def test_inspect_text_of_hr01():
    out = run("inspect")
    assert out.returncode == 0 and "rank [F; M] = 6" in out.stdout and "65.38" in out.stdout


def test_inspect_refuses_a_flat_hexarotor(tmp_path):
    out = run("inspect", str(write(tmp_path, multirotor_urdf(alpha_deg=0, beta_deg=0))))
    assert out.returncode != 0
    assert "under-actuated" in out.stderr and "rank [F; M] = 4 < 6" in out.stderr
    assert "Traceback" not in out.stderr


def test_inspect_refuses_a_malformed_urdf(tmp_path):
    out = run("inspect", str(write(tmp_path, "<robot><link name='a'>")))
    assert out.returncode != 0 and "not well-formed XML" in out.stderr
