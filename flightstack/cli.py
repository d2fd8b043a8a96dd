"""The ``flightstack`` command line.  Argument parsing and exit codes live here only."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from dynamics.vehicle import VehicleModelError, default_urdf_path, load_vehicle

EXIT_USAGE = 2
EXIT_FAILURE = 1

Handler = Callable[[argparse.Namespace], int]
_COMMANDS: dict[
    str, tuple[Callable[[argparse._SubParsersAction], argparse.ArgumentParser], Handler]
] = {}


def command(name: str, build: Callable[[argparse._SubParsersAction], argparse.ArgumentParser]):
    def register(fn: Handler) -> Handler:
        _COMMANDS[name] = (build, fn)
        return fn

    return register


def add_vehicle_args(p: argparse.ArgumentParser, positional: bool = False) -> None:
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


# --- inspect --------------------------------------------------------------------------------


def _build_inspect(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("inspect", help="print a vehicle's allocation and hover solution")
    add_vehicle_args(p, positional=True)
    p.add_argument("--json", action="store_true", help="emit one JSON object")
    return p


@command("inspect", _build_inspect)
def _inspect(args: argparse.Namespace) -> int:
    from flightstack.inspect_cmd import format_inspection, inspect_vehicle, to_json

    info = inspect_vehicle(load_vehicle(args.urdf, args.rotor_params))
    print(to_json(info) if args.json else format_inspection(info))
    return 0


def _register_optional() -> None:
    """Import the modules that add further sub-commands."""
    import flightstack.commands  # noqa: F401


def build_parser() -> argparse.ArgumentParser:
    _register_optional()
    parser = argparse.ArgumentParser(
        prog="flightstack",
        description="HR01 flight stack: models, controllers, simulation and MAVLink offboard control",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (build, fn) in _COMMANDS.items():
        p = build(sub)
        p.set_defaults(_handler=fn, _name=name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from flightstack.control.base import ControllerError
    from flightstack.runner import RunError
    from flightstack.tasks import TaskError
    from mavlink_bridge.link import LinkError

    try:
        return int(args._handler(args))
    except (VehicleModelError, ControllerError, TaskError, RunError, LinkError) as exc:
        print(f"flightstack {args._name}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"flightstack {args._name}: interrupted", file=sys.stderr)
        return 130
