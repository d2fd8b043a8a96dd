"""``flightstack preflight``: would this vehicle accept the lab flight?  It never arms it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flightstack.cli.common import add_vehicle_args, check_serial_device
from flightstack.cli.numbers import RATE_HZ

NAME = "preflight"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME,
        help="check a vehicle (ours or a real PX4) for a no-RC offboard flight; never arms it",
        description="Connect as the companion computer does, read the vehicle's parameters, "
        "streams and health, and print a checklist: the geometry is the URDF's, the values are "
        "the parameter file's, ODOMETRY reaches the control rate on this link, the RC, failsafe "
        "and link settings fit a no-RC offboard flight, the motor outputs are mapped, external "
        "vision is fused, arming would be accepted, signing is on if asked. Each failed line "
        "names the parameter and the value that fixes it. Exit 0 only when the flight would be "
        "accepted; 1 when a line fails; 2 for bad input.",
    )
    p.add_argument(
        "--link", default="udp:127.0.0.1:14550", help="MAVLink link string (udp: listens)"
    )
    add_vehicle_args(p)
    p.add_argument(
        "--params", type=Path, default=None,
        help="the parameter file the vehicle should hold (`flightstack px4-params`)",
    )  # fmt: skip
    p.add_argument("--rate-hz", type=RATE_HZ, default=100.0, help="the control rate to fly at")
    p.add_argument("--signing-key", type=Path, default=None, help="check MAVLink 2 signing")
    p.add_argument("--json", action="store_true", help="print the checklist as one JSON object")
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from flightstack.runtime.preflight import PreflightSession, no_link_check
    from mavlink_bridge.link import load_signing_key, parse_link
    from mavlink_bridge.px4.airframe import airframe_values
    from mavlink_bridge.px4.param_files import read_param_file
    from mavlink_bridge.px4.preflight import checklist

    spec = parse_link(args.link)
    if not check_serial_device(NAME, args.link):
        return 2
    key = load_signing_key(args.signing_key) if args.signing_key else None
    airframe = {
        k: float(v) for k, v in airframe_values(load_vehicle(args.urdf, args.rotor_params)).items()
    }
    file_values = None
    if args.params is not None:
        file_values = {
            n: v for n, (v, _) in read_param_file(args.params).items() if not n.startswith("HRV_")
        }
    r = PreflightSession(args.link, args.rate_hz, key).read()
    if not r.heartbeat:
        checks = [no_link_check(args.link)]
    else:
        checks = checklist(
            r.values, airframe, args.rate_hz,
            odometry_hz=r.odometry_hz, prearm_ok=r.prearm_ok, statustext=r.statustext,
            px4_checks=r.px4_checks,
            eph_m=r.eph_m,
            file_values=file_values, baud=spec.baud if spec.kind == "serial" else None,
            signing_asked=key is not None, signed=r.signed,
        )  # fmt: skip
    failed = [c for c in checks if c.ok is False]
    if args.json:
        print(json.dumps({
            "link": args.link, "rate_hz": args.rate_hz, "accepted": not failed,
            "params_read": len(r.values),
            "checks": [{"name": c.name, "ok": c.ok, "text": c.text, "fix": c.fix} for c in checks],
        }))  # fmt: skip
    else:
        for c in checks:
            print(c.line())
        verdict = (
            "the flight would be accepted" if not failed
            else f"{len(failed)} of {len(checks)} lines fail: the flight would be refused"
        )  # fmt: skip
        print(f"preflight: {len(r.values)} parameters read; {verdict}", file=sys.stderr)
    return 0 if not failed else 1
