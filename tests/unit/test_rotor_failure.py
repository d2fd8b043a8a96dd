"""Rotor failures in the plant (dynamics.failures, dynamics.simulator): the motor's closed-form
spin-down, a stuck rotor's held speed, a damaged rotor's thrust share, both engines agreeing, and
the plant on five rotors hovering still where the rotor-loss analysis says it can."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from dynamics.allocation import force_matrix, moment_matrix
from dynamics.failures import RotorFailure, parse_rotor_failure
from dynamics.frames import quat_from_axis_angle
from dynamics.motors import MotorConfig
from dynamics.rotor_loss import analyse_loss
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import default_urdf_path, load_vehicle

G = 9.80665


@pytest.fixture(scope="module")
def hr01():
    return load_vehicle(default_urdf_path())


def _sim(vehicle, *failures: RotorFailure, lag: bool = False, engine: str = "pinocchio", **kw):
    cfg = SimulatorConfig(
        motors=MotorConfig(lag=lag), engine=engine, rotor_failures=failures, g_m_s2=G, **kw
    )
    sim = Simulator(vehicle, cfg)
    u = sim.allocation.hover_u(vehicle.mass_kg, G)
    sim.reset(State.at_rest([0.0, 0.0, 5.0]), u_hz2=u)
    return sim, u


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("2@5", RotorFailure(1, 5.0, "off")),
        ("1@0.25:off", RotorFailure(0, 0.25, "off")),
        ("6@3:stuck", RotorFailure(5, 3.0, "stuck")),
        ("3@5:0.5", RotorFailure(2, 5.0, "efficiency", 0.5)),
    ],
)
def test_the_text_form(text, want):
    got = parse_rotor_failure(text, 6)
    assert got == want and parse_rotor_failure(got.text(), 6) == got


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("2", "expected N@T"),
        ("x@5", "expected N@T"),
        ("0@5", "no rotor 0"),
        ("7@5", "rotors 1 to 6"),
        ("2@-1", "time >= 0"),
        ("2@5:broken", "unknown kind 'broken'"),
        ("2@5:1.0", "[0, 1)"),
    ],
)
def test_bad_text_is_named(text, says):
    with pytest.raises(ValueError, match=None) as err:
        parse_rotor_failure(text, 6)
    assert says in str(err.value)


def test_a_stopped_rotor_spins_down_with_its_time_constant(hr01):
    """Motor lag on: from the failure the rotor's speed decays as exp(-t / tau_down), the exact
    solution of the first-order lag for a zero command; the others are untouched by it."""
    t_f = 0.2
    sim, u = _sim(hr01, RotorFailure(0, t_f, "off"), lag=True)
    w0 = math.sqrt(u[0])
    tau = hr01.rotors[0].time_constant_down_s
    while sim.t_s < t_f + 0.1 - 1e-12:
        sim.step(u)
        if sim.t_s <= t_f + 1e-12:
            assert sim.motors.speed_hz[0] == pytest.approx(w0, rel=1e-12)
    assert sim.motors.speed_hz[0] == pytest.approx(w0 * math.exp(-0.1 / tau), rel=1e-9)
    assert sim.motors.speed_hz[1:] == pytest.approx(np.sqrt(u[1:]), rel=1e-12)
    assert sim.failures.mask() == 0b1 and sim.failures.began_at[0] == pytest.approx(t_f)


def test_a_stuck_rotor_keeps_its_speed_whatever_it_is_told(hr01):
    sim, u = _sim(hr01, RotorFailure(3, 0.05, "stuck"), lag=True)
    for _ in range(60):
        sim.step(u)
    w_stuck = sim.motors.speed_hz[3]
    more = u * 1.5
    for _ in range(200):
        sim.step(more)
    assert sim.motors.speed_hz[3] == pytest.approx(w_stuck, rel=1e-12)
    assert sim.motors.speed_hz[0] == pytest.approx(math.sqrt(more[0]), rel=1e-3)


@pytest.mark.parametrize("k", [0.0, 0.6])
def test_a_damaged_rotor_loses_its_share_of_thrust_and_torque(hr01, k):
    """From hover, the first step's change of momentum is the lost part of the rotor's wrench:
    (1 - k) A_i u_i, from rest (no Coriolis terms), to the step's order."""
    i = 2
    sim, u = _sim(hr01, RotorFailure(i, 0.0, "efficiency", k), dt_s=1e-5)
    sim.step(u)
    lost = (1 - k) * sim.allocation.A[:, i] * u[i]
    dv = sim.v * 1e5  # body acceleration over the step
    assert dv[:3] * hr01.mass_kg == pytest.approx(-lost[:3], rel=1e-3)
    J = np.array(hr01.inertia_kg_m2)
    assert J @ dv[3:] == pytest.approx(-lost[3:], rel=1e-3)


