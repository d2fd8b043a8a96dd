"""``flightstack sim`` as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", *args], capture_output=True, text=True, timeout=300
    )


def test_sim_json_plot_and_csv(tmp_path):
    png, csv = tmp_path / "f.png", tmp_path / "r.csv"
    out = run(
        "sim",
        "--controller",
        "fc",
        "--task",
        "nt02",
        "--duration-s",
        "2",
        "--json",
        "--plot",
        str(png),
        "--csv",
        str(csv),
    )
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    assert obj["controller"] == "fc" and obj["task"] == "nt02"
    assert set(obj["kpi"]) == {
        "u_norm_hz",
        "omega_norm_rad_s",
        "ep_norm_m",
        "ea_deg",
        "msi",
        "rmse",
    }
    assert set(obj["kpi"]["rmse"]) == {"x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"}
    assert abs(obj["sim_s"] - 2.0) < 1e-9 and obj["wall_s"] > 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("t_s,p_x_m") and len(lines) == 2001


def test_sim_table_and_divergence_exit(tmp_path):
    out = run("sim", "--controller", "hc", "--task", "hover", "--duration-s", "1")
    assert out.returncode == 0 and "RMSE" in out.stdout and "real time" in out.stdout
    gains = tmp_path / "g.toml"
    gains.write_text("[gc]\nk_p1 = [0, 0, 0]\nk_p2 = [0, 0, 0]\nk_p3 = [0, 0, 0]\n")
    csv = tmp_path / "partial.csv"
    out = run(
        "sim",
        "--controller",
        "gc",
        "--task",
        "nt01",
        "--gains",
        str(gains),
        "--mass-scale",
        "1.5",
        "--csv",
        str(csv),
    )
    assert out.returncode == 1 and "diverged" in out.stderr
    assert csv.exists() and len(csv.read_text().splitlines()) > 10  # what it had is kept


def test_sim_bad_input_is_a_clear_error(tmp_path):
    out = run("sim", "--task", "nowhere")
    assert out.returncode == 2 and "unknown task" in out.stderr and "Traceback" not in out.stderr
    out = run("sim", "--control-hz", "1000", "--physics-hz", "1500", "--duration-s", "1")
    assert out.returncode == 2 and "integer multiple" in out.stderr
