"""Sub-commands beyond ``inspect``: each registers itself with :func:`flightstack.cli.command`."""

from __future__ import annotations

import argparse

import numpy as np

from flightstack.cli import add_vehicle_args, command


def _build_demo(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="fly a task end to end and print the KPI table")
    add_vehicle_args(p)
    p.add_argument("--out", default="demo_out", help="output folder for logs and figures")
    return p


@command("demo", _build_demo)
def _demo(args: argparse.Namespace) -> int:
    from dynamics.simulator import Simulator
    from dynamics.state import State
    from dynamics.vehicle import load_vehicle

    vehicle = load_vehicle(args.urdf, args.rotor_params)
    sim = Simulator(vehicle)
    u = sim.allocation.hover_u(vehicle.mass_kg, sim.config.g_m_s2)
    sim.reset(State.at_rest([0.0, 0.0, 1.0]), u_hz2=u)
    for _ in range(5000):
        sim.step(u)
    drift = float(np.linalg.norm(sim.state.p_W - np.array([0.0, 0.0, 1.0])))
    print(f"hovered {vehicle.name} open loop for {sim.t_s:.1f} s; position drift {drift:.2e} m")
    return 0
