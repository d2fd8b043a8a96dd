"""How far the recorded flights of the suite move with their last bits: the source of the
golden tests' tolerances.

``python -m tests.spread`` flies every recorded flight (``tests/data/laws_golden.json`` and the
KPIs of ``tests/unit/test_aero.py``) from its initial state and from ``--nudges`` states moved
by a few ulps (:func:`flightstack.runtime.runner.nudged_state`), and prints, per flight, the
largest difference of a nudged flight from the plain one (the spread: what the last bits of
one machine's rounding grow to along that flight) and the plain flight's difference from the
recorded numbers (what this machine's CPU, BLAS kernels and compiler change).  Run it under
other ``OPENBLAS_CORETYPE``, ``NUMBA_CPU_NAME`` or ``NPY_DISABLE_CPU_FEATURES`` settings to
see the second figure move within the first.  ``--json`` keeps a run's figures; ``--write-from`` turns the
figures of several runs into the tolerances (:data:`SAFETY` times the largest figure, at least
:data:`FLOOR_REL` of the largest recorded value) stored beside the recorded numbers, with
where they come from.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.runtime.runner import RunConfig, physics_nt03, run_closed_loop
from tests.conftest import DATA

GOLDEN = DATA / "laws_golden.json"
AERO = DATA / "aero_kpis.json"
# a tolerance is this many times the largest spread the nudges showed
SAFETY = 100.0
# and never below this share of the largest recorded value (a few hundred ulps of it)
FLOOR_REL = 1e-13


def golden_run(case: dict[str, Any], nudge: int = 0):
    """The flight behind one entry of laws_golden.json."""
    return run_closed_loop(
        RunConfig(
            task="nt01",
            duration_s=12.5,
            actuator_protection=False,
            engine="pinocchio",
            nudge=nudge,
            **case["config"],
        )  # fmt: skip
    )


def aero_config(controller: str, nudge: int = 0) -> RunConfig:
    """Physics NT03 with every effect off, on the Pinocchio engine (test_aero's flight)."""
    cfg = physics_nt03(controller, aero=False)
    return dataclasses.replace(cfg, engine="pinocchio", nudge=nudge)


def _golden_spread(name: str, case: dict[str, Any], nudges: int) -> dict[str, float]:
    rows = case["rows"]
    plain = golden_run(case)
    u0, p0 = plain.u_hz2[rows], plain.p_W[-1]
    spread_u = spread_p = 0.0
    for k in range(1, nudges + 1):
        r = golden_run(case, k)
        spread_u = max(spread_u, float(np.max(np.abs(r.u_hz2[rows] - u0))))
        spread_p = max(spread_p, float(np.max(np.abs(r.p_W[-1] - p0))))
    return {
        "spread_u_hz2": spread_u,
        "spread_p_m": spread_p,
        "vs_recorded_u_hz2": float(np.max(np.abs(u0 - np.array(case["u_hz2"])))),
        "vs_recorded_p_m": float(np.max(np.abs(p0 - np.array(case["p_W_end"])))),
        "max_u_hz2": float(np.max(np.abs(case["u_hz2"]))),
    }


def _aero_spread(controller: str, want: dict[str, float], nudges: int) -> dict[str, float]:
    k0 = run_closed_loop(aero_config(controller)).kpi
    assert k0 is not None
    spread = {"ep_norm_m": 0.0, "ea_deg": 0.0}
    for k in range(1, nudges + 1):
        kk = run_closed_loop(aero_config(controller, k)).kpi
        assert kk is not None
        for col in spread:
            spread[col] = max(spread[col], abs(getattr(kk, col) - getattr(k0, col)))
    return {
        **{f"spread_{c}": v for c, v in spread.items()},
        **{f"vs_recorded_{c}": abs(getattr(k0, c) - want[c]) for c in spread},
    }


def tolerance(seen: float, largest: float) -> float:
    """:data:`SAFETY` times the largest difference seen, at least :data:`FLOOR_REL` of the
    largest value."""
    return max(SAFETY * seen, FLOOR_REL * largest)


SETTINGS = ("OPENBLAS_CORETYPE", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NPY_DISABLE_CPU_FEATURES")


def measure(names: list[str], nudges: int) -> dict[str, Any]:
    """The spreads and differences from the recorded numbers of ``names``, under this
    process's settings (printed as they come)."""
    golden = json.loads(GOLDEN.read_text())
    aero = json.loads(AERO.read_text())
    out: dict[str, Any] = {
        "settings": {k: os.environ[k] for k in SETTINGS if k in os.environ},
        "nudges": nudges,
        "flights": {},
    }
    for name in names:
        if name.startswith("aero/"):
            c = name.split("/", 1)[1]
            s = _aero_spread(c, aero[c]["kpi"], nudges)
        else:
            s = _golden_spread(name, golden[name], nudges)
        out["flights"][name] = s
        print(name, " ".join(f"{k}={v:.3g}" for k, v in s.items()), flush=True)
    return out


def write_tolerances(measurements: list[dict[str, Any]]) -> None:
    """Each recorded flight's tolerance from the largest spread or difference any of the
    ``measurements`` saw, with where it comes from."""
    golden = json.loads(GOLDEN.read_text())
    aero = json.loads(AERO.read_text())
    runs = "; ".join(
        ", ".join(f"{k}={v}" for k, v in m["settings"].items()) or "the machine's own settings"
        for m in measurements
    )
    how = (
        f"{SAFETY:g} x the largest difference seen between this flight and the same flight "
        f"nudged by a few ulps ({max(m['nudges'] for m in measurements)} nudges) or flown on "
        f"other BLAS kernels and CPU settings ({runs}), at least {FLOOR_REL:g} of the largest "
        "value (python -m tests.spread)"
    )

    def seen(name: str, col: str) -> float:
        return max(
            max(
                m["flights"][name].get(f"spread_{col}", 0.0),
                m["flights"][name][f"vs_recorded_{col}"],
            )
            for m in measurements
            if name in m["flights"]
        )

    for name, entry in golden.items():
        entry["tolerance_u_hz2"] = tolerance(
            seen(name, "u_hz2"), float(np.max(np.abs(entry["u_hz2"])))
        )
        entry["tolerance_p_m"] = tolerance(seen(name, "p_m"), 1.0)
        entry["tolerance_from"] = how
    for c, entry in aero.items():
        entry["tolerance"] = {
            col: tolerance(seen(f"aero/{c}", col), entry["kpi"][col]) for col in entry["kpi"]
        }
        entry["tolerance_from"] = how
    GOLDEN.write_text(json.dumps(golden, indent=0) + "\n")
    AERO.write_text(json.dumps(aero, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.spread", description=__doc__.split("\n")[0])
    ap.add_argument("--nudges", type=int, default=3, help="nudged flights per recorded flight")
    ap.add_argument("--only", default=None, help="comma-separated flight names (default: all)")
    ap.add_argument("--json", type=Path, default=None, help="write the measurements here")
    ap.add_argument(
        "--write-from",
        type=Path,
        nargs="+",
        default=None,
        help="measurements (--json files) whose largest figures become the tolerances",
    )
    args = ap.parse_args(argv)
    if args.write_from:
        write_tolerances([json.loads(p.read_text()) for p in args.write_from])
        print(f"wrote the tolerances into {GOLDEN.name} and {AERO.name}", file=sys.stderr)
        return 0
    golden = json.loads(GOLDEN.read_text())
    aero = json.loads(AERO.read_text())
    names = args.only.split(",") if args.only else sorted(golden) + [f"aero/{c}" for c in aero]
    result = measure(names, args.nudges)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
