"""``flightstack inspect``: a vehicle's allocation and hover solution."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from dynamics.allocation import (
    Allocation,
    actuation_report,
    force_matrix,
    moment_matrix,
    u_to_speed_hz,
)
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.vehicle import VehicleModel, load_vehicle
from flightstack.cli.common import add_vehicle_args


def inspect_vehicle(vehicle: VehicleModel, g_m_s2: float = STANDARD_GRAVITY_M_S2) -> dict[str, Any]:
    """JSON-ready summary: mass, inertia, rotors, F, M, ranks, cond(A) and hover solution."""
    alloc = Allocation(vehicle)
    report = actuation_report(vehicle)
    u = alloc.hover_u(vehicle.mass_kg, g_m_s2)
    return {
        "name": vehicle.name,
        "urdf": vehicle.source,
        "mass_kg": vehicle.mass_kg,
        "inertia_kg_m2": np.asarray(vehicle.inertia_kg_m2).tolist(),
        "rotors": [
            {
                "name": r.name,
                "position_m": np.asarray(r.position_m).tolist(),
                "axis": np.asarray(r.axis).tolist(),
                "turning_direction": r.turning_direction,
                "max_speed_hz": r.max_speed_hz,
            }
            for r in vehicle.rotors
        ],
        "F": force_matrix(vehicle).tolist(),
        "M": moment_matrix(vehicle).tolist(),
        "rank_F": report.rank_F,
        "rank_M": report.rank_M,
        "rank_A": report.rank_A,
        "rank_M_Fbar": report.rank_M_Fbar,
        "cond_A": report.cond_A,
        "hover_u_hz2": u.tolist(),
        "hover_omega_hz": u_to_speed_hz(u).tolist(),
    }


def format_inspection(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`inspect_vehicle`."""
    lines = [
        f"vehicle {info['name']}  ({info['urdf']})",
        f"  mass {info['mass_kg']:.4g} kg, inertia diag "
        + ", ".join(f"{info['inertia_kg_m2'][i][i]:.4g}" for i in range(3))
        + " kg m^2",
        f"  {'rotor':<16}{'position [m]':<28}{'axis':<28}spin  max [rev/s]",
    ]
    for r in info["rotors"]:
        pos = " ".join(f"{x:+.3f}" for x in r["position_m"])
        ax = " ".join(f"{x:+.3f}" for x in r["axis"])
        lines.append(
            f"  {r['name']:<16}{pos:<28}{ax:<28}{r['turning_direction']:<6}{r['max_speed_hz']:.1f}"
        )
    lines.append(
        f"  rank F = {info['rank_F']}, rank M = {info['rank_M']}, rank [F; M] = {info['rank_A']}, "
        f"rank(M F_bar) = {info['rank_M_Fbar']}, cond([F; M]) = {info['cond_A']:.3f}"
    )
    lines.append("  hover u [Hz^2]:    " + " ".join(f"{x:.1f}" for x in info["hover_u_hz2"]))
    lines.append("  hover w [rev/s]:   " + " ".join(f"{x:.2f}" for x in info["hover_omega_hz"]))
    return "\n".join(lines)


def to_json(info: dict[str, Any]) -> str:
    return json.dumps(info)


# --- the sub-command ------------------------------------------------------------------------

NAME = "inspect"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="print a vehicle's allocation and hover solution")
    add_vehicle_args(p, positional=True)
    p.add_argument("--json", action="store_true", help="emit one JSON object")
    return p


def run(args: argparse.Namespace) -> int:
    info = inspect_vehicle(load_vehicle(args.urdf, args.rotor_params))
    print(to_json(info) if args.json else format_inspection(info))
    return 0
