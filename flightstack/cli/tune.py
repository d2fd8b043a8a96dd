"""``flightstack tune``: scale a controller's gains to match another's control effort
(``--match-effort``), or fit them for the URDF's motor lag (``--lag-fit``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightstack.cli.common import UsageError, add_vehicle_args
from flightstack.cli.numbers import POSITIVE
from flightstack.control.gains import LAG_DAMPING

NAME = "tune"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from flightstack.control import CONTROLLERS

    p = sub.add_parser(
        NAME, help="match a controller's control effort, or fit its gains for motor lag"
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--match-effort", action="store_true")
    mode.add_argument(
        "--lag-fit",
        action="store_true",
        help="fit the GC's gains for the URDF's motor lag: every pole of each axis damped "
        f"at least {LAG_DAMPING} (flightstack.control.gains.fit_gc_for_lag)",
    )
    add_vehicle_args(p)
    p.add_argument("--rate-hz", type=POSITIVE, default=1000.0, help="--lag-fit: the control rate")
    p.add_argument("--reference", choices=CONTROLLERS, default="hc")
    p.add_argument("--controller", choices=("fc", "gc"), default="gc")
    p.add_argument("--task", default="nt01")
    p.add_argument("--gains", default="numerical", help="starting gains (preset or TOML)")
    p.add_argument("--duration-s", type=POSITIVE, default=None)
    p.add_argument(
        "--reference-derivatives",
        choices=("exact", "numeric", "smooth"),
        default="smooth",
        help="policy of both runs (default smooth: see flightstack.campaign.effort.match_effort)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="gains TOML to write (default: <controller>_matched.toml)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    import sys

    if args.lag_fit:
        return _lag_fit(args)
    from flightstack.campaign.effort import match_effort
    from flightstack.control.gains import gains_to_toml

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


def _lag_fit(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from flightstack.control.base import ControllerError
    from flightstack.control.gains import (
        fit_for_lag,
        gains_to_toml,
        lag_loop_damping,
        lag_time_constant_s,
        load_gains,
    )

    if args.controller != "gc":
        raise UsageError(
            "--lag-fit fits the GC (the HC and FC keep their gains behind HR01's lag: "
            "docs/actuators.md); drop --controller or use --controller gc"
        )
    try:
        base = load_gains(args.gains)
    except ControllerError as exc:
        raise UsageError(str(exc)) from exc
    vehicle = load_vehicle(args.urdf, args.rotor_params)
    tau = lag_time_constant_s(vehicle, args.rate_hz)
    fitted = fit_for_lag(base, tau)
    print(f"lag {1e3 * tau:.2f} ms (slowest rotor time constant + half a control period)")
    for name, (p, d, i) in (
        ("position", ("k_p1", "k_p2", "k_p3")),
        ("attitude", ("k_r1", "k_r2", "k_r3")),
    ):
        for axis, label in enumerate("xyz"):
            before, after = (
                lag_loop_damping(
                    getattr(g.gc, p)[axis], getattr(g.gc, d)[axis], getattr(g.gc, i)[axis], tau
                )
                for g in (base, fitted)
            )
            print(
                f"  {name} {label}: {p} {getattr(base.gc, p)[axis]:g} -> "
                f"{getattr(fitted.gc, p)[axis]:g}, {d} {getattr(base.gc, d)[axis]:g} -> "
                f"{getattr(fitted.gc, d)[axis]:g}; least pole damping {before:.3f} -> {after:.3f}"
            )
    out = args.out or Path("gc_lag_fit.toml")
    out.write_text(
        f"# GC gains fit for a {1e3 * tau:.2f} ms rotor lag ({args.urdf.name}, {args.rate_hz:g} Hz "
        f"control): least pole damping >= {LAG_DAMPING}\n" + gains_to_toml(fitted)
    )
    print(f"wrote {out}")
    return 0
