"""Controller update time and closed-loop speed, beside the bare plant step.

* per controller: median and p99 of one ``update`` over the states of an NT01 flight;
* per controller: wall time and real-time factor of the full 60 s NT01 closed loop at 1 kHz;
* the bare plant step (``Simulator.step``, RK4, ideal motors) measured in the same run.

Run: ``.venv/bin/python bench/bench_control.py [--updates N] [--closed-loop]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dynamics.simulator import Simulator
from dynamics.state import State
from dynamics.vehicle import default_urdf_path, load_vehicle
from flightstack.control import CONTROLLERS
from flightstack.runtime.runner import RunConfig, build_controller, run_closed_loop
from flightstack.tasks import ReferenceSampler, make_task, reference_row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--closed-loop", action="store_true", help="also time the 60 s NT01 runs")
    args = parser.parse_args()
    vehicle = load_vehicle(default_urdf_path())
    sim = Simulator(vehicle)
    u = sim.allocation.hover_u(vehicle.mass_kg, 9.81)
    sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
    t = np.empty(args.updates)
    for i in range(args.updates):
        t0 = time.perf_counter_ns()
        sim.step(u)
        t[i] = time.perf_counter_ns() - t0
    med, p99 = np.median(t) / 1e3, np.percentile(t, 99) / 1e3
    print(f"{'plant step (RK4, ideal)':<28} median {med:7.2f} us   p99 {p99:7.2f} us")
    task = make_task("nt01")
    n = args.updates
    table = ReferenceSampler(task, "exact", 1e-3).sample(np.arange(n) * 1e-3)
    states = []
    s = task.initial_state
    rng = np.random.default_rng(0)
    for k in range(n):
        p = table["p"][k] + rng.normal(0, 1e-3, 3)
        states.append(State(p, table["v"][k], table["q"][k], rng.normal(0, 1e-2, 3)))
    cases = [(name, RunConfig(controller=name)) for name in CONTROLLERS]
    cases.insert(1, ("hc, analytic w_d_dot", RunConfig(controller="hc", w_d_dot="analytic")))
    for name, cfg in cases:
        c = build_controller(cfg, vehicle)
        c.reset(0.0, s, reference_row(table, 0))
        refs = [reference_row(table, k) for k in range(n)]
        t = np.empty(n)
        for k in range(n):
            t0 = time.perf_counter_ns()
            c.update(k * 1e-3, states[k], refs[k])
            t[k] = time.perf_counter_ns() - t0
        print(
            f"{name + ' update':<28} median {np.median(t) / 1e3:7.2f} us   p99 {np.percentile(t, 99) / 1e3:7.2f} us"
        )
    if args.closed_loop:
        for name in CONTROLLERS:
            r = run_closed_loop(RunConfig(controller=name, task="nt01"), vehicle)
            print(
                f"{name + ' NT01 60 s @ 1 kHz':<28} wall {r.wall_s:6.2f} s   real-time factor {60 / r.wall_s:5.1f}x"
            )


if __name__ == "__main__":
    main()
