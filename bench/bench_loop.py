"""The compiled closed loop against the Python loop, the Pinocchio engine and RotorPy, one run.

* plant step: the RK4 kernel alone, ``Simulator.step`` on both engines (the Pinocchio one is
  the baseline);
* NT01, 60 s at 1 kHz, every controller: the compiled loop (median of ``--repeat`` flights),
  the Python loop on the compiled plant and the Pinocchio engine's loop (one flight each);
* with ``--rotorpy-python PY`` (an interpreter with ``rotorpy`` installed, e.g.
  ``python3 -m venv .venv-rotorpy && .venv-rotorpy/bin/pip install rotorpy==3.0.0``): RotorPy's
  SE3 quadrotor on its circle, 1 kHz, median of ``--repeat`` 10 s flights, in a subprocess;
* with ``--first-compile``: the one-time compilation of every kernel into an empty cache and
  the load from a warm cache, each in a fresh process.

Run: ``.venv/bin/python bench/bench_loop.py [--repeat 3] [--rotorpy-python PY] [--first-compile]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dynamics.kernels import rk4_step
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import default_urdf_path, load_vehicle
from flightstack.control import CONTROLLERS
from flightstack.runtime.runner import RunConfig, run_closed_loop, warm_up

ROTORPY = r"""
import sys, time
import numpy as np
from rotorpy.environments import Environment
from rotorpy.vehicles.multirotor import Multirotor
from rotorpy.vehicles.crazyflie_params import quad_params
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
t_final, repeat = float(sys.argv[1]), int(sys.argv[2])
walls = []
for _ in range(repeat):
    env = Environment(vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
                      trajectory=ThreeDCircularTraj(radius=np.array([1.0, 1.0, 0.0])), sim_rate=1000)
    t0 = time.perf_counter()
    env.run(t_final=t_final, use_mocap=False, terminate=False, plot=False)
    walls.append(time.perf_counter() - t0)
print(sorted(walls)[len(walls) // 2])
"""


def _step_times(sim: Simulator, u: np.ndarray, n: int) -> float:
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        sim.step(u)
        t[i] = time.perf_counter_ns() - t0
    return float(np.median(t)) / 1e3


def plant_steps(n: int) -> None:
    vehicle = load_vehicle(default_urdf_path())
    for engine in ("pinocchio", "compiled"):
        sim = Simulator(vehicle, SimulatorConfig(engine=engine))
        u = sim.allocation.hover_u(vehicle.mass_kg, 9.81)
        sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
        print(
            f"| `Simulator.step`, {engine} engine, RK4, ideal | {_step_times(sim, u, n):.2f} µs |"
        )
    q, v = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]), np.zeros(6)
    J = np.array(vehicle.inertia_kg_m2, dtype=float)
    Ji, g, w = np.linalg.inv(J), np.array([0.0, 0.0, -9.81]), np.array([0, 0, 34.3, 0, 0, 0.0])
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        rk4_step(q, v, 1e-3, w, 3.5, J, Ji, g)
        t[i] = time.perf_counter_ns() - t0
    print(f"| kernel `rk4_step` alone, called from Python | {np.median(t) / 1e3:.2f} µs |")


def closed_loops(repeat: int) -> float:
    """Prints the NT01 table; returns the compiled loop's hc figure (sim-s per wall-s)."""
    hc_rate = 0.0
    print(
        "\n| NT01 60 s @ 1 kHz | compiled loop | Python loop, compiled plant | Pinocchio engine |"
    )
    print("|---|---|---|---|")
    for name in CONTROLLERS:
        walls = [run_closed_loop(RunConfig(controller=name)).wall_s for _ in range(repeat)]
        fused = 60.0 / float(np.median(walls))
        python = 60.0 / run_closed_loop(RunConfig(controller=name), loop="python").wall_s
        pin = 60.0 / run_closed_loop(RunConfig(controller=name, engine="pinocchio")).wall_s
        print(f"| {name} | {fused:.0f}× | {python:.1f}× | {pin:.1f}× |", flush=True)
        if name == "hc":
            hc_rate = fused
    return hc_rate


def rotorpy(python: str, repeat: int, hc_rate: float) -> None:
    t_final = 10.0
    out = subprocess.run(
        [python, "-c", ROTORPY, str(t_final), str(repeat)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    rate = t_final / float(out[-1])
    print(f"\nRotorPy SE3 quadrotor, circle, 1 kHz: {rate:.2f} sim-s per wall-s")
    print(f"compiled hc loop / RotorPy: {hc_rate / rate:.0f}×")


def first_compile() -> None:
    code = "from flightstack.runtime.runner import warm_up; print(warm_up())"
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("first compilation (empty cache)", "load from the cache (next process)"):
            out = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
            ).stdout.split()
            print(f"{label}: {float(out[-1]):.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--rotorpy-python", help="an interpreter with rotorpy installed")
    parser.add_argument("--first-compile", action="store_true")
    args = parser.parse_args()
    if args.rotorpy_python and not Path(args.rotorpy_python).exists():
        parser.error(f"--rotorpy-python {args.rotorpy_python}: no such interpreter")
    print(f"warm-up (cache load): {warm_up():.1f} s\n")
    print("| step | median |\n|---|---|")
    plant_steps(args.steps)
    hc_rate = closed_loops(args.repeat)
    if args.rotorpy_python:
        rotorpy(args.rotorpy_python, args.repeat, hc_rate)
    if args.first_compile:
        first_compile()


if __name__ == "__main__":
    main()
