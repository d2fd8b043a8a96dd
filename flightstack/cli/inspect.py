"""``flightstack inspect``: a vehicle's allocation and hover solution."""

from __future__ import annotations

import argparse
import json
import math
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


def rotor_loss_info(vehicle: VehicleModel, max_lost: int = 2) -> dict[str, Any]:
    """JSON-ready rotor-loss analysis (:mod:`dynamics.rotor_loss`): one entry per set of lost
    rotors (none first), with the rotors' names."""
    from dynamics.rotor_loss import rotor_loss_table

    names = [r.name for r in vehicle.rotors]
    weight = vehicle.mass_kg * STANDARD_GRAVITY_M_S2
    cases = []
    for c in rotor_loss_table(vehicle, max_lost, STANDARD_GRAVITY_M_S2):
        u = c.hover_u(weight)
        cases.append({
            "lost": [names[i] for i in c.lost],
            "rank_M": c.rank_M,
            "rank_A": c.rank_A,
            "hoverable_unbounded": bool(c.hoverable_unbounded),
            "hoverable": bool(c.hoverable),
            "least_rotor_share": float(c.interior),
            "thrust_margin": float(c.margin),
            "max_static_force_n": float(c.hover.force_n),
            "hover_direction_B": c.hover.direction_B.tolist(),
            "tilt_deg": None if math.isnan(c.tilt_deg) else float(c.tilt_deg),
            "tilt_azimuth_deg": None if math.isnan(c.tilt_azimuth_deg) else float(c.tilt_azimuth_deg),
            "hover_u_hz2": None if u is None else u.tolist(),
            "lost_wrench_directions": c.lost_wrench.tolist(),
            "controllable": _controllable(c.rank_A, c.lost_wrench),
        })  # fmt: skip
    return {
        "name": vehicle.name,
        "urdf": vehicle.source,
        "mass_kg": vehicle.mass_kg,
        "cases": cases,
    }


WRENCH_AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def _controllable(rank_a: int, lost: Any) -> str:
    """The degrees of freedom left, in words: all six, or which wrench direction is lost."""
    if rank_a == 6:
        return "all six (forces and moments independently)"
    parts = []
    for row in lost:
        terms = [f"{v:+.2f} {WRENCH_AXES[i]}" for i, v in enumerate(row) if abs(v) > 0.05]
        parts.append(" ".join(terms))
    return f"{rank_a} of 6; cannot produce: " + "; ".join(parts)


def format_rotor_loss(info: dict[str, Any]) -> str:
    lines = [
        f"rotor loss: {info['name']}  ({info['urdf']}), {info['mass_kg']:.4g} kg",
        f"  {'lost':<22}{'rank M':>7}{'rank A':>7}  {'hovers':<7}{'margin':>7}{'tilt':>8}"
        f"{'towards':>9}  controllable",
    ]
    for c in info["cases"]:
        lost = ", ".join(c["lost"]) or "(none)"
        tilt = "-" if c["tilt_deg"] is None else f"{c['tilt_deg']:.1f}°"
        level = c["tilt_deg"] is None or c["tilt_deg"] < 0.05
        az = "-" if level else f"{c['tilt_azimuth_deg']:.0f}°"
        hovers = "yes" if c["hoverable"] else ("weak" if c["hoverable_unbounded"] else "no")
        lines.append(
            f"  {lost:<22}{c['rank_M']:>7}{c['rank_A']:>7}  {hovers:<7}{c['thrust_margin']:>7.2f}"
            f"{tilt:>8}{az:>9}  {c['controllable']}"
        )
    lines.append(
        "  hovers: yes = every rotor turning, no moment, and more than the weight within the "
        "rotor limits; weak = Michieletto et al.'s condition holds but the force is too small; "
        "no = it fails (no command with every rotor turning balances the moments). margin: "
        "the largest such force over the weight. tilt: the body's tilt at that hover, "
        "towards the body azimuth given."
    )
    return "\n".join(lines)


# --- the sub-command ------------------------------------------------------------------------

NAME = "inspect"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="print a vehicle's allocation and hover solution")
    add_vehicle_args(p, positional=True)
    p.add_argument("--json", action="store_true", help="emit one JSON object")
    p.add_argument(
        "--rotor-loss",
        action="store_true",
        help="what the vehicle can do with each rotor (and each pair) stopped: static hover, "
        "thrust margin, the attitude it hovers at, the degrees of freedom left; an "
        "under-actuated vehicle is analysed too",
    )
    return p


def run(args: argparse.Namespace) -> int:
    if args.rotor_loss:
        vehicle = load_vehicle(args.urdf, args.rotor_params, check_actuation=False)
        info = rotor_loss_info(vehicle)
        print(to_json(info) if args.json else format_rotor_loss(info))
        return 0
    info = inspect_vehicle(load_vehicle(args.urdf, args.rotor_params))
    print(to_json(info) if args.json else format_inspection(info))
    return 0
