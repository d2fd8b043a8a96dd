"""``flightstack demo``: fly NT03 with the vehicle and the offboard stack as two processes.

The offboard stack listens on an ephemeral UDP port of 127.0.0.1; the vehicle (lockstep,
physics mode) sends to it.  NT03 is flown with the chosen controller and the ``physics``
gains; the KPI table is printed and the tracking figure of both phases is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.cli.numbers import POSITIVE, RATE_HZ

NAME = "demo"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME, help="vehicle + offboard as two processes over UDP: fly NT03, print KPIs, plot"
    )
    p.add_argument(
        "--out", type=Path, default=Path("demo_out"), help="folder for logs and the figure"
    )
    from flightstack.control import CONTROLLERS

    p.add_argument("--controller", choices=CONTROLLERS, default="hc")
    p.add_argument("--duration-s", type=POSITIVE, default=None)
    p.add_argument("--rate-hz", type=RATE_HZ, default=100.0)
    p.add_argument(
        "--setpoint",
        choices=("motors", "attitude", "both"),
        default="both",
        help="motors: per-rotor commands; attitude: through PX4's offboard interface and the "
        "emulated PX4 inner loop; both: one flight each (the default)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    paths = ("motors", "attitude") if args.setpoint == "both" else (args.setpoint,)
    for setpoint in paths:
        out = args.out if setpoint == "motors" else args.out / "attitude"
        rc = run_demo(out, args.controller, args.duration_s, args.rate_hz, setpoint)
        if rc != 0:
            return rc
    return 0


def run_demo(
    out: Path,
    controller: str = "hc",
    duration_s: float | None = None,
    rate_hz: float = 100.0,
    setpoint: str = "motors",
) -> int:
    from flightstack.kpi import Kpis, Rmse, format_kpi_table
    from flightstack.runtime.two_process import mavlink_flight, read_run_csv

    how = (
        "per-rotor commands (HIL_ACTUATOR_CONTROLS)"
        if setpoint == "motors"
        else "SET_ATTITUDE_TARGET through the emulated PX4 inner loop"
    )
    print(
        f"demo: flying NT03 with {controller} (physics gains), {how}: offboard stack on "
        "udp:127.0.0.1 (ephemeral port) and the simulated vehicle in lockstep, two processes ..."
    )
    try:
        result, events, wall = mavlink_flight(
            out, controller, "nt03", "physics", rate_hz, duration_s, setpoint=setpoint
        )
    except RuntimeError as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    k = result["kpi"]
    kpis = Kpis(**{**k, "rmse": Rmse(**k["rmse"])})
    print(format_kpi_table([(f"{controller}/nt03 MAVLink {setpoint}", kpis)]))
    touchdown = [e for e in events if e.get("event") == "touchdown"]
    print(
        f"demo: {result['cycles']} control cycles over MAVLink in {wall:.1f} s wall; link {result['link']}"
    )
    if touchdown:
        # the first contact is the landing (a slower second one can follow a tiny bounce)
        print(f"demo: landed at {touchdown[0]['speed_m_s']:.2f} m/s and disarmed")
    from flightstack.plots import tracking_figure

    run = read_run_csv(out / "offboard.csv")
    split = 20.0
    f1 = tracking_figure(
        [(controller, run)],
        out / "nt03_takeoff.png",
        "NT03 take-off and entry (0-20 s)",
        (0, split),
    )
    figures = [f1]
    if run.t_s[-1] > split:
        figures.append(
            tracking_figure(
                [(controller, run)], out / "nt03_circle.png", "NT03 circle (20 s on)", (split, 1e9)
            )
        )
    from flightstack.view import read_flight, write_replay

    replay = write_replay(read_flight(out / "offboard.csv"), out / "nt03.html")
    print(
        f"demo: figures {', '.join(map(str, figures))}; logs in {out}/ (offboard.tlog, vehicle.tlog, offboard.csv)"
    )
    print(f"demo: 3-D replay {replay} (open it in a browser; `flightstack replay` makes more)")
    return 0