@pytest.mark.parametrize("failure", ["2@0.3", "5@0.3:stuck", "1@0.3:0.4"])
@pytest.mark.parametrize("aero", [False, True])
def test_both_engines_fly_a_failure_alike(hr01, failure, aero):
    """The Pinocchio engine and the compiled one (the failure through its packed arrays) give
    the same flight to rounding, and no failure acts before its time."""
    f = parse_rotor_failure(failure, 6)
    out = []
    for engine in ("pinocchio", "compiled"):
        sim, u = _sim(hr01, f, lag=True, engine=engine, aero=aero)
        clean, _ = _sim(hr01, lag=True, engine=engine, aero=aero)
        for k in range(600):
            uk = u * (1.0 + 0.2 * (k >= 400))  # a change a stuck rotor does not follow
            sim.step_many(uk, 1) if k % 2 else sim.step(uk)
            clean.step(uk)
            if sim.t_s < 0.3 - 1e-9:
                assert np.array_equal(sim.q, clean.q)
        assert np.linalg.norm(sim.q[:3] - clean.q[:3]) > 1e-3  # it did act
        out.append(sim.q.copy())
    assert out[0] == pytest.approx(out[1], abs=1e-9)


@pytest.mark.parametrize("lost", [0, 3, 4])
def test_on_five_rotors_hr01_hovers_still_where_the_analysis_says(hr01, lost):
    """Rotor ``lost`` off: turned so that the analysis' zero-moment force points up and given
    its hover command, the plant stays put (rotor_loss against the plant's own A)."""
    F, M = force_matrix(hr01), moment_matrix(hr01)
    u_max = np.array([r.max_u_hz2 for r in hr01.rotors])
    case = analyse_loss(F, M, u_max, hr01.mass_kg * G, (lost,))
    u5 = case.hover_u(hr01.mass_kg * G)
    u = np.insert(u5, lost, 1234.0)  # what it is told does not matter: it is off
    d = case.hover.direction_B
    axis = np.cross(d, [0.0, 0.0, 1.0])
    q = quat_from_axis_angle(axis / np.linalg.norm(axis), math.acos(float(d[2])))
    sim = Simulator(hr01, SimulatorConfig(rotor_failures=(RotorFailure(lost, 0.0),), g_m_s2=G))
    sim.reset(State(np.array([0.0, 0.0, 5.0]), np.zeros(3), q, np.zeros(3)))
    for _ in range(1000):
        sim.step(u)
    s = sim.state
    assert np.linalg.norm(s.p_W - [0.0, 0.0, 5.0]) < 1e-6 and np.linalg.norm(s.w_B) < 1e-6
    # and the same command on six rotors does not hover
    sim6 = Simulator(hr01, SimulatorConfig(g_m_s2=G))
    sim6.reset(State(np.array([0.0, 0.0, 5.0]), np.zeros(3), q, np.zeros(3)))
    for _ in range(1000):
        sim6.step(u)
    assert np.linalg.norm(sim6.state.p_W - [0.0, 0.0, 5.0]) > 0.1


def test_an_injected_failure_and_its_clearing(hr01):
    """MAVLink's path: a failure begun now, then cleared (FAILURE_TYPE_OK): the rotor obeys
    again, and a rotor that does not exist is refused by name."""
    sim, u = _sim(hr01, lag=True)
    sim.step(u)
    sim.inject(RotorFailure(1, 99.0, "off"))  # begins now, whatever its t_s
    assert sim.failures.began_at[1] == pytest.approx(sim.t_s)
    for _ in range(100):
        sim.step(u)
    assert sim.motors.speed_hz[1] < 0.5 * math.sqrt(u[1])
    sim.clear_failures()
    for _ in range(300):
        sim.step(u)
    assert sim.motors.speed_hz[1] == pytest.approx(math.sqrt(u[1]), rel=1e-3)
    with pytest.raises(ValueError, match="rotors 1 to 6"):
        sim.inject(RotorFailure(6, 0.0))


def _sim_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", "sim", "--task", "nt01", "--duration-s", "3",
         "--json", *args],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_sim_flies_a_failure_and_names_a_bad_one():
    """``sim --rotor-failure``: the run says which rotor failed, the controller (told nothing)
    flies worse than without it, and a rotor the URDF lacks is an exit 2 that names it."""
    clean = json.loads(_sim_cli().stdout)
    out = _sim_cli("--rotor-failure", "2@1", "--rotor-failure", "5@2:0.5")
    assert out.returncode in (0, 1), out.stderr
    failed = json.loads(out.stdout)
    assert failed["rotor_failures"] == ["2@1:off", "5@2:0.5"]
    assert "rotor_failures" not in clean
    assert failed["kpi"]["ep_norm_m"] > 5 * clean["kpi"]["ep_norm_m"]
    bad = _sim_cli("--rotor-failure", "7@1")
    assert bad.returncode == 2 and "no rotor 7 (the vehicle has rotors 1 to 6)" in bad.stderr
