"""``flightstack sim``: fly a controller on a task in process (the numerical validation)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from flightstack.cli.common import (
    UsageError,
    add_air_args,
    add_flight_args,
    add_vehicle_args,
    flight_kwargs,
    options_checked,
    result_json,
)
from flightstack.cli.numbers import FINITE, NON_NEGATIVE, POSITIVE, SEED, SIM_RATE_HZ

NAME = "sim"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME, help="fly a controller on a task in process (the numerical validation)"
    )
    add_vehicle_args(p)
    add_flight_args(p)
    p.add_argument(
        "--noise", action="store_true", help="Gaussian measurement noise (thesis Table 4.12)"
    )
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--mass-scale", type=POSITIVE, default=1.0, help="plant mass / model mass")
    p.add_argument(
        "--inertia-scale", type=POSITIVE, default=1.0, help="plant inertia / model inertia"
    )
    p.add_argument("--force-n", type=FINITE, default=0.0, help="world force [a, a, 0] N")
    p.add_argument("--torque-nm", type=FINITE, default=0.0, help="body torque [b, b, b] N m")
    p.add_argument("--saturate", action="store_true", help="clamp rotor speeds to [0, w_max]")
    p.add_argument("--motor-lag", action="store_true", help="first-order motor lag from the URDF")
    p.add_argument(
        "--actuator-protection",
        choices=("on", "off", "auto"),
        default="auto",
        help="bounded allocation, anti-windup and lag-fit gains (SPEC section 14); "
        "auto: on with --saturate or --motor-lag, off for ideal actuators",
    )
    p.add_argument(
        "--ground", action="store_true", default=None, help="ground contact (on for nt03)"
    )
    p.add_argument("--control-hz", type=SIM_RATE_HZ, default=1000.0)
    p.add_argument("--physics-hz", type=SIM_RATE_HZ, default=None, help="default: the control rate")
    p.add_argument("--integrator", choices=("rk4", "semi_implicit"), default="rk4")
    p.add_argument(
        "--engine",
        choices=("compiled", "pinocchio"),
        default="compiled",
        help="compiled: the plant and the whole loop as Numba kernels (default); pinocchio: "
        "pin.aba and the loop in Python (the reference)",
    )
    add_air_args(p, "off")
    p.add_argument(
        "--delay-ms",
        type=NON_NEGATIVE,
        default=0.0,
        help="odometry -> controller transport delay, whole control periods",
    )
    p.add_argument(
        "--command-delay-ms",
        type=NON_NEGATIVE,
        default=0.0,
        help="controller -> rotors transport delay, whole control periods",
    )
    p.add_argument(
        "--rotor-failure",
        action="append",
        default=[],
        metavar="N@T[:KIND]",
        help="rotor N (from 1) fails at T s: KIND off (default), stuck (at its speed) or the "
        "efficiency left in [0, 1), e.g. 2@5, 2@5:stuck, 2@5:0.5; repeat for more rotors. The "
        "controller is not told (`inspect --rotor-loss` says what the others can do)",
    )
    p.add_argument(
        "--rotor-loss",
        choices=("none", "detect", "fly-on"),
        default="none",
        help="detect: the residual detector (flightstack/fault.py) watches what the controller "
        "sees and says which rotor was lost and when (on PX4's path, --setpoint attitude: the "
        "ESC telemetry, PX4 removing the motor itself); the Python loop flies; fly-on: then "
        "the rotor-loss cascade (flightstack/control/rotor_loss.py) holds there on the rotors "
        "left and lands",
    )
    p.add_argument(
        "--derivative-filter-hz",
        type=NON_NEGATIVE,
        default=0.0,
        help="numeric references: first-order filter on each difference (0: raw)",
    )
    p.add_argument(
        "--step-shift-s",
        type=FINITE,
        default=0.0,
        help="move every attitude step of the task by this much [s]",
    )
    p.add_argument(
        "--setup",
        type=Path,
        default=None,
        help="fly the best setup of `experiments identify` (its identified.json): solver, "
        "rates, reference derivatives, actuators, delay ... replace the options given here",
    )
    p.add_argument("--from-s", type=NON_NEGATIVE, default=0.0, help="KPIs over t >= from_s")
    p.add_argument("--plot", type=Path, default=None, help="write the tracking figure (PNG)")
    p.add_argument("--csv", type=Path, default=None, help="write the time series (CSV)")
    p.add_argument(
        "--replay", type=Path, default=None, help="write a 3-D replay of the flight (HTML)"
    )
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from flightstack.kpi import format_kpi_table
    from flightstack.runtime.runner import RunConfig, run_closed_loop
    from flightstack.tasks import make_task

    with options_checked():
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
            actuator_protection=None
            if args.actuator_protection == "auto"
            else args.actuator_protection == "on",
            control_hz=args.control_hz,
            physics_hz=args.physics_hz or args.control_hz,
            from_s=args.from_s,
            integrator=args.integrator,
            engine=args.engine,
            ground=args.ground,
            urdf=str(args.urdf),
            aero=args.aero == "on",
            wind_m_s=args.wind_m_s,
            turbulence=args.turbulence,
            delay_ms=args.delay_ms,
            command_delay_ms=args.command_delay_ms,
            derivative_filter_hz=args.derivative_filter_hz,
            step_shift_s=args.step_shift_s,
            rotor_failures=tuple(args.rotor_failure),
            rotor_loss=args.rotor_loss,
        )
    if args.setup is not None:
        import dataclasses

        from flightstack.campaign.identify import IdentifyError, describe, setup_changes
        from flightstack.campaign.identify_report import load_setup

        try:
            setup, _ = load_setup(args.setup)
            with options_checked():
                cfg = dataclasses.replace(cfg, **setup_changes(setup))
        except IdentifyError as exc:
            raise UsageError(f"--setup: {exc}") from exc
        print(f"flightstack sim: the setup of {args.setup}: {describe(setup)}", file=sys.stderr)
    total = make_task(args.task, args.duration_s, args.nt02_attitude).duration_s
    vehicle = load_vehicle(args.urdf, args.rotor_params)
    with _progress_bar(total) as progress, options_checked():
        result = run_closed_loop(cfg, vehicle, progress)
    if args.csv:
        result.write_csv(args.csv)
    if args.plot:
        from flightstack.plots import tracking_figure

        tracking_figure(
            [(cfg.controller, result)], args.plot, title=f"{cfg.controller} on {cfg.task}"
        )
    if args.replay:
        from flightstack.view import Flight, write_replay

        flight = Flight.of_run(result, f"{cfg.label()} (sim)")
        write_replay(flight, args.replay, vehicle, args.urdf)
        print(f"flightstack sim: wrote the replay {args.replay}", file=sys.stderr)
    if args.json:
        print(result_json(result))
    elif result.kpi is not None:
        print(format_kpi_table([(cfg.label(), result.kpi)]))
        print(
            f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
            f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time); actuator protection "
            f"{'on' if cfg.protected else 'off'}, rotors on their bounds "
            f"{100 * result.saturated_share:.2g} % of the time"
        )
    if result.rotor_loss is not None:
        d = result.rotor_loss["detected"]
        said = (
            f"rotor {d['rotor']} lost at {d['t_s']:.3f} s ({100 * d['share']:.0f} % of its thrust "
            f"missing), known {result.rotor_loss['delay_s']} s after it failed"
            if d is not None and result.rotor_loss["delay_s"] is not None
            else f"rotor {d['rotor']} judged lost at {d['t_s']:.3f} s" if d is not None
            else "no rotor judged lost"
        )  # fmt: skip
        print(f"flightstack sim: {said}", file=sys.stderr)
        r = result.rotor_loss
        if r.get("hold_error_max_m") is not None:
            td = r["touchdown_speed_m_s"]
            print(
                f"flightstack sim: flew on at {r['hover_tilt_deg']}° tilt, within "
                f"{r['hold_error_max_m']} m of the hold point; "
                + (f"touched down at {td} m/s at {r['touchdown_t_s']} s" if td is not None
                   else "not landed by the end"),
                file=sys.stderr,
            )  # fmt: skip
        if r.get("refused"):
            print(f"flightstack sim: did not fly on: {r['refused']}", file=sys.stderr)
    if result.diverged:
        print(f"flightstack sim: diverged: {result.diverged}", file=sys.stderr)
        return 1
    return 0


@contextlib.contextmanager
def _progress_bar(total_s: float):
    """A progress callback in simulated seconds: tqdm's bar on a terminal, nothing where
    tqdm is not installed (the flight computer's install leaves the campaign extra out)."""
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        yield None
        return
    with tqdm(
        total=round(total_s, 3), unit="sim-s", disable=None, file=sys.stderr, leave=False
    ) as bar:
        last = [0.0]

        def progress(t: float) -> None:
            bar.update(round(t - last[0], 3))
            last[0] = t

        yield progress
