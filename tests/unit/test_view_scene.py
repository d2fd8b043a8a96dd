"""The replay's scene (meshcat commands), for HR01 and for other URDFs."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.vehicle import load_vehicle
from flightstack.view import Flight, FlightError, read_flight
from flightstack.view.scene import FPS, flight_scene, rotor_scales
from tests.helpers import multirotor_urdf, write


def _flight(n_rotors: int, u_max: np.ndarray, seconds: float = 2.0) -> Flight:
    t = np.arange(0.0, seconds, 0.01)
    p = np.column_stack([np.cos(t), np.sin(t), 1.0 + 0.1 * t])
    q = np.column_stack([np.cos(t / 2), np.zeros_like(t), np.zeros_like(t), np.sin(t / 2)])
    u = np.outer(np.linspace(0.2, 1.2, len(t)), u_max)  # reaches the bound half-way
    return Flight(t, p, q, p + 0.01, u, "test")


def _by_type(commands, kind):
    return [c for c in commands if c["type"] == kind]


@pytest.mark.parametrize("n_rotors", [6, 8, 12])
def test_scene_of_any_multirotor_urdf(tmp_path, n_rotors):
    urdf = write(tmp_path, multirotor_urdf(n=n_rotors, alpha_deg=20.0))
    vehicle = load_vehicle(urdf)
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
    commands = flight_scene(_flight(n_rotors, u_max), vehicle, urdf)
    paths = {c["path"] for c in _by_type(commands, "set_object")}
    assert {f"/meshcat/hr01/thrust/{i}/shaft" for i in range(n_rotors)} <= paths
    assert {"/meshcat/paths/reference", "/meshcat/paths/flown"} <= paths
    (anim,) = _by_type(commands, "set_animation")
    tracks = {a["path"]: a["clip"]["tracks"] for a in anim["animations"]}
    body = {t["name"]: t for t in tracks["/meshcat/hr01"]}
    assert len(body[".position"]["keys"]) == int(1.99 / (1 / FPS)) + 1
    assert len([p for p in tracks if "/thrust/" in p]) == n_rotors


def test_hr01_visuals_and_the_animation_follow_the_flight(hr01, hr01_path):
    u_max = np.array([r.max_u_hz2 for r in hr01.rotors])
    flight = _flight(6, u_max)
    commands = flight_scene(flight, hr01, hr01_path)
    visuals = [c for c in _by_type(commands, "set_object") if "/visuals/" in c["path"]]
    assert len(visuals) == 19  # hub, six arms, six rotors of two parts each (urdf/hr01.urdf)
    (anim,) = _by_type(commands, "set_animation")
    tracks = {a["path"]: {t["name"]: t for t in a["clip"]["tracks"]} for a in anim["animations"]}
    pos = tracks["/meshcat/hr01"][".position"]["keys"]
    # frame k at time k / FPS shows the sample of that time
    k = 45
    i = int(np.searchsorted(flight.t_s, k / FPS - 1e-9))
    assert pos[k]["time"] == k and np.allclose(pos[k]["value"], flight.p_W[i])
    quat = tracks["/meshcat/hr01"][".quaternion"]["keys"][k]["value"]  # three.js: x, y, z, w
    assert np.allclose(np.abs(quat), np.abs(flight.q_WB[i][[1, 2, 3, 0]]), atol=1e-9)
    marks = tracks["/meshcat/hr01/saturated/0"][".scale"]["keys"]
    assert marks[0]["value"][0] < 0.01 and marks[-1]["value"][0] == 1.0  # on the bound at the end


def test_rotor_scales_and_bounds():
    u_max = np.array([100.0, 100.0, 100.0])
    lengths, bound = rotor_scales(np.array([0.0, 50.0, 150.0]), u_max)
    assert bound == [True, False, True]
    assert lengths[1] == pytest.approx(0.175) and lengths[2] == pytest.approx(0.35)


def test_reading_a_flight_names_the_problem(tmp_path):
    with pytest.raises(FlightError, match="no such file"):
        read_flight(tmp_path / "missing.csv")
    (tmp_path / "x.bin").write_bytes(b"\0")
    with pytest.raises(FlightError, match="expected a .csv"):
        read_flight(tmp_path / "x.bin")
    (tmp_path / "empty.tlog").write_bytes(b"")
    with pytest.raises(FlightError, match="no ODOMETRY"):
        read_flight(tmp_path / "empty.tlog")


def test_a_failed_rotor_is_marked_from_its_failure_on(hr01, hr01_path):
    u_max = np.array([r.max_u_hz2 for r in hr01.rotors])
    flight = _flight(6, u_max)
    plain = flight_scene(flight, hr01, hr01_path)
    assert not any("/stopped/" in c["path"] for c in _by_type(plain, "set_object"))
    failed = np.zeros((len(flight.t_s), 6), dtype=bool)
    failed[flight.t_s >= 1.0, 1] = True  # rotor 2 from 1 s on
    flight.failed = failed
    assert flight.failure_onsets() == [(1, pytest.approx(1.0))]
    commands = flight_scene(flight, hr01, hr01_path)
    discs = {c["path"] for c in _by_type(commands, "set_object") if "/stopped/" in c["path"]}
    assert len(discs) == 12  # a disc and a rim per rotor
    (anim,) = _by_type(commands, "set_animation")
    tracks = {a["path"]: {t["name"]: t for t in a["clip"]["tracks"]} for a in anim["animations"]}
    for i in range(6):
        keys = tracks[f"/meshcat/hr01/stopped/{i}"][".scale"]["keys"]
        shown = [k["time"] for k in keys if k["value"][0] == 1.0]
        if i == 1:  # frame k is the sample at k / FPS: shown from 1 s on, hidden before
            assert shown == list(range(FPS, len(keys))), shown
        else:
            assert shown == []


def test_sim_csv_carries_the_failed_rotors_to_the_replay(tmp_path):
    import subprocess
    import sys

    csv, html = tmp_path / "r.csv", tmp_path / "r.html"
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "sim", "--task", "nt01", "--duration-s", "2",
         "--rotor-failure", "3@1.2", "--csv", str(csv)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr  # the flight may leave its bounds
    header = csv.read_text().splitlines()[0].split(",")
    assert [c for c in header if c.endswith("_failed")] == [f"rotor{i}_failed" for i in range(1, 7)]
    flight = read_flight(csv)
    assert flight.failure_onsets() == [(2, pytest.approx(1.2, abs=0.01))]
    replay = subprocess.run(
        [sys.executable, "-m", "flightstack", "replay", str(csv), "--out", str(html)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert "rotor 3 failed at 1.20 s" in html.read_text()
