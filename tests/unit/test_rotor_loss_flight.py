"""Flying on after a rotor is lost (flightstack/control/rotor_loss.py and the runner's
``rotor_loss="fly-on"``): the thrust axis the five can give, the cascade alone from a level
start, and whole flights where the loss is found, taken over and landed (real actuators:
saturation and motor lag, 100 Hz)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from dynamics.allocation import force_matrix, moment_matrix
from dynamics.failures import RotorFailure
from dynamics.frames import quat_to_rot
from dynamics.motors import MotorConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import default_urdf_path, load_vehicle
from flightstack.control.rotor_loss import RotorLossController, wedge_middle
from flightstack.reference import Reference
from flightstack.runtime.runner import RunConfig, physics_nt03, run_closed_loop

G = 9.80665


@pytest.fixture(scope="module")
def hr01():
    return load_vehicle(default_urdf_path())


@pytest.mark.parametrize("lost", range(6))
def test_the_thrust_axis_is_a_zero_moment_force_of_positive_commands(hr01, lost):
    """The middle of the zero-moment forces: some command with every rotor left positive gives
    it with no moment (ker M holds it), between HR01's two edges (13.2° and 24.6° tilt)."""
    keep = [i for i in range(6) if i != lost]
    F, M = force_matrix(hr01)[:, keep], moment_matrix(hr01)[:, keep]
    d = wedge_middle(F, M)
    N = scipy.linalg.null_space(M)
    # the force directions of ker M form a plane: d is in it, from a positive command
    a, *_ = np.linalg.lstsq(F @ N, d, rcond=None)
    u = N @ a
    assert np.allclose(F @ u, d, atol=1e-9) and np.all(u >= -1e-9)
    assert np.allclose(M @ u, 0.0, atol=1e-9)
    tilt = math.degrees(math.acos(d[2]))
    assert 13.2 < tilt < 24.6


@pytest.mark.parametrize("lost", range(6))
def test_the_cascade_alone_holds_any_single_loss_from_level(hr01, lost):
    """Rotor ``lost`` off from t = 0, the vehicle level and at rest at 2 m: the cascade
    (saturation and motor lag on, 100 Hz) turns it to its new level and holds within 0.2 m
    (measured 0.16 m at most), settled within 2 cm after 13 s, at the thrust axis' tilt."""
    z = np.zeros(3)
    sim = Simulator(hr01, SimulatorConfig(motors=MotorConfig(lag=True, saturate=True),
                                          rotor_failures=(RotorFailure(lost, 0.0),), g_m_s2=G))  # fmt: skip
    sim.reset(State(np.array([0.0, 0.0, 2.0]), z, np.array([1.0, 0, 0, 0]), z),
              u_hz2=sim.allocation.hover_u(hr01.mass_kg, G))  # fmt: skip
    c = RotorLossController(hr01, (lost,), 0.01, G)
    ref = Reference(np.array([0.0, 0.0, 2.0]), z, z, z, np.array([1.0, 0, 0, 0]), z, z, z)
    devs = []
    for k in range(1500):
        u = c.update(0.01 * k, sim.state, ref)
        assert u[lost] == 0.0 and np.all(u >= 0.0)
        for _ in range(10):
            sim.step(u)
        devs.append(float(np.linalg.norm(sim.state.p_W - ref.p_W)))
    assert max(devs) < 0.2 and max(devs[-200:]) < 0.02, (max(devs), max(devs[-200:]))
    R = quat_to_rot(sim.state.q_WB)
    assert math.degrees(math.acos(R[2, 2])) == pytest.approx(c.tilt_deg, abs=0.5)


def test_a_loss_the_others_cannot_hover_is_refused_by_name(hr01):
    with pytest.raises(ValueError, match="without rotor 1, 2 the vehicle cannot hover"):
        RotorLossController(hr01, (0, 1), 0.01, G)


def _flight(controller: str, rotor: int, where: str) -> dict:
    if where == "hover":
        cfg = RunConfig(controller=controller, task="hover", gains="physics", control_hz=100,
                        physics_hz=1000, saturate=True, motor_lag=True, ground=True,
                        rotor_failures=(f"{rotor}@5",), rotor_loss="fly-on", duration_s=14.0)  # fmt: skip
    else:
        cfg = dataclasses.replace(
            physics_nt03(controller, aero=False), saturate=True, motor_lag=True,
            rotor_failures=(f"{rotor}@20",), rotor_loss="fly-on", duration_s=36.0,
        )  # fmt: skip
    return run_closed_loop(cfg).rotor_loss


