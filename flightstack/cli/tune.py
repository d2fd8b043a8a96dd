"""``flightstack tune``: scale a controller's gains to match another's control effort."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightstack.cli.numbers import POSITIVE

NAME = "tune"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from flightstack.control import CONTROLLERS

    p = sub.add_parser(NAME, help="scale a controller's gains to match another's control effort")
    p.add_argument("--match-effort", action="store_true", required=True)
    p.add_argument("--reference", choices=CONTROLLERS, default="hc")
    p.add_argument("--controller", choices=("fc", "gc"), required=True)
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
