"""Options and helpers shared by the sub-commands (no sub-command lives here)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dynamics.vehicle import default_urdf_path
from flightstack.cli.numbers import POSITIVE

EXIT_USAGE = 2
EXIT_FAILURE = 1


class UsageError(Exception):
    """Options that parse one by one but not together; the CLI exits with code 2."""


@contextmanager
def options_checked() -> Iterator[None]:
    """Turn a configuration's ``ValueError`` (it names the field) into a usage error."""
    try:
        yield
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


def add_vehicle_args(p: argparse.ArgumentParser, positional: bool = False) -> None:
    """``URDF`` (or ``--urdf``) and ``--rotor-params``."""
    if positional:
        p.add_argument(
            "urdf",
            nargs="?",
            type=Path,
            default=default_urdf_path(),
            help="vehicle URDF (default: urdf/hr01.urdf)",
        )
    else:
        p.add_argument(
            "--urdf",
            type=Path,
            default=default_urdf_path(),
            help="vehicle URDF (default: urdf/hr01.urdf)",
        )
    p.add_argument(
        "--rotor-params",
        type=Path,
        default=None,
        help="TOML side file with motor-model coefficients for a URDF without them",
    )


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
        "--smooth-wn-rad-s", type=POSITIVE, default=10.0, help="prefilter frequency of 'smooth'"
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
    p.add_argument("--duration-s", type=POSITIVE, default=None, help="override the task duration")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def add_air_args(p: argparse.ArgumentParser, aero_default: str) -> None:
    """``--aero``, ``--wind-m-s``, ``--turbulence``: the air the rotors fly through."""
    from dynamics.wind import TURBULENCE_LEVELS
    from flightstack.cli.numbers import Triple

    p.add_argument(
        "--aero",
        choices=("on", "off"),
        default=aero_default,
        help=f"rotor aerodynamics of Gazebo's motor model (default {aero_default})",
    )
    p.add_argument(
        "--wind-m-s",
        type=Triple("m/s"),
        default=(0.0, 0.0, 0.0),
        help="mean wind X,Y,Z in the world frame (ENU) [m/s]; needs --aero on",
    )
    p.add_argument(
        "--turbulence",
        choices=TURBULENCE_LEVELS,
        default="none",
        help="Dryden turbulence (MIL-F-8785C low altitude), seeded by --seed; needs --aero on",
    )


def add_realtime_args(p: argparse.ArgumentParser) -> None:
    """``--rt-priority``: the scheduling class a flight computer would give the loop."""
    from flightstack.cli.numbers import RT_PRIORITY

    p.add_argument(
        "--rt-priority",
        type=RT_PRIORITY,
        default=0,
        help="ask for SCHED_FIFO at this priority (0: off)",
    )


def request_realtime(command: str, priority: int, link: str | None = None) -> None:
    """Ask for the class and say on stderr what was granted (nothing when ``priority`` is 0),
    then warn about what else of a flight computer's set-up slows the loop
    (:func:`mavlink_bridge.host_checks.startup`: no SCHED_FIFO, the governor, CPU isolation)."""
    import sys

    from mavlink_bridge import host_checks
    from mavlink_bridge.clock import request_realtime as request

    granted = request(priority) if priority else "normal scheduling"
    if priority:
        print(f"flightstack {command}: {granted}", file=sys.stderr)
    serial = link is not None and link.startswith("serial:")
    findings = host_checks.realtime(priority, granted)
    if priority or serial:
        findings += host_checks.governor() + host_checks.isolation()
    for f in findings:
        print(f"flightstack {command}: warning: {f.text}", file=sys.stderr)


def check_serial_device(command: str, link: str) -> bool:
    """Before a serial link opens: the device is not the kernel's console, no other process
    has it, and this user may use it (:func:`mavlink_bridge.host_checks.serial_device`);
    False, each problem printed with its fix, when it is not fit for a flight."""
    import sys

    from mavlink_bridge import host_checks
    from mavlink_bridge.link import parse_link

    spec = parse_link(link)
    if spec.kind != "serial":
        return True
    ok = True
    for f in host_checks.serial_device(spec.device):
        print(f"flightstack {command}: {f.level}: {f.text}", file=sys.stderr)
        ok = ok and f.level != "error"
    return ok


def default_gains(task: str) -> str:
    return "physics" if task == "nt03" else "numerical"


def flight_kwargs(args: argparse.Namespace) -> dict[str, Any]:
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


def result_json(result: Any, extra: dict[str, Any] | None = None) -> str:
    out = {
        "controller": result.config.controller,
        "task": result.config.task,
        "kpi": None if result.kpi is None else result.kpi.as_dict(),
        "sim_s": result.sim_s,
        "wall_s": result.wall_s,
        "diverged": result.diverged,
        "actuator_protection": result.config.protected,
        "saturated_share": result.saturated_share,
    }
    failures = getattr(result.config, "rotor_failures", ())
    if failures:
        out["rotor_failures"] = [f.text() for f in result.config.failures()]
    if getattr(result, "rotor_loss", None) is not None:
        out["rotor_loss"] = result.rotor_loss
    out.update(extra or {})
    return json.dumps(out)


def live_view(urdf: Any, n_rotors: int, p_ref: Any = None) -> Any:
    """Start the live view and print its URL (stderr, flushed: scripts wait for it)."""
    from flightstack.view.live import LiveView, LiveViewError

    try:
        view = LiveView(urdf, n_rotors, p_ref)
    except LiveViewError as exc:
        raise UsageError(f"--view: {exc}") from exc
    print(f"view: {view.url} (127.0.0.1 only)", file=sys.stderr, flush=True)
    return view
