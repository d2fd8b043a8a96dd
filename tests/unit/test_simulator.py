"""Plant behaviour: motors, ground contact, disturbances, mismatch, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.disturbances import ConstantWrench, PlantMismatch
from dynamics.motors import MotorConfig, Motors
from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State


def test_motor_lag_follows_the_first_order_response(hr01):
    dt = 1e-3
    m = Motors(hr01, MotorConfig(lag=True), dt)
    m.reset(np.zeros(6))
    w_cmd = 50.0
    for _ in range(25):
        m.step(np.full(6, w_cmd**2))
    tau_up = hr01.rotors[0].time_constant_up_s
    np.testing.assert_allclose(m.speed_hz, w_cmd * (1 - math.exp(-0.025 / tau_up)), rtol=1e-9)
    # spinning down uses the (slower) down time constant
    for _ in range(25):
        m.step(np.zeros(6))
    w_after = (
        w_cmd
        * (1 - math.exp(-0.025 / tau_up))
        * math.exp(-0.025 / hr01.rotors[0].time_constant_down_s)
    )
    np.testing.assert_allclose(m.speed_hz, w_after, rtol=1e-9)


def test_saturation_clamps_to_unidirectional_range(hr01):
    m = Motors(hr01, MotorConfig(saturate=True), 1e-3)
    u = m.step(np.array([-100.0, 0.0, 100.0, 108.0**2, 200.0**2, 50.0**2]))
    np.testing.assert_allclose(u, [0, 0, 100, 108**2, 108**2, 2500], rtol=1e-6)
    ideal = Motors(hr01, MotorConfig(), 1e-3)
    assert ideal.step(np.array([-100.0] * 6))[0] == -100.0  # the thesis' ideal actuators


def test_vehicle_rests_on_the_ground_lifts_off_and_lands(hr01):
    sim = Simulator(hr01, SimulatorConfig(ground=True))
    sim.reset(State.at_rest([2.0, 0.0, 0.0]))
    hover = sim.allocation.hover_u(hr01.mass_kg, 9.81)
    for _ in range(500):
        sim.step(0.9 * hover)  # below weight: stays put
    assert sim.on_ground and sim.state.p_W[2] == 0.0
    np.testing.assert_allclose(sim.state.v_W, 0.0)
    for _ in range(1000):
        sim.step(1.1 * hover)  # 10 % over weight: lifts off, a = 0.981 m/s^2
    assert not sim.on_ground
    assert sim.state.p_W[2] == pytest.approx(0.5 * 0.981 * 1.0**2, rel=0.01)
    for _ in range(3000):
        sim.step(0.5 * hover)
    assert sim.on_ground and sim.state.p_W[2] == 0.0
    assert sim.touchdown_speed_m_s is not None and sim.touchdown_speed_m_s > 1.0


def test_ground_blocks_free_fall_but_not_without_ground(hr01):
    for ground, below in ((True, False), (False, True)):
        sim = Simulator(hr01, SimulatorConfig(ground=ground))
        sim.reset(State.at_rest([0.0, 0.0, 0.5]))
        for _ in range(1000):
            sim.step(np.zeros(6))
        assert bool(sim.state.p_W[2] < 0) is below


def test_world_force_disturbance_accelerates_the_hovering_vehicle(hr01):
    sim = Simulator(hr01, SimulatorConfig(disturbance=ConstantWrench.thesis(force_n=0.5)))
    u = sim.allocation.hover_u(hr01.mass_kg, 9.81)
    sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
    for _ in range(1000):
        sim.step(u)
    a = 0.5 / hr01.mass_kg
    np.testing.assert_allclose(sim.state.p_W, [0.5 * a, 0.5 * a, 1.0], atol=1e-9)


def test_body_torque_disturbance_spins_the_vehicle_up(hr01):
    sim = Simulator(
        hr01, SimulatorConfig(g_m_s2=0.0, disturbance=ConstantWrench.thesis(torque_nm=0.75))
    )
    sim.reset(State.at_rest([0.0, 0.0, 1.0]))
    for _ in range(10):
        sim.step(np.zeros(6))
    J = np.array(hr01.inertia_kg_m2)
    w_dot = np.linalg.solve(J, np.full(3, 0.75))
    # 10 ms from rest: the gyroscopic term w x Jw is still second order in t
    np.testing.assert_allclose(sim.state.w_B, w_dot * sim.t_s, rtol=1e-3)


def test_mass_mismatch_is_applied_to_the_plant_only(hr01):
    sim = Simulator(hr01, SimulatorConfig(mismatch=PlantMismatch(mass_scale=1.2)))
    assert sim.vehicle.mass_kg == pytest.approx(3.5)
    u = sim.allocation.hover_u(hr01.mass_kg, 9.81)  # nominal hover
    sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
    for _ in range(1000):
        sim.step(u)
    # thrust = nominal weight, plant 20 % heavier: a = -g (1 - 1/1.2)
    assert sim.state.v_W[2] == pytest.approx(-9.81 * (1 - 1 / 1.2) * 1.0, rel=1e-6)
    with pytest.raises(ValueError, match="mass_scale"):
        PlantMismatch(mass_scale=0.0)


def test_state_conventions(hr01):
    sim = Simulator(hr01)
    q = np.array([math.cos(0.4), 0.0, 0.0, math.sin(0.4)])  # yaw 0.8 rad
    s0 = State(np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.1, 0.2]), q, np.array([0.1, 0.2, 0.3]))
    sim.reset(s0)
    s = sim.state
    np.testing.assert_allclose(s.p_W, s0.p_W)
    np.testing.assert_allclose(s.v_W, s0.v_W, atol=1e-15)
    np.testing.assert_allclose(s.q_WB, q)
    np.testing.assert_allclose(s.w_B, s0.w_B)
    with pytest.raises(ValueError, match="non-finite"):
        sim.reset(State(np.array([np.nan, 0, 0]), np.zeros(3), q, np.zeros(3)))


def test_noise_is_seeded_reproducible_and_has_the_table_variances():
    cfg = NoiseConfig()
    s = State.at_rest([1.0, 2.0, 3.0])
    a = MeasurementNoise(cfg, np.random.default_rng(7))
    b = MeasurementNoise(cfg, np.random.default_rng(7))
    samples = []
    for _ in range(4000):
        x, y = a.apply(s), b.apply(s)
        assert np.array_equal(x.p_W, y.p_W) and np.array_equal(x.q_WB, y.q_WB)
        samples.append(x.p_W - s.p_W)
    var = np.var(np.array(samples), axis=0)
    # 4000 samples: the variance estimate is within ~5 % (1 sigma 2.2 %) of the truth
    np.testing.assert_allclose(var, cfg.p_var_m2, rtol=0.1)
    off = MeasurementNoise(
        NoiseConfig((0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)), np.random.default_rng(0)
    )
    np.testing.assert_allclose(off.apply(s).p_W, s.p_W)
    with pytest.raises(ValueError, match="p_var_m2"):
        NoiseConfig(p_var_m2=(-1.0, 0.0, 0.0))


def test_step_many_is_n_steps_to_the_last_bit(hr01):
    """The vehicle steps a held command over a control period in one kernel call: the same
    numbers as step by step, through lift-off, flight in turbulence and a touchdown."""
    from dynamics.motors import MotorConfig
    from dynamics.wind import WindConfig

    cfg = SimulatorConfig(
        motors=MotorConfig(lag=True, saturate=True), ground=True, aero=True,
        wind=WindConfig((1.0, 0.5, 0.0), "light", altitude_m=2.0), engine="compiled",
    )  # fmt: skip
    sims = [Simulator(hr01, cfg, rng=np.random.default_rng(7)) for _ in range(2)]
    hover = sims[0].allocation.hover_u(hr01.mass_kg, 9.81)
    for sim in sims:
        sim.reset(State.at_rest([0.0, 0.0, 0.0]))
    for u, periods in ((1.3 * hover, 40), (0.5 * hover, 200)):
        for _ in range(periods):
            for _ in range(10):
                sims[0].step(u)
            sims[1].step_many(u, 10)
            a, b = sims[0], sims[1]
            assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v)
            assert np.array_equal(a.motors.speed_hz, b.motors.speed_hz) and a.t_s == b.t_s
            assert a.on_ground == b.on_ground and np.array_equal(a.u_applied_hz2, b.u_applied_hz2)
    assert sims[1].touchdown_speed_m_s == sims[0].touchdown_speed_m_s is not None
    assert sims[1].touchdown_t_s == pytest.approx(sims[0].touchdown_t_s, abs=1e-12)
