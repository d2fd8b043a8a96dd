"""Sub-commands beyond ``inspect``: each registers itself with :func:`flightstack.cli.command`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dynamics.vehicle import load_vehicle
from flightstack.cli import add_vehicle_args, command

# --- sim ------------------------------------------------------------------------------------


def add_flight_args(p: argparse.ArgumentParser) -> None:
    """Controller, task and gain options shared by ``sim`` and ``offboard``."""
    from flightstack.control import CONTROLLERS

    p.add_argument("--controller", choices=CONTROLLERS, default="hc")
    p.add_argument(
        "--task", default="nt01", help="nt01, nt02, nt03, hover or a waypoint .csv/.toml file"
    )
    p.add_argument(
        "--gains",
        default=None,
        help="numerical, physics or a gains TOML file "
        "(default: physics for nt03, numerical otherwise)",
    )
    p.add_argument(
        "--reference-derivatives", choices=("exact", "numeric", "smooth"), default="exact"
    )
    p.add_argument(
        "--smooth-wn-rad-s", type=float, default=10.0, help="prefilter frequency of 'smooth'"
    )
    p.add_argument(
        "--nt02-attitude",
        choices=("x0", "text"),
        default="x0",
        help="NT02 roll/pitch: x0 = roll 7 deg (thesis x0), text = pitch 7 deg (thesis prose)",
    )
    p.add_argument(
        "--w-d-dot",
        choices=("filtered", "analytic", "zero"),
        default="filtered",
        help="HC: how the derivative of w_d is obtained",
    )
    p.add_argument(
        "--fc-schedule", action="store_true", help="FC: recompute the LQR gain at T(delta_r)"
    )
    p.add_argument("--duration-s", type=float, default=None, help="override the task duration")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _build_sim(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sim", help="fly a controller on a task in process (the numerical validation)"
    )
    add_vehicle_args(p)
    add_flight_args(p)
    p.add_argument(
        "--noise", action="store_true", help="Gaussian measurement noise (thesis Table 4.12)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mass-scale", type=float, default=1.0, help="plant mass / model mass")
    p.add_argument("--inertia-scale", type=float, default=1.0, help="plant inertia / model inertia")
    p.add_argument("--force-n", type=float, default=0.0, help="world force [a, a, 0] N")
    p.add_argument("--torque-nm", type=float, default=0.0, help="body torque [b, b, b] N m")
    p.add_argument("--saturate", action="store_true", help="clamp rotor speeds to [0, w_max]")
    p.add_argument("--motor-lag", action="store_true", help="first-order motor lag from the URDF")
    p.add_argument(
        "--ground", action="store_true", default=None, help="ground contact (on for nt03)"
    )
    p.add_argument("--control-hz", type=float, default=1000.0)
    p.add_argument("--physics-hz", type=float, default=None, help="default: the control rate")
    p.add_argument("--integrator", choices=("rk4", "semi_implicit"), default="rk4")
    p.add_argument("--from-s", type=float, default=0.0, help="KPIs over t >= from_s")
    p.add_argument("--plot", type=Path, default=None, help="write the tracking figure (PNG)")
    p.add_argument("--csv", type=Path, default=None, help="write the time series (CSV)")
    return p


def flight_kwargs(args: argparse.Namespace) -> dict:
    """The options of :func:`add_flight_args` as keyword arguments of RunConfig/OffboardConfig."""
    return {
        "controller": args.controller,
        "task": args.task,
        "gains": args.gains or default_gains(args.task),
        "reference_derivatives": args.reference_derivatives,
        "smooth_wn_rad_s": args.smooth_wn_rad_s,
        "nt02_attitude": args.nt02_attitude,
        "w_d_dot": args.w_d_dot,
        "fc_schedule": args.fc_schedule,
        "duration_s": args.duration_s,
    }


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
    from tqdm import tqdm

    from flightstack.kpi import format_kpi_table
    from flightstack.runner import RunConfig, run_closed_loop
    from flightstack.tasks import make_task

    cfg = RunConfig(
        **flight_kwargs(args),
        noise=args.noise,
        seed=args.seed,
        mass_scale=args.mass_scale,
        inertia_scale=args.inertia_scale,
        force_n=args.force_n,
        torque_nm=args.torque_nm,
        saturate=args.saturate,
        motor_lag=args.motor_lag,
        control_hz=args.control_hz,
        physics_hz=args.physics_hz or args.control_hz,
        from_s=args.from_s,
        integrator=args.integrator,
        ground=args.ground,
        urdf=str(args.urdf),
    )
    total = make_task(args.task, args.duration_s, args.nt02_attitude).duration_s
    vehicle = load_vehicle(args.urdf, args.rotor_params)
    with tqdm(
        total=round(total, 3), unit="sim-s", disable=None, file=sys.stderr, leave=False
    ) as bar:
        last = [0.0]

        def progress(t: float) -> None:
            bar.update(round(t - last[0], 3))
            last[0] = t

        result = run_closed_loop(cfg, vehicle, progress)
    if args.csv:
        result.write_csv(args.csv)
    if args.plot:
        from flightstack.plots import tracking_figure

        tracking_figure(
            [(cfg.controller, result)], args.plot, title=f"{cfg.controller} on {cfg.task}"
        )
    if args.json:
        print(result_json(result))
    elif result.kpi is not None:
        print(format_kpi_table([(cfg.label(), result.kpi)]))
        print(
            f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
            f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time)"
        )
    if result.diverged:
        print(f"flightstack sim: diverged: {result.diverged}", file=sys.stderr)
        return 1
    return 0


# --- vehicle ------------------------------------------------------------------------------


def _triple(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from exc
    return (x, y, z)


def _build_vehicle(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "vehicle", help="run the simulated vehicle (physics + MAVLink, like PX4 SITL)"
    )
    p.add_argument("--link", default="udpout:127.0.0.1:14550", help="MAVLink link string")
    add_vehicle_args(p)
    p.add_argument("--rate-hz", type=float, default=100.0, help="odometry/control rate")
    p.add_argument("--physics-hz", type=float, default=1000.0)
    p.add_argument("--lockstep", action="store_true", help="advance time only on received commands")
    p.add_argument(
        "--start-m", type=_triple, default=(2.0, 0.0, 0.0), help="start position X,Y,Z (ENU)"
    )
    p.add_argument("--start-yaw-deg", type=float, default=0.0)
    p.add_argument("--latency-ms", type=float, default=0.0, help="odometry latency")
    p.add_argument(
        "--loss", type=float, default=0.0, help="odometry loss probability (real-time only)"
    )
    p.add_argument("--noise", action="store_true", help="odometry noise (thesis Table 4.12)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--command-timeout-s", type=float, default=0.5, help="failsafe after this command gap"
    )
    p.add_argument("--velocity-frame", choices=("body_frd", "local_ned"), default="body_frd")
    p.add_argument(
        "--max-sim-s", type=float, default=None, help="stop after this much vehicle time"
    )
    p.add_argument(
        "--exit-when-landed", action="store_true", help="exit once disarmed after a landing"
    )
    p.add_argument("--tlog", default=None, help="write the vehicle's MAVLink traffic")
    p.add_argument(
        "--rt-priority", type=int, default=0, help="ask for SCHED_FIFO at this priority (0: off)"
    )
    return p


@command("vehicle", _build_vehicle)
def _vehicle(args: argparse.Namespace) -> int:
    from mavlink_bridge.link import parse_link
    from mavlink_bridge.vehicle import SimulatedVehicle, VehicleConfig

    parse_link(args.link)
    try:
        cfg = VehicleConfig(
            link=args.link,
            urdf=str(args.urdf),
            rate_hz=args.rate_hz,
            physics_hz=args.physics_hz,
            lockstep=args.lockstep,
            start_m=args.start_m,
            start_yaw_deg=args.start_yaw_deg,
            latency_ms=args.latency_ms,
            loss=args.loss,
            noise=args.noise,
            seed=args.seed,
            command_timeout_s=args.command_timeout_s,
            velocity_frame=args.velocity_frame,
            max_sim_s=args.max_sim_s,
            exit_when_landed=args.exit_when_landed,
            tlog=args.tlog,
        )
    except ValueError as exc:
        print(f"flightstack vehicle: error: {exc}", file=sys.stderr)
        return 2
    vehicle = SimulatedVehicle(cfg, load_vehicle(args.urdf, args.rotor_params))
    if args.rt_priority:
        from mavlink_bridge.clock import request_realtime

        print(f"flightstack vehicle: {request_realtime(args.rt_priority)}", file=sys.stderr)
    return vehicle.run()


# --- offboard -----------------------------------------------------------------------------


def _build_offboard(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("offboard", help="fly a controller on a task against a MAVLink vehicle")
    p.add_argument(
        "--link", default="udp:127.0.0.1:14550", help="MAVLink link string (udp: listens)"
    )
    add_vehicle_args(p)
    add_flight_args(p)
    p.add_argument(
        "--rate-hz", type=float, default=100.0, help="control rate (the vehicle's odometry rate)"
    )
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        help="folder for offboard.tlog, offboard.csv, summary.json",
    )
    p.add_argument("--heartbeat-timeout-s", type=float, default=10.0)
    p.add_argument(
        "--odometry-timeout-s", type=float, default=0.2, help="stop when odometry is older"
    )
    p.add_argument("--no-land", action="store_true", help="do not command a landing at the end")
    p.add_argument(
        "--rt-priority", type=int, default=0, help="ask for SCHED_FIFO at this priority (0: off)"
    )
    p.set_defaults(task="nt03")
    return p


@command("offboard", _build_offboard)
def _offboard(args: argparse.Namespace) -> int:
    from flightstack.kpi import format_kpi_table
    from flightstack.offboard import OffboardConfig, OffboardError, OffboardSession
    from mavlink_bridge.link import LinkError, parse_link

    parse_link(args.link)
    cfg = OffboardConfig(
        link=args.link,
        **flight_kwargs(args),
        rate_hz=args.rate_hz,
        log_dir=str(args.log) if args.log else None,
        heartbeat_timeout_s=args.heartbeat_timeout_s,
        odometry_timeout_s=args.odometry_timeout_s,
        land_at_end=not args.no_land,
        urdf=str(args.urdf),
    )
    session = OffboardSession(
        cfg,
        load_vehicle(args.urdf, args.rotor_params),
        announce=lambda line: print(line, file=sys.stderr, flush=True),
    )
    if args.rt_priority:
        from mavlink_bridge.clock import request_realtime

        print(f"flightstack offboard: {request_realtime(args.rt_priority)}", file=sys.stderr)
    try:
        result = session.fly()
    except OffboardError as exc:
        print(f"flightstack offboard: {exc}", file=sys.stderr)
        return exc.exit_code
    except LinkError as exc:
        print(f"flightstack offboard: error: {exc}", file=sys.stderr)
        return 2
    extra = {
        "cycles": session.cycles,
        "rejected_odometry": session.rejected_odometry,
        "link": session.ep.stats.as_dict(),
        "gc": session.gc_stats,
    }
    if args.json:
        print(result_json(result, extra))
    elif result.kpi is not None:
        print(format_kpi_table([(cfg.controller + "/" + cfg.task + " (MAVLink)", result.kpi)]))
        print(f"{session.cycles} control cycles; link {session.ep.stats.as_dict()}")
    return 0


# --- demo ---------------------------------------------------------------------------------


def _build_demo(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "demo", help="vehicle + offboard as two processes over UDP: fly NT03, print KPIs, plot"
    )
    p.add_argument(
        "--out", type=Path, default=Path("demo_out"), help="folder for logs and the figure"
    )
    p.add_argument("--controller", default="hc")
    p.add_argument("--duration-s", type=float, default=None)
    p.add_argument("--rate-hz", type=float, default=100.0)
    return p


@command("demo", _build_demo)
def _demo(args: argparse.Namespace) -> int:
    from flightstack.demo import run_demo

    return run_demo(args.out, args.controller, args.duration_s, args.rate_hz)


# --- experiments and tune ------------------------------------------------------------------


def _build_experiments(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "experiments", help="rerun the thesis' validation campaign and write a report"
    )
    p.add_argument("campaign", choices=("thesis",))
    p.add_argument("--out", type=Path, default=Path("runs/thesis"), help="report folder")
    p.add_argument(
        "--quick", action="store_true", help="short durations (CI); numbers not comparable"
    )
    p.add_argument(
        "--seeds", type=int, default=1, help="seeds per noisy run (mean ± std in the report)"
    )
    p.add_argument("--workers", type=int, default=2, help="local processes (1: serial)")
    p.add_argument(
        "--scheduler", default=None, help="Dask scheduler address, e.g. tcp://10.0.0.5:8786"
    )
    p.add_argument(
        "--policies", default="exact,numeric,smooth", help="reference-derivative policies"
    )
    return p


@command("experiments", _build_experiments)
def _experiments(args: argparse.Namespace) -> int:
    import time

    from flightstack.campaign import execute
    from flightstack.experiments import plan
    from flightstack.report import write_report

    policies = tuple(p.strip() for p in args.policies.split(",") if p.strip())
    runs, index = plan(args.quick, args.seeds, policies)
    where = f"Dask at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    print(f"experiments: {len(runs)} runs on {where}", file=sys.stderr)
    t0 = time.perf_counter()
    results = execute(runs, args.workers, args.scheduler)
    report = write_report(
        args.out, results, runs, index, args.quick, args.seeds, policies, time.perf_counter() - t0
    )
    failed = sum(1 for r in results.values() if r.get("error"))
    print(
        f"experiments: wrote {report} ({len(results)}/{len(runs)} runs, {failed} failed) "
        f"in {time.perf_counter() - t0:.0f} s"
    )
    return 0 if len(results) == len(runs) else 130


def _build_tune(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("tune", help="scale a controller's gains to match another's control effort")
    p.add_argument("--match-effort", action="store_true", required=True)
    p.add_argument("--reference", default="hc")
    p.add_argument("--controller", choices=("fc", "gc"), required=True)
    p.add_argument("--task", default="nt01")
    p.add_argument("--gains", default="numerical", help="starting gains (preset or TOML)")
    p.add_argument("--duration-s", type=float, default=None)
    p.add_argument(
        "--reference-derivatives",
        choices=("exact", "numeric", "smooth"),
        default="smooth",
        help="policy of both runs (default smooth: see flightstack.tune.match_effort)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="gains TOML to write (default: <controller>_matched.toml)",
    )
    return p


@command("tune", _build_tune)
def _tune(args: argparse.Namespace) -> int:
    from flightstack.control.gains import gains_to_toml
    from flightstack.tune import match_effort

    try:
        res = match_effort(
            args.controller,
            args.reference,
            args.task,
            args.gains,
            args.duration_s,
            reference_derivatives=args.reference_derivatives,
        )
    except RuntimeError as exc:
        print(f"flightstack tune: {exc}", file=sys.stderr)
        return 1
    out = args.out or Path(f"{args.controller}_matched.toml")
    out.write_text(
        f"# {args.controller} gains scaled by {res.scale:.6g} to match {args.reference}'s effort on "
        f"{args.task}: u_norm {res.u_norm_hz:.4f} vs {res.reference_u_norm_hz:.4f} Hz\n"
        + gains_to_toml(res.gains)
    )
    print(
        f"scale {res.scale:.6g}: u_norm {res.u_norm_hz:.4f} Hz vs {args.reference} {res.reference_u_norm_hz:.4f} Hz "
        f"({100 * res.relative_error:.4f} %) after {res.evaluations} runs; wrote {out}"
    )
    return 0
