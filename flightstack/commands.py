"""Sub-commands beyond ``inspect``: each registers itself with :func:`flightstack.cli.command`."""

from __future__ import annotations

import argparse
from pathlib import Path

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


# --- sim ------------------------------------------------------------------------------------


def add_flight_args(p: argparse.ArgumentParser) -> None:
    """Controller, task and gain options shared by ``sim`` and ``offboard``."""
    from flightstack.control import CONTROLLERS

    p.add_argument("--controller", choices=CONTROLLERS, default="hc")
    p.add_argument("--task", default="nt01", help="nt01, nt02, nt03, hover or a waypoint .csv/.toml file")
    p.add_argument("--gains", default=None, help="numerical, physics or a gains TOML file "
                   "(default: physics for nt03, numerical otherwise)")
    p.add_argument("--reference-derivatives", choices=("exact", "numeric", "smooth"), default="exact")
    p.add_argument("--smooth-wn-rad-s", type=float, default=10.0, help="prefilter frequency of 'smooth'")
    p.add_argument("--nt02-attitude", choices=("x0", "text"), default="x0",
                   help="NT02 roll/pitch: x0 = roll 7 deg (thesis x0), text = pitch 7 deg (thesis prose)")
    p.add_argument("--w-d-dot", choices=("filtered", "analytic", "zero"), default="filtered",
                   help="HC: how the derivative of w_d is obtained")
    p.add_argument("--fc-schedule", action="store_true", help="FC: recompute the LQR gain at T(delta_r)")
    p.add_argument("--duration-s", type=float, default=None, help="override the task duration")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _build_sim(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("sim", help="fly a controller on a task in process (the numerical validation)")
    add_vehicle_args(p)
    add_flight_args(p)
    p.add_argument("--noise", action="store_true", help="Gaussian measurement noise (thesis Table 4.12)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mass-scale", type=float, default=1.0, help="plant mass / model mass")
    p.add_argument("--inertia-scale", type=float, default=1.0, help="plant inertia / model inertia")
    p.add_argument("--force-n", type=float, default=0.0, help="world force [a, a, 0] N")
    p.add_argument("--torque-nm", type=float, default=0.0, help="body torque [b, b, b] N m")
    p.add_argument("--saturate", action="store_true", help="clamp rotor speeds to [0, w_max]")
    p.add_argument("--motor-lag", action="store_true", help="first-order motor lag from the URDF")
    p.add_argument("--ground", action="store_true", default=None, help="ground contact (on for nt03)")
    p.add_argument("--control-hz", type=float, default=1000.0)
    p.add_argument("--physics-hz", type=float, default=None, help="default: the control rate")
    p.add_argument("--integrator", choices=("rk4", "semi_implicit"), default="rk4")
    p.add_argument("--from-s", type=float, default=0.0, help="KPIs over t >= from_s")
    p.add_argument("--plot", type=Path, default=None, help="write the tracking figure (PNG)")
    p.add_argument("--csv", type=Path, default=None, help="write the time series (CSV)")
    return p


def result_json(result, extra: dict | None = None) -> str:
    import json

    out = {
        "controller": result.config.controller,
        "task": result.config.task,
        "kpi": None if result.kpi is None else result.kpi.as_dict(),
        "sim_s": result.sim_s,
        "wall_s": result.wall_s,
        "diverged": result.diverged,
    }
    out.update(extra or {})
    return json.dumps(out)


def default_gains(task: str) -> str:
    return "physics" if task == "nt03" else "numerical"


@command("sim", _build_sim)
def _sim(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from flightstack.kpi import format_kpi_table
    from flightstack.runner import RunConfig, run_closed_loop
    from dynamics.vehicle import load_vehicle
    from flightstack.tasks import make_task

    cfg = RunConfig(
        controller=args.controller, task=args.task, gains=args.gains or default_gains(args.task),
        noise=args.noise, seed=args.seed, mass_scale=args.mass_scale, inertia_scale=args.inertia_scale,
        force_n=args.force_n, torque_nm=args.torque_nm, saturate=args.saturate, motor_lag=args.motor_lag,
        reference_derivatives=args.reference_derivatives, smooth_wn_rad_s=args.smooth_wn_rad_s,
        control_hz=args.control_hz, physics_hz=args.physics_hz or args.control_hz,
        duration_s=args.duration_s, from_s=args.from_s, integrator=args.integrator,
        nt02_attitude=args.nt02_attitude, w_d_dot=args.w_d_dot, fc_schedule=args.fc_schedule,
        ground=args.ground, urdf=str(args.urdf),
    )
    total = make_task(args.task, args.duration_s, args.nt02_attitude).duration_s
    vehicle = load_vehicle(args.urdf, args.rotor_params)
    with tqdm(total=round(total, 3), unit="sim-s", disable=None, file=sys.stderr, leave=False) as bar:
        last = [0.0]

        def progress(t: float) -> None:
            bar.update(round(t - last[0], 3))
            last[0] = t

        result = run_closed_loop(cfg, vehicle, progress)
    if args.csv:
        result.write_csv(args.csv)
    if args.plot:
        from flightstack.plots import tracking_figure

        tracking_figure([(cfg.controller, result)], args.plot, title=f"{cfg.controller} on {cfg.task}")
    if args.json:
        print(result_json(result))
    elif result.kpi is not None:
        print(format_kpi_table([(cfg.label(), result.kpi)]))
        print(f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
              f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time)")
    if result.diverged:
        print(f"flightstack sim: diverged: {result.diverged}", file=sys.stderr)
        return 1
    return 0
