"""``flightstack replay``: a flight in 3-D, as one self-contained HTML file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.cli.common import UsageError, add_vehicle_args

NAME = "replay"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME, help="a 3-D replay of a flight (sim --csv, offboard.csv or a .tlog) as one HTML file"
    )
    p.add_argument(
        "run", type=Path, help="a run CSV (sim --csv, offboard.csv) or a .tlog of either process"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="HTML file to write (default: RUN with .html)"
    )
    add_vehicle_args(p)
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from flightstack.view import FlightError, read_flight, write_replay

    vehicle = load_vehicle(args.urdf, args.rotor_params)
    try:
        flight = read_flight(args.run, vehicle.max_speed_hz)
    except FlightError as exc:
        raise UsageError(str(exc)) from exc
    out = args.out or args.run.with_suffix(".html")
    if out.resolve() == args.run.resolve():
        raise UsageError(f"--out {out} would overwrite the run itself; name another file")
    path = write_replay(flight, out, vehicle, args.urdf)
    what = "reference, " if flight.p_ref is not None else "no reference in this log, "
    what += "rotor thrust" if flight.u_hz2 is not None else "no rotor commands"
    print(
        f"replay: {len(flight.t_s)} samples over {flight.t_s[-1] - flight.t_s[0]:.2f} s "
        f"({what}); wrote {path} (open it in a browser; no network needed)",
        file=sys.stderr,
    )
    return 0
