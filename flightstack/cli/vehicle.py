"""``flightstack vehicle``: the simulated vehicle process (physics + MAVLink, like PX4 SITL)."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightstack.cli.common import (
    add_air_args,
    add_realtime_args,
    add_vehicle_args,
    check_serial_device,
    live_view,
    options_checked,
    request_realtime,
)
from flightstack.cli.numbers import (
    FINITE,
    NON_NEGATIVE,
    POSITIVE,
    PROBABILITY,
    RATE_HZ,
    SEED,
    SIM_RATE_HZ,
    GeoPoint,
    Number,
    SystemIds,
    Triple,
)

NAME = "vehicle"
MOCAP_DEFAULT = "udpout:127.0.0.1:14600"  # where `flightstack offboard` listens by default


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="run the simulated vehicle (physics + MAVLink, like PX4 SITL)")
    p.add_argument("--link", default="udpout:127.0.0.1:14550", help="MAVLink link string")
    p.add_argument(
        "--link-port-from-stdin",
        action="store_true",
        help="replace the port of --link by the first line of stdin, read once the vehicle is "
        "loaded (lets a script start the vehicle while the stack it talks to still starts)",
    )
    p.add_argument(
        "--gcs-link",
        action="append",
        default=[],
        metavar="LINK",
        help="one more MAVLink link (a ground station's, e.g. udpout:127.0.0.1:14551); repeatable",
    )
    p.add_argument(
        "--home",
        type=GeoPoint(),
        default=None,
        help="geodetic home LAT,LON,ALT_M of the start position (default PX4 SITL's, Zurich)",
    )
    p.add_argument(
        "--allow-systems",
        type=SystemIds(),
        default=None,
        help="only these MAVLink systems may command (e.g. 1,255); default: any",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="MAVLink 2 signing on every link: a file of 32 bytes, 64 hex digits or a passphrase",
    )
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        help="a parameter file of `flightstack px4-params` (qgc or airframe): its failsafe and "
        "offboard values are flown; its geometry must match the URDF",
    )
    p.add_argument(
        "--baud",
        type=Number(int, low=1200, high=20_000_000),
        default=None,
        help="make the link behave like a UART of this baud rate, 8N1, no flow control "
        "(e.g. 921600, TELEM2 to a Raspberry Pi): bytes at baud/10 per second, a 1500-byte "
        "buffer that drops whole messages when full",
    )
    p.add_argument(
        "--telemetry",
        choices=("px4", "minimal"),
        default="px4",
        help="px4: PX4's default streams (SYS_STATUS, ATTITUDE, positions, home, battery ...); "
        "minimal: ODOMETRY and HEARTBEAT only (clients may still ask for more)",
    )
    p.add_argument(
        "--loss-action",
        choices=("land", "hold"),
        default=None,
        help="what the vehicle does when offboard commands stop (PX4's COM_OBL_RC_ACT 4/5; "
        "default land, or the --params file's)",
    )
    add_vehicle_args(p)
    p.add_argument("--rate-hz", type=RATE_HZ, default=100.0, help="odometry/control rate")
    p.add_argument("--physics-hz", type=SIM_RATE_HZ, default=1000.0)
    p.add_argument("--lockstep", action="store_true", help="advance time only on received commands")
    p.add_argument(
        "--start-m", type=Triple(), default=(2.0, 0.0, 0.0), help="start position X,Y,Z (ENU)"
    )
    p.add_argument("--start-yaw-deg", type=FINITE, default=0.0)
    p.add_argument(
        "--latency-ms",
        type=NON_NEGATIVE,
        default=0.0,
        help="odometry latency (wall clock; vehicle time in --lockstep, whole periods)",
    )
    add_air_args(p, "on")
    p.add_argument(
        "--engine",
        choices=("compiled", "pinocchio"),
        default="compiled",
        help="the plant: compiled kernels (default) or Pinocchio (the reference)",
    )
    p.add_argument(
        "--loss",
        type=PROBABILITY,
        default=0.0,
        help="odometry loss probability (in --lockstep a lost sample goes again after 0.1 s)",
    )
    p.add_argument(
        "--noise",
        action="store_true",
        help="Table 4.12 noise on ground truth (with --odometry truth; the estimate has the "
        "IMU's and the motion capture's)",
    )
    p.add_argument(
        "--odometry",
        choices=("estimate", "truth"),
        default="estimate",
        help="what ODOMETRY and PX4's own position control fly on: the estimator on the IMU "
        "and the forwarded external vision (as on HR01), or ground truth (a simulation "
        "option: the thesis' Gazebo flights fed the controller truth)",
    )
    p.add_argument(
        "--mocap",
        default=MOCAP_DEFAULT,
        metavar="LINK|none",
        help="the simulated motion-capture system's channel to the companion computer (its "
        "own, not through PX4; default %(default)s); internal: fed to the estimator as a "
        "companion would forward it (a ground station flying without a stack); none: no "
        "motion capture",
    )
    p.add_argument(
        "--gps",
        action="store_true",
        help="an outdoor session: a simulated GPS, which EKF2 fuses (EKF2_GPS_CTRL 7 unless "
        "--params says otherwise), so PX4 has a global position and arms and flies in Hold, "
        "as MAVSDK's action.arm() and MAVProxy's `arm throttle` ask; without it (the lab, on "
        "motion capture) PX4 v1.14 refuses Hold and the stack arms in OFFBOARD",
    )
    p.add_argument(
        "--mocap-rate-hz", type=Number(float, low=1.0, high=1000.0), default=100.0,
        help="motion-capture sample rate (vehicle time)",
    )  # fmt: skip
    p.add_argument(
        "--mocap-latency-ms", type=Number(float, low=0.0, high=500.0), default=10.0,
        help="motion-capture latency from capture to sending (vehicle time)",
    )  # fmt: skip
    p.add_argument(
        "--mocap-stop-s", type=POSITIVE, default=None,
        help="the motion capture goes blind at this vehicle time (a test of PX4's position loss)",
    )  # fmt: skip
    p.add_argument(
        "--esc-telemetry", choices=("on", "off"), default="on",
        help="the ESCs report (DShot telemetry): ESC_INFO and ESC_STATUS stream, 10 Hz on the "
        "companion's link; MAV_CMD_INJECT_FAILURE (with SYS_FAILURE_EN 1) stops a motor",
    )  # fmt: skip
    p.add_argument(
        "--rotor-failure", action="append", default=[], metavar="N@T[:KIND]",
        help="rotor N (from 1) fails at vehicle time T s (as `sim --rotor-failure`: off, stuck or "
        "the efficiency left); MAV_CMD_INJECT_FAILURE does the same at run time",
    )  # fmt: skip
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument(
        "--command-timeout-s",
        type=Number(float, low=0.05, high=60.0),
        default=None,
        help="offboard-loss failsafe after this command gap (PX4's COM_OF_LOSS_T; default "
        "0.5, or the --params file's)",
    )
    p.add_argument(
        "--velocity-frame",
        choices=("body_frd", "local_ned"),
        default="local_ned",
        help="ODOMETRY's velocity frame: local_ned, as PX4 v1.14 sends EKF2's (default), or "
        "body_frd; the stack reads both",
    )
    p.add_argument(
        "--max-sim-s", type=POSITIVE, default=None, help="stop after this much vehicle time"
    )
    p.add_argument(
        "--stats-interval-s",
        type=NON_NEGATIVE,
        default=0.0,
        help="print a JSON 'stats' event this often (0: only at exit)",
    )
    p.add_argument(
        "--exit-when-landed", action="store_true", help="exit once disarmed after a landing"
    )
    p.add_argument("--tlog", default=None, help="write the vehicle's MAVLink traffic")
    p.add_argument(
        "--view",
        action="store_true",
        help="serve a live 3-D view on 127.0.0.1 (the URL is printed; ~30 Hz, in processes "
        "of its own)",
    )
    add_realtime_args(p)
    return p


def run(args: argparse.Namespace) -> int:
    from dynamics.vehicle import load_vehicle
    from mavlink_bridge.link import load_signing_key, parse_link
    from mavlink_bridge.px4.telemetry import DEFAULT_HOME
    from mavlink_bridge.vehicle import SimulatedVehicle, VehicleConfig

    mocap = None if args.mocap == "none" else args.mocap
    for link in (args.link, *args.gcs_link, *([mocap] if mocap and mocap != "internal" else [])):
        parse_link(link)
    for link in (args.link, *args.gcs_link):
        if not check_serial_device(NAME, link):
            return 2
    if args.signing_key is not None:
        load_signing_key(args.signing_key)  # a missing or empty key file: exit 2 now
    with options_checked():
        cfg = VehicleConfig(
            link=args.link,
            link_port_from_stdin=args.link_port_from_stdin,
            extra_links=tuple(args.gcs_link),
            home=args.home or DEFAULT_HOME,
            allow_systems=args.allow_systems,
            signing_key=str(args.signing_key) if args.signing_key else None,
            loss_action=args.loss_action,
            telemetry=args.telemetry,
            params_file=str(args.params) if args.params else None,
            baud=args.baud,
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
            stats_interval_s=args.stats_interval_s,
            aero=args.aero == "on",
            wind_m_s=args.wind_m_s,
            turbulence=args.turbulence,
            tlog=args.tlog,
            engine=args.engine,
            odometry=args.odometry,
            mocap=mocap,
            mocap_rate_hz=args.mocap_rate_hz,
            mocap_latency_ms=args.mocap_latency_ms,
            mocap_stop_s=args.mocap_stop_s,
            gps=args.gps,
            esc_telemetry=args.esc_telemetry == "on",
            rotor_failures=tuple(args.rotor_failure),
        )
    with options_checked():  # a bad port on stdin (--link-port-from-stdin): exit 2
        vehicle = SimulatedVehicle(cfg, load_vehicle(args.urdf, args.rotor_params))
    view = live_view(args.urdf, vehicle.vehicle.n_rotors) if args.view else None
    if view is not None:
        vehicle.observer = lambda t, s, u: view.publish(t, s.p_W, s.q_WB, u)
    request_realtime(NAME, args.rt_priority)
    try:
        return vehicle.run()
    finally:
        if view is not None:
            view.close()
