"""``flightstack experiments``: rerun the thesis' validation campaign and write a report."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flightstack.cli.common import UsageError
from flightstack.cli.numbers import COUNT

NAME = "experiments"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="rerun the thesis' validation campaign and write a report")
    p.add_argument("campaign", choices=("thesis",))
    p.add_argument("--out", type=Path, default=Path("runs/thesis"), help="report folder")
    p.add_argument(
        "--quick", action="store_true", help="short durations (CI); numbers not comparable"
    )
    p.add_argument(
        "--seeds", type=COUNT, default=1, help="seeds per noisy run (mean ± std in the report)"
    )
    p.add_argument("--workers", type=COUNT, default=2, help="local processes (1: serial)")
    p.add_argument(
        "--scheduler", default=None, help="Dask scheduler address, e.g. tcp://10.0.0.5:8786"
    )
    p.add_argument(
        "--policies", default="exact,numeric,smooth", help="reference-derivative policies"
    )
    p.add_argument(
        "--actuator-protection",
        choices=("auto", "on", "off"),
        default="auto",
        help="auto: on in the runs whose rotors saturate or lag (the physics flights), off in "
        "the ideal numerical tables; on/off: every run (the actuator table keeps both)",
    )
    p.add_argument(
        "--store",
        type=Path,
        default=None,
        help="results store (SQLite; default OUT/results.sqlite): runs it holds are not flown again",
    )
    p.add_argument(
        "--rerun-failed", action="store_true", help="fly again the runs the store holds as failed"
    )
    return p


def run(args: argparse.Namespace) -> int:
    from flightstack.campaign.execute import execute
    from flightstack.campaign.plan import plan
    from flightstack.campaign.report import write_report
    from flightstack.campaign.store import ResultStore, StoreError
    from flightstack.tasks import REFERENCE_POLICIES

    policies = tuple(p.strip() for p in args.policies.split(",") if p.strip())
    unknown = [p for p in policies if p not in REFERENCE_POLICIES]
    if unknown or not policies:
        raise UsageError(
            f"--policies: unknown {unknown or 'empty list'}; choose from {', '.join(REFERENCE_POLICIES)}"
        )
    protection = {"auto": None, "on": True, "off": False}[args.actuator_protection]
    runs, index = plan(args.quick, args.seeds, policies, protection)
    where = f"Dask at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    print(f"experiments: {len(runs)} runs on {where}", file=sys.stderr)
    t0 = time.perf_counter()
    try:
        with ResultStore(args.store or args.out / "results.sqlite") as store:
            results = execute(
                runs, args.workers, args.scheduler, store=store, rerun_failed=args.rerun_failed
            )
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    report = write_report(args.out, results, runs, index, args.quick, args.seeds, policies)
    failed = sum(1 for r in results.values() if r.get("error"))
    print(
        f"experiments: wrote {report} ({len(results)}/{len(runs)} runs, {failed} failed) "
        f"in {time.perf_counter() - t0:.0f} s"
    )
    return 0 if len(results) == len(runs) else 130
