"""Time one Simulator step (RK4 / semi-implicit, ideal / lagged motors) against the floor.

The floor is what any Pinocchio free-flyer step must pay: for semi-implicit Euler one
``pin.aba`` + one ``pin.integrate``; for RK4 four of each.  Prints median and p99 over
``--steps`` steps (default 100 000) after a warm-up.

Run: ``.venv/bin/python bench/bench_simulator.py [--steps N]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from dynamics.motors import MotorConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import default_urdf_path, load_vehicle
from dynamics.wind import WindConfig


def _times_us(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    clock = time.perf_counter_ns
    for _ in range(min(2000, n)):
        fn()
    for i in range(n):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out / 1e3


def _row(label: str, t: np.ndarray, floor: float | None = None) -> str:
    med, p99 = np.median(t), np.percentile(t, 99)
    ratio = f"{med / floor:5.2f}x floor" if floor else ""
    return f"{label:<34} median {med:7.2f} us   p99 {p99:7.2f} us   {ratio}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    args = parser.parse_args()
    n = args.steps
    vehicle = load_vehicle(default_urdf_path())
    base = Simulator(vehicle)
    model, data = base.body.model, base.body.data
    q, v, tau = pin.neutral(model), np.zeros(6), np.zeros(6)
    q[2] = 1.0

    def floor_step() -> None:
        pin.aba(model, data, q, v, tau)
        pin.integrate(model, q, v)

    floor = float(np.median(_times_us(floor_step, n)))
    print(f"{'floor: aba + integrate':<34} median {floor:7.2f} us")
    print(f"{'floor x4 (RK4 stages)':<34} median {4 * floor:7.2f} us")
    from dynamics import kernels

    print(f"{'kernels: first compile or cache load':<34} {kernels.warm_up():7.2f} s")
    J = np.array(vehicle.inertia_kg_m2)
    k_args = (vehicle.mass_kg, J, np.linalg.inv(J), np.array([0.0, 0.0, -9.81]))
    hover = np.array([0.0, 0.0, vehicle.mass_kg * 9.81, 0.0, 0.0, 0.0])
    t = _times_us(lambda: kernels.rk4_step(q, v, 1e-3, hover, *k_args), n)
    print(_row("kernel rk4_step (called from Python)", t, 4 * floor))
    for engine in ("pinocchio", "compiled"):
        for integ in ("rk4", "semi_implicit"):
            for lag in (False, True):
                cfg = SimulatorConfig(
                    integrator=integ, motors=MotorConfig(lag=lag, saturate=lag), engine=engine
                )
                sim = Simulator(vehicle, cfg)
                u = sim.allocation.hover_u(vehicle.mass_kg, cfg.g_m_s2)
                sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
                t = _times_us(lambda sim=sim, u=u: sim.step(u), n)
                ref = 4 * floor if integ == "rk4" else floor
                label = f"step {engine} {integ} {'lag+sat' if lag else 'ideal'}"
                print(_row(label, t, ref))
    # the physics mode's extra: the motor model's aerodynamics, with and without turbulence
    for wind in (WindConfig(), WindConfig((2.0, 0.0, 0.0), "light")):
        cfg = SimulatorConfig(motors=MotorConfig(lag=True, saturate=True), aero=True, wind=wind)
        sim = Simulator(vehicle, cfg, rng=np.random.default_rng(0))
        u = sim.allocation.hover_u(vehicle.mass_kg, cfg.g_m_s2)
        sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
        t = _times_us(lambda sim=sim, u=u: sim.step(u), n)
        label = f"... + aero{' + turbulence' if wind.active else ''}"
        print(_row(label, t, 4 * floor))


if __name__ == "__main__":
    main()