@pytest.mark.parametrize("rotor", range(1, 7))
@pytest.mark.parametrize("where", ["hover", "mid-circle"])
def test_the_fc_flies_on_after_any_loss_and_lands(rotor, where):
    """The FC flying (at hover at 1 m, or on the circle of physics NT03 at 0.64 m/s), rotor
    ``rotor`` stops: found in 70 ms (the right one), then the cascade brakes, holds for 3 s
    within 0.5 m of its reference (measured: 0.13 m at hover, 0.36 m at most on the circle) and
    lands at <= 1 m/s (measured 0.51-0.94 m/s) with no fall before."""
    r = _flight("fc", rotor, where)
    assert r["detected"]["rotor"] == rotor and r["delay_s"] <= 0.08, r
    assert r["hold_error_max_m"] < 0.5, r
    assert r["touchdown_speed_m_s"] is not None and r["touchdown_speed_m_s"] <= 1.0, r
    assert not r["fell"], r


@pytest.mark.parametrize("controller", ["hc", "gc"])
def test_the_hc_and_gc_fly_on_and_land_where_they_do(controller):
    """Rotor 3 on the circle, the hardest case: the HC and GC hand over a vehicle already turning
    (0.73 m and 1.0 m from the reference at worst, measured), but neither falls, and both land
    at <= 1 m/s."""
    r = _flight(controller, 3, "mid-circle")
    assert r["detected"]["rotor"] == 3 and r["hold_error_max_m"] < 1.2, r
    assert r["touchdown_speed_m_s"] <= 1.0 and not r["fell"], r


@pytest.mark.parametrize("rotor", [1, 4])
def test_on_px4_s_path_px4_removes_the_motor_and_the_cascade_flies_on(rotor):
    """Physics NT03 through PX4's attitude interface (in process), rotor 1 or 4 stopped at 8 s
    (hovering): PX4's failure detector finds it by its ESC's current and removes it from its
    allocation (CA_FAILURE_MODE 1) within 0.2 s; the stack names it from ESC_STATUS at 50 Hz
    within 0.1 s and flies the cascade's attitude and thrust: held within 0.25 m (measured
    0.07 m) and landed at <= 0.7 m/s (measured 0.50 m/s, the descent's speed)."""
    cfg = dataclasses.replace(
        physics_nt03("hc", aero=False), saturate=True, motor_lag=True, setpoint="attitude",
        rotor_failures=(f"{rotor}@8",), rotor_loss="fly-on",
    )  # fmt: skip
    res = run_closed_loop(cfg)
    out = res.rotor_loss
    assert res.diverged is None, res.diverged
    assert out["px4_removed"] == [{"t_s": pytest.approx(8.13, abs=0.07), "motors": [rotor]}], out
    assert out["detected"]["rotor"] == rotor and 0.0 < out["delay_s"] <= 0.1, out
    assert out["hold_error_max_m"] < 0.25 and not out["fell"], out
    assert out["touchdown_speed_m_s"] <= 0.7, out


@pytest.mark.parametrize("rotor", [2, 3])
def test_on_px4_s_path_a_loss_mid_circle_holds_with_the_yaw_given_up(rotor):
    """The campaign's worst PX4-path cases: rotor 2 or 3 stopped mid-circle (0.6 m/s), the
    campaign's row (aero on).  Sent ``F u`` and no yaw feed-forward, PX4's yaw loop fought a
    0.7 rad/s spin and its clipped five-rotor allocation climbed the vehicle 1.2 m (rotor 2;
    0.56 m for rotor 3, measured); sent ``T d_B`` and 0.9 of the yaw rate, it holds within
    0.25 m (measured 0.09 and 0.10 m) and lands at the descent's speed."""
    from flightstack.campaign.plan import rotor_loss_rows

    row = next(r for r in rotor_loss_rows() if r.thesis_key == f"hc/{rotor}/mid-circle/px4")
    out = run_closed_loop(row.config).rotor_loss
    assert out["detected"]["rotor"] == rotor, out
    assert out["hold_error_max_m"] < 0.25 and not out["fell"], out
    assert out["touchdown_speed_m_s"] <= 0.7, out


def test_the_attitude_path_sends_the_cascade_s_force_and_yaw_rate(hr01):
    from flightstack.control.rotor_loss import LandingPlan
    from flightstack.runtime.setpoints import AttitudePath

    ctl = RotorLossController(hr01, (1,), 0.01)
    p = np.array([0.0, 0.0, 2.0])  # level, turning left at 0.5 rad/s
    s = State(p, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]))
    ref = LandingPlan(0.0, p, np.zeros(3)).reference(0.0)
    u = ctl.update(0.0, s, ref)
    sp = AttitudePath(hr01).setpoint(ctl, u, ref)
    # the force along d_B (no moment), not F u; the yaw rate fed forward, in NED (down)
    np.testing.assert_allclose(sp.f_B_n, ctl.f_B_sp)
    assert np.linalg.norm(np.cross(sp.f_B_n, ctl.d_B)) < 1e-9 * np.linalg.norm(sp.f_B_n)
    assert sp.yaw_rate_ned == pytest.approx(-0.9 * 0.5)
    # a controller without one sends none (the mask then ignores it)
    plain = AttitudePath(hr01).setpoint(object(), u, ref)
    assert plain.yaw_rate_ned is None
