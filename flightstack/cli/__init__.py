"""The ``flightstack`` command line: one module per sub-command; parsing and exit codes here.

Each sub-command module has ``NAME``, ``add_parser(subparsers)`` and ``run(args) -> int``;
its heavy imports happen inside ``run`` so that ``flightstack --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from flightstack.cli import (
    demo,
    experiments,
    inspect,
    offboard,
    preflight,
    px4_params,
    replay,
    results,
    sim,
    tune,
    vehicle,
)
from flightstack.cli.common import EXIT_USAGE, UsageError
from flightstack.runtime.two_process import register_entry

# the optional dependencies (pyproject.toml's extras) by the module a command misses
EXTRAS = {
    "matplotlib": "plots",
    "tqdm": "campaign",
    "dask": "campaign",
    "distributed": "campaign",
    "pyarrow": "campaign",
    "optuna": "campaign",
    "meshcat": "view",
}

SUBCOMMANDS = (
    inspect,
    sim,
    vehicle,
    offboard,
    px4_params,
    preflight,
    demo,
    experiments,
    tune,
    results,
    replay,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightstack",
        description="HR01 flight stack: models, controllers, simulation and MAVLink offboard control",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS:
        module.add_parser(sub).set_defaults(_run=module.run, _name=module.NAME)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from dynamics.vehicle import VehicleModelError
    from flightstack.control.base import ControllerError
    from flightstack.runtime.runner import RunError
    from flightstack.tasks import TaskError
    from mavlink_bridge.link import LinkError
    from mavlink_bridge.px4.param_files import ParamFileError

    try:
        return int(args._run(args))
    except (
        VehicleModelError,
        ControllerError,
        TaskError,
        RunError,
        LinkError,
        UsageError,
        ParamFileError,
    ) as exc:
        print(f"flightstack {args._name}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get((exc.name or "").partition(".")[0])
        if extra is None:
            raise
        print(
            f"flightstack {args._name}: error: this needs the optional dependencies "
            f"'{extra}' ({exc.name} is not installed): pip install 'hr01-flightstack[{extra}]' "
            '(the flight computer\'s install leaves them out; the guide, "Installing")',
            file=sys.stderr,
        )
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"flightstack {args._name}: interrupted", file=sys.stderr)
        return 130


register_entry(main)  # what the campaign's forked MAVLink processes run
