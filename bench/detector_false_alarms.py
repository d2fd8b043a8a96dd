"""The residual detector over every fault-free in-process run of the thesis campaign.

Each run of ``plan(policies=("exact",))`` that flies in process and stops no rotor is flown,
then the rotor-loss residual detector (``flightstack/fault.py``) runs over what a motion
capture would have seen of it (Table 4.12 noise on the logged states) and the controller's
commands, with the run's motor lag, saturation and command delay: the acceptance of issue 27
is that none raises an alarm. Prints one line per alarm and the closest calls.

    .venv/bin/python bench/detector_false_alarms.py [--workers 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dynamics.vehicle import default_urdf_path, load_vehicle  # noqa: E402
from flightstack.campaign.plan import plan  # noqa: E402
from flightstack.fault import detect_in_flight  # noqa: E402
from flightstack.runtime.runner import RunConfig, run_closed_loop  # noqa: E402


def describe(cfg: RunConfig) -> str:
    """The fields of a run that differ from RunConfig's defaults."""
    base = RunConfig()
    return " ".join(
        f"{f.name}={getattr(cfg, f.name)}"
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(base, f.name)
    )


def judge(item: tuple[str, RunConfig]) -> dict[str, Any]:
    _, cfg = item
    key = describe(cfg)
    vehicle = load_vehicle(cfg.urdf or default_urdf_path())
    res = run_closed_loop(cfg, vehicle)
    det = detect_in_flight(vehicle, cfg, res)  # the same judgement as tests/unit/test_fault.py
    d = det.detection
    return {
        "key": key,
        "controller": cfg.controller,
        "task": cfg.task,
        "alarm": None if d is None else {"rotor": d.rotor + 1, "t_s": round(d.t_s, 3)},
        "peak_isolation": round(det.peak_isolation, 3),
        "flown_s": round(float(res.t_s[-1]), 2),
        "diverged": res.diverged,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    runs, _ = plan(policies=("exact",))
    items = [(r.key, r.config) for r in runs if not r.mavlink and not r.config.rotor_failures]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        out = []
        for k, row in enumerate(pool.map(judge, items, chunksize=2), 1):
            out.append(row)
            if row["alarm"]:
                print(
                    f"ALARM {row['key']}: rotor {row['alarm']['rotor']} at {row['alarm']['t_s']} s"
                )
            if k % 20 == 0:
                print(f"{k}/{len(items)} runs judged", file=sys.stderr)
    wall = time.perf_counter() - t0
    alarms = [r for r in out if r["alarm"]]
    # the closest calls among the flights that flew (a diverging one's residual means nothing)
    closest = sorted((r for r in out if not r["diverged"]), key=lambda r: -r["peak_isolation"])[:5]
    print(
        f"{len(items)} fault-free runs, {len(alarms)} alarms, {wall:.0f} s on {args.workers} workers"
    )
    for r in closest:
        print(
            f"  closest: {r['key']} peak isolation {r['peak_isolation']} (diverged: {r['diverged']})"
        )
    if args.json:
        args.json.write_text(json.dumps({"runs": out, "wall_s": round(wall, 1)}, indent=1))
    return 1 if alarms else 0


if __name__ == "__main__":
    raise SystemExit(main())
