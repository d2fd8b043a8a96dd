"""``flightstack px4-params``: the PX4 parameters of a fully-actuated URDF, as a file to upload."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.cli.common import add_vehicle_args
from flightstack.cli.numbers import RATE_HZ, Number
from mavlink_bridge.px4.params import MOCAP_LATENCY_MS, PX4_PARAMS_RATE_HZ

NAME = "px4-params"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME,
        help="write the PX4 airframe (CA_* geometry, failsafe and offboard parameters) of a URDF",
        description="The PX4 parameters of a fully-actuated URDF: MAV_TYPE, CA_AIRFRAME 0, "
        "CA_METHOD 0, CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ/AX/AY/AZ/CT/KM in PX4's FRD body frame, "
        "THR_MDL_FAC, the inner-loop gains (MC_*, tuned for the URDF; see "
        "mavlink_bridge/px4/inner_loop.py) and the offboard/failsafe parameters the simulated "
        "vehicle honours. "
        "`flightstack vehicle --params FILE` flies the same file.",
    )
    add_vehicle_args(p, positional=True)
    p.add_argument(
        "--format",
        choices=("qgc", "airframe"),
        default="qgc",
        help="qgc: QGroundControl's parameter file; airframe: a PX4 init.d airframe script",
    )
    p.add_argument("--out", type=Path, default=None, help="write here (default: stdout)")
    p.add_argument(
        "--rate-hz",
        type=RATE_HZ,
        default=PX4_PARAMS_RATE_HZ,
        help="the fastest control rate the file is for: IMU_INTEG_RATE is the smallest of "
        "PX4's rates at least this, and EKF2_PREDICT_US makes EKF2 update (and so ODOMETRY go "
        "out) at least this often",
    )
    p.add_argument(
        "--mocap-latency-ms",
        type=Number(float, low=0.0, high=300.0),
        default=MOCAP_LATENCY_MS,
        help="the motion capture's lag from capture to the companion (EKF2_EV_DELAY: the "
        "stack stamps each pose when it arrives)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from mavlink_bridge.px4.param_files import (
        airframe_file,
        margins_report,
        px4_param_table,
        qgc_file,
    )

    vehicle = load_vehicle(args.urdf, args.rotor_params)  # refuses an under-actuated URDF
    table = px4_param_table(vehicle, args.rate_hz, args.mocap_latency_ms)
    write = qgc_file if args.format == "qgc" else airframe_file
    margins = margins_report(table, vehicle)
    text = write(table, vehicle.name, Path(args.urdf).name, margins)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(args.out)  # never a half-written file where the user expects one
        n = sum(1 for line in text.splitlines() if line and not line.startswith(("#", ".")))
        print(f"flightstack px4-params: wrote {n} parameters to {args.out}", file=sys.stderr)
    print("flightstack px4-params: the inner loop's margins with these gains:", file=sys.stderr)
    for line in margins:
        print(f"  {line}", file=sys.stderr)
    return 0
