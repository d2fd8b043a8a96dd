"""``flightstack offboard``: fly a controller on a task against a MAVLink vehicle."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.cli.common import (
    add_flight_args,
    add_realtime_args,
    add_vehicle_args,
    check_serial_device,
    flight_kwargs,
    live_view,
    options_checked,
    request_realtime,
    result_json,
)
from flightstack.cli.numbers import AGE_MS, POSITIVE, PRESTREAM_S, RATE_HZ, SPIN_WAIT_MS, Number
from flightstack.runtime.budget import PHASES
from mavlink_bridge.px4.params import MOCAP_LATENCY_MS

NAME = "offboard"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="fly a controller on a task against a MAVLink vehicle")
    p.add_argument(
        "--link", default="udp:127.0.0.1:14550", help="MAVLink link string (udp: listens)"
    )
    add_vehicle_args(p)
    add_flight_args(p)
    p.add_argument(
        "--rate-hz", type=RATE_HZ, default=100.0, help="control rate (the vehicle's odometry rate)"
    )
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        help="folder for offboard.tlog, offboard.csv, summary.json",
    )
    p.add_argument("--heartbeat-timeout-s", type=POSITIVE, default=10.0)
    p.add_argument(
        "--odometry-timeout-s", type=POSITIVE, default=0.2, help="stop when odometry is older"
    )
    p.add_argument(
        "--max-odometry-age-ms",
        type=AGE_MS,
        default=None,
        help="a sample older than this (its age judged with TIMESYNC, once the vehicle's clock "
        "is seen to run in real time) is stale: warned, unanswered, then --odometry-timeout-s "
        "stops the flight; default the controller's tolerance (fc, gc 35 ms; hc 75 ms), 0: off",
    )
    p.add_argument(
        "--prestream-s",
        type=PRESTREAM_S,
        default=1.0,
        help="stream idle setpoints this long before asking for OFFBOARD (PX4 enters OFFBOARD "
        "only while setpoints stream; the ODOMETRY rate is measured meanwhile, and judged on "
        "1 s or 100 samples when it falls short; 0.05-10 s, default 1)",
    )
    p.add_argument(
        "--spin-wait-ms",
        type=SPIN_WAIT_MS,
        default=0.0,
        help="poll this long for odometry before blocking (0-10 ms; for a --lockstep vehicle: "
        "the turns get faster; in real time it costs CPU)",
    )
    p.add_argument("--no-land", action="store_true", help="do not command a landing at the end")
    p.add_argument(
        "--mocap",
        default="udp:127.0.0.1:14600",
        metavar="LINK|none",
        help="the motion-capture system's channel (ODOMETRY from system 250; the simulated "
        "vehicle sends there by default): each pose is forwarded to the vehicle as external "
        "vision; none: no motion capture (default %(default)s)",
    )
    p.add_argument(
        "--mocap-latency-ms",
        type=Number(float, low=0.0, high=300.0),
        default=MOCAP_LATENCY_MS,
        help="the motion capture's lag to the stack: a pose is stamped with its arrival, which "
        "TIMESYNC gives on a real-time vehicle; a lockstep vehicle offers no clock, and the "
        "stamp is then its capture time plus this (the simulated system's default 10 ms)",
    )
    p.add_argument(
        "--rotor-loss",
        choices=("none", "detect", "fly-on"),
        default="none",
        help="detect: watch for a lost rotor (the wrench residual on the motors path, ESC "
        "telemetry on both: ESC_STATUS/ESC_INFO are then read, ESC_STATUS at 50 Hz on the "
        'attitude path), say so (event "rotor lost") and record it, the flight going on; '
        "fly-on: then fly the rotor-loss cascade on the rotors left (on the attitude path its "
        "attitude and thrust, PX4 having removed the motor: CA_FAILURE_MODE 1), brake, hold "
        "3 s and land",
    )
    p.add_argument(
        "--state",
        choices=("px4", "mocap"),
        default="px4",
        help="what the controller flies on: PX4's estimate (its ODOMETRY) or the motion "
        "capture's pose directly (PX4's ODOMETRY still paces the loop)",
    )
    p.add_argument(
        "--setpoint",
        choices=("motors", "attitude"),
        default="motors",
        help="motors: HIL_ACTUATOR_CONTROLS per rotor (our simulated vehicle, PX4 SITL's "
        "interface); attitude: SET_ATTITUDE_TARGET with a 3-D thrust, what stock PX4 takes",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="MAVLink 2 signing: sign every message, accept only signed ones (a file of 32 "
        "bytes, 64 hex digits or a passphrase)",
    )
    p.add_argument(
        "--actuator-protection",
        choices=("on", "off"),
        default="on",
        help="bounded allocation, anti-windup and lag-fit gains (SPEC section 14; a vehicle's "
        "rotors always saturate and lag); off flies the thesis' laws unchanged",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="serve a live 3-D view of the flight and its reference on 127.0.0.1 (URL printed)",
    )
    add_realtime_args(p)
    p.set_defaults(task="nt03")
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from flightstack.kpi import format_kpi_table
    from flightstack.runtime.offboard import OffboardConfig, OffboardError, OffboardSession
    from mavlink_bridge.link import LinkError, parse_link

    parse_link(args.link)
    mocap = None if args.mocap == "none" else args.mocap
    if mocap:
        parse_link(mocap)
    if not check_serial_device(NAME, args.link):
        return 2
    if args.signing_key is not None:
        from mavlink_bridge.link import load_signing_key

        load_signing_key(args.signing_key)  # a missing or empty key file: exit 2 now
    with options_checked():
        cfg = OffboardConfig(
            link=args.link,
            **flight_kwargs(args),
            rate_hz=args.rate_hz,
            log_dir=str(args.log) if args.log else None,
            heartbeat_timeout_s=args.heartbeat_timeout_s,
            odometry_timeout_s=args.odometry_timeout_s,
            spin_wait_s=args.spin_wait_ms / 1000.0,
            max_odometry_age_ms=args.max_odometry_age_ms,
            prestream_s=args.prestream_s,
            land_at_end=not args.no_land,
            urdf=str(args.urdf),
            signing_key=str(args.signing_key) if args.signing_key else None,
            setpoint=args.setpoint,
            actuator_protection=args.actuator_protection == "on",
            mocap=mocap,
            state=args.state,
            rotor_loss=args.rotor_loss,
            mocap_latency_ms=args.mocap_latency_ms,
        )
        session = OffboardSession(
            cfg,
            load_vehicle(args.urdf, args.rotor_params),
            announce=lambda line: print(line, file=sys.stderr, flush=True),
        )
    view = None
    if args.view:
        view = live_view(args.urdf, session.vehicle.n_rotors, session.table["p"])
        session.observer = lambda t, s, u: view.publish(t, s.p_W, s.q_WB, u)
    request_realtime(NAME, args.rt_priority, args.link)
    try:
        result = session.fly()
    except OffboardError as exc:
        print(f"flightstack offboard: {exc}", file=sys.stderr)
        return exc.exit_code
    except LinkError as exc:
        print(f"flightstack offboard: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if view is not None:
            view.close()
    extra = {
        "cycles": session.cycles,
        "rejected_odometry": session.rejected_odometry,
        "rejected_heartbeats": session.rejected_heartbeats,
        "link": session.ep.stats.as_dict(),
        "gc": session.gc_stats,
        "link_utilisation": session.link_utilisation(),
        "odometry_age": session.odometry_age(),
        "cycle_budget": session.budget.summary(),
        "odometry_rate": session.odometry_rate,
        "state": cfg.state,
        "mocap": session.mocap_stats if session.mocap_ep is not None else None,
        "rotor_loss": session.rotor_loss_summary(),
    }
    if args.json:
        print(result_json(result, extra))
    elif result.kpi is not None:
        print(format_kpi_table([(cfg.controller + "/" + cfg.task + " (MAVLink)", result.kpi)]))
        print(f"{session.cycles} control cycles; link {session.ep.stats.as_dict()}")
        u = session.link_utilisation()
        print(
            f"link utilisation: sent {u['sent_B_s'] / 1e3:.1f} kB/s ({u['sent_pct_921600']:.1f} % "
            f"of a 921 600-baud UART), received {u['received_B_s'] / 1e3:.1f} kB/s "
            f"({u['received_pct_921600']:.1f} %)"
        )
        b = session.budget.summary()
        if "cycle" in b:
            parts = ", ".join(f"{name} {b[name]['median_us']:.0f}" for name in PHASES)
            print(
                f"CPU per cycle: median {b['cycle']['median_us']:.0f} µs ({parts}), p99 "
                f"{b['cycle']['p99_us']:.0f} µs, max {b['cycle']['max_us']:.0f} µs "
                f"= {b['max_share_pct']:.1f} % of the {b['period_us']:.0f}-µs period"
            )
    return 0
