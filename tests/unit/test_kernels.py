"""The compiled plant kernels against Pinocchio, the reference engine."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dynamics import kernels
from dynamics.integrate import rk4_step, semi_implicit_step
from dynamics.rigid_body import RigidBody
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State


@pytest.fixture(scope="module")
def body(hr01):
    # a constant world force folded into gravity, and a full inertia (off-diagonal terms)
    rb = RigidBody(hr01, 9.81, np.array([0.3, -0.2, 0.1]))
    m = hr01.mass_kg
    J = np.array(hr01.inertia_kg_m2) + np.array(
        [[0.0, 0.004, -0.002], [0.004, 0.0, 0.003], [-0.002, 0.003, 0.0]]
    )
    model = rb.model
    model.inertias[1] = pin.Inertia(m, np.zeros(3), J)
    data = model.createData()
    return model, data, (m, J, np.linalg.inv(J), np.array(model.gravity.linear))


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.r_[rng.normal(size=3), rng.normal(size=4)]
        q[3:] /= np.linalg.norm(q[3:])
        yield q, rng.normal(size=6) * rng.choice([0.1, 3.0, 30.0]), rng.normal(size=6) * 30.0


def test_acceleration_equals_pinocchio_aba(body):
    model, data, args = body
    for q, v, wrench in _states(500, 1):
        a_pin = pin.aba(model, data, q, v, wrench)
        a_k = kernels.free_flyer_accel(q, v, wrench, *args)
        assert np.max(np.abs(a_k - a_pin)) <= 1e-10 * max(1.0, np.max(np.abs(a_pin)))


@pytest.mark.parametrize("size", [1e-9, 1e-4, 0.3, 3.0])
def test_se3_integrate_equals_pinocchio_integrate(body, size):
    model, _, _ = body
    rng = np.random.default_rng(2)
    for q, _, _ in _states(200, 3):
        dq = rng.normal(size=6) * size
        ref, got = pin.integrate(model, q, dq), kernels.se3_integrate(q, dq)
        if ref[3:] @ got[3:] < 0:  # the same rotation
            got[3:] *= -1
        np.testing.assert_allclose(got, ref, atol=1e-13)


@pytest.mark.parametrize(
    ("name", "python_step"), [("rk4", rk4_step), ("semi_implicit", semi_implicit_step)]
)
def test_kernel_steps_equal_the_python_integrators_on_pinocchio(body, name, python_step):
    model, data, args = body
    for q, v, wrench in _states(200, 4):
        accel = lambda qq, vv, w=wrench: pin.aba(model, data, qq, vv, w)  # noqa: E731
        q1, v1 = python_step(q, v, 1e-3, accel, lambda qq, dq: pin.integrate(model, qq, dq))
        q2, v2 = kernels.KERNEL_STEPS[name](q, v, 1e-3, wrench, *args)
        np.testing.assert_allclose(np.r_[q2, v2], np.r_[q1, v1], atol=1e-12)


def test_a_tumbling_body_keeps_its_angular_momentum_on_the_compiled_engine(hr01):
    """A physical invariant: no wrench, no gravity; world-frame angular momentum constant."""
    sim = Simulator(hr01, SimulatorConfig(g_m_s2=0.0, engine="compiled"))
    sim.reset(State(np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.array([3.0, 0.5, 2.0])))
    J = np.array(hr01.inertia_kg_m2)

    def momentum() -> np.ndarray:
        s = sim.state
        w, x, y, z = s.q_WB
        R = pin.Quaternion(w, x, y, z).matrix()
        return R @ (J @ s.w_B)

    h0 = momentum()
    for _ in range(5000):
        sim.step(np.zeros(6))
    assert np.max(np.abs(momentum() - h0)) < 1e-9 * np.linalg.norm(h0)
    assert np.linalg.norm(sim.state.p_W) < 1e-12


def test_warm_up_compiles_every_kernel_the_flights_call():
    from flightstack.control import kernels as laws
    from flightstack.runtime import kernels as loop
    from flightstack.runtime.runner import warm_up

    assert warm_up() >= 0.0
    called = {
        kernels: ("rk4_step", "semi_implicit_step", "rotor_aero_wrench", "priority_shares",
                  "motors_step", "plant_step", "bounded_command", "noisy_state",
                  "quats_from_euler_zyx"),
        laws: ("hc_law", "hc_w_d_dot_filtered", "hc_torque", "hc_advance", "quat_error",
               "hc_finish", "hc_update", "gc_wrench", "gc_update", "fc_attitude_error",
               "fc_wrench", "fc_update", "remainder_2pi"),
        loop: ("fly_chunk",),
    }  # fmt: skip
    for module, names in called.items():
        for name in names:
            assert getattr(module, name).signatures, f"{module.__name__}.{name}: not compiled"


def test_the_noise_kernel_is_the_python_noise_to_the_last_bit(hr01):
    from dynamics.sensors import MeasurementNoise, NoiseConfig
    from tests.reference.noise_python import apply_python

    compiled = MeasurementNoise(NoiseConfig(), np.random.default_rng(3))
    python = MeasurementNoise(NoiseConfig(), np.random.default_rng(3))
    rng = np.random.default_rng(9)
    for _ in range(300):
        p, v, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        a = compiled.apply(State(p, v, q, w))
        b = apply_python(python, State(p, v, q, w))
        for name in ("p_W", "v_W", "q_WB", "w_B"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_batch_euler_to_quaternions_equal_the_scalar_conversion():
    from dynamics.frames import quat_from_euler_zyx

    rpy = np.random.default_rng(4).uniform(-4.0, 4.0, (2000, 3))
    got = kernels.quats_from_euler_zyx(rpy)
    assert np.array_equal(got, np.array([quat_from_euler_zyx(r) for r in rpy]))


def test_the_yaw_remainder_is_ieee_remainder_exactly():
    import math

    from flightstack.control.kernels import remainder_2pi

    pi = math.pi
    edge = [pi, -pi, 2 * pi, -2 * pi, 3 * pi, -3 * pi, 4 * pi, 0.0, -0.0]
    edge += [np.nextafter(x, d) for x in (pi, -pi, 3 * pi) for d in (-10.0, 10.0)]
    xs = np.concatenate([np.random.default_rng(5).uniform(-4 * pi, 4 * pi, 50_000), edge])
    for x in xs:
        got, want = remainder_2pi(float(x)), math.remainder(float(x), 2 * pi)
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), x


def test_a_compile_is_said_before_and_after_and_a_loaded_kernel_is_not():
    from numba import njit

    @njit  # a kernel of the test's own, not cached: its first call compiles
    def twice(x):
        return 2.0 * x

    said: list[dict] = []
    s = kernels.warm_up_said(lambda: twice(1.5), said.append)
    assert [e["event"] for e in said] == [kernels.COMPILING_EVENT, kernels.COMPILED_EVENT]
    assert said[1]["s"] == round(s, 1)
    said.clear()
    # compiled (or loaded from the cache: Numba's "numba:compile" event fires only on a miss)
    kernels.warm_up_said(lambda: twice(2.5), said.append)
    assert said == []
    with pytest.raises(ZeroDivisionError):  # a failing warm-up raises; nothing is said
        kernels.warm_up_said(lambda: 1 / 0, said.append)
    assert said == []
