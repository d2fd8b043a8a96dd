"""``flightstack experiments``: rerun the thesis' validation campaign and write a report
(``thesis``), or search for the setup that explains the thesis' numbers (``identify``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flightstack.cli.common import UsageError
from flightstack.cli.numbers import COUNT, SEED

NAME = "experiments"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME,
        help="rerun the thesis' validation campaign (thesis) or search for the setup that "
        "explains its numbers (identify)",
    )
    p.add_argument("campaign", choices=("thesis", "identify"))
    p.add_argument("--out", type=Path, default=None, help="report folder (default runs/CAMPAIGN)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="short durations (CI); numbers not comparable. identify: a small space, enumerated",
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
    p.add_argument(
        "--setup",
        type=Path,
        default=None,
        help="thesis: an identified.json of `experiments identify`; its best setup becomes a "
        "fourth column (`identified`) of the numerical tables and claims",
    )
    p.add_argument(
        "--no-spread",
        action="store_true",
        help="thesis: skip the last-bits probe (each run near a stability margin flown again "
        "from an initial state nudged by a few ulps; the report marks what moves)",
    )
    p.add_argument(
        "--compare-to",
        type=Path,
        default=None,
        metavar="REPORT",
        help="thesis: hold the new report's verdicts to another report.md's (a rerun on another "
        "machine against docs/thesis-report/report.md, say): list those that differ, exit 1 if any",
    )
    g = p.add_argument_group("identify")
    g.add_argument(
        "--budget",
        type=COUNT,
        default=None,
        help="setups to score (default 200; --quick 18), then a one-at-a-time sensitivity scan",
    )
    g.add_argument(
        "--tables",
        default="4.3,4.4,4.10,4.11",
        help="thesis tables to fit (in-process numerical tables 4.3-4.16)",
    )
    g.add_argument("--seed", type=SEED, default=0, help="the sampler's seed")
    g.add_argument(
        "--sampler",
        choices=("auto", "tpe", "exhaustive"),
        default="auto",
        help="auto: every setup when the space holds no more than the budget, else Optuna TPE",
    )
    g.add_argument(
        "--no-sensitivity", action="store_true", help="skip the one-at-a-time scan after the search"
    )
    return p


def run(args: argparse.Namespace) -> int:
    args.out = args.out or Path("runs") / args.campaign
    if args.campaign == "identify":
        return run_identify(args)
    return run_thesis(args)


def run_identify(args: argparse.Namespace) -> int:
    from flightstack.campaign.identify import (
        QUICK_BUDGET,
        QUICK_DURATION_S,
        IdentifyError,
        Target,
        parse_tables,
        search,
    )
    from flightstack.campaign.identify_report import write_outputs
    from flightstack.campaign.plan import thesis_values
    from flightstack.campaign.store import ResultStore, StoreError

    if args.setup is not None:
        raise UsageError("--setup belongs to `experiments thesis` (it reads what identify wrote)")
    if args.compare_to is not None:
        raise UsageError("--compare-to belongs to `experiments thesis` (it compares two reports)")
    try:
        tables = parse_tables(args.tables)
    except IdentifyError as exc:
        raise UsageError(str(exc)) from exc
    budget = args.budget or (QUICK_BUDGET if args.quick else 200)
    target = Target(tables, thesis_values(), duration_s=QUICK_DURATION_S if args.quick else None)
    where = f"Dask at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    print(
        f"identify: up to {budget} setups against Tables {', '.join(tables)} on {where}",
        file=sys.stderr,
    )
    try:
        with ResultStore(args.store or args.out / "results.sqlite") as store:
            result = search(
                target,
                budget,
                args.workers,
                args.scheduler,
                store,
                args.quick,
                args.seed,
                args.out,
                sensitivity=not args.no_sensitivity,
                sampler=args.sampler,
            )
    except (StoreError, IdentifyError) as exc:
        raise UsageError(str(exc)) from exc
    report = write_outputs(args.out, result)
    best = result.best(1)
    line = f"best score {best[0].score:.3f} decades" if best else "no setup finished"
    print(
        f"identify: wrote {report} ({len(result.trials)} setups, {line}) in {result.wall_s:.0f} s",
        file=sys.stderr,
    )
    return 130 if result.interrupted else 0


def run_thesis(args: argparse.Namespace) -> int:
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
    other = None
    if args.compare_to is not None:
        try:  # read now: a missing file is found before the campaign flies, not after
            other = args.compare_to.read_text()
        except OSError as exc:
            raise UsageError(
                f"--compare-to: cannot read {args.compare_to}: {exc.strerror}"
            ) from exc
    runs, index = plan(args.quick, args.seeds, policies, protection)
    identified = None
    if args.setup is not None:
        from flightstack.campaign.identify import IDENTIFIED, IdentifyError, add_identified
        from flightstack.campaign.identify_report import load_setup

        try:
            setup, identified = load_setup(args.setup)
        except IdentifyError as exc:
            raise UsageError(f"--setup: {exc}") from exc
        identified["path"] = str(args.setup)
        add_identified(runs, index, setup, args.quick, args.seeds)
        policies = (*policies, IDENTIFIED)
    where = f"Dask at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    print(f"experiments: {len(runs)} runs on {where}", file=sys.stderr)
    t0 = time.perf_counter()
    spread = None
    try:
        with ResultStore(args.store or args.out / "results.sqlite") as store:
            results = execute(
                runs, args.workers, args.scheduler, store=store, rerun_failed=args.rerun_failed
            )
            if not args.no_spread and len(results) == len(runs):
                spread = _last_bits(runs, results, args, store)
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    report = write_report(
        args.out, results, runs, index, args.quick, args.seeds, policies, identified,
        workers=1 if args.scheduler else args.workers, spread=spread,
    )  # fmt: skip
    failed = sum(1 for r in results.values() if r.get("error"))
    print(
        f"experiments: wrote {report} ({len(results)}/{len(runs)} runs, {failed} failed) "
        f"in {time.perf_counter() - t0:.0f} s"
    )
    if other is not None:
        from flightstack.campaign.verdicts import compare

        same, diff = compare(other, report.read_text())
        print(
            f"experiments: verdicts against {args.compare_to}: {same} the same, "
            f"{len(diff)} different" + ("" if diff else " (it draws the same conclusions)")
        )
        for line in diff:
            print(f"  {line}")
        if diff and len(results) == len(runs):
            return 1
    return 0 if len(results) == len(runs) and (spread is not None or args.no_spread) else 130


def _last_bits(runs, results, args: argparse.Namespace, store):
    """The campaign's last-bits probe (flightstack.campaign.sensitivity): each run near a
    margin flown once more, nudged; the sensitive ones under a whole ensemble.  None when
    interrupted (the report then marks nothing, and the command exits 130)."""
    from flightstack.campaign import sensitivity as sens
    from flightstack.campaign.execute import execute

    probes = sens.twins(runs)
    print(
        f"experiments: last bits: {len(probes)} runs near a stability margin flown again "
        "from an initial state nudged by a few ulps",
        file=sys.stderr,
    )
    flown = execute(probes, args.workers, args.scheduler, store=store)
    if len(flown) < len(probes):
        return None
    flagged = sens.sensitive_runs(runs, results, flown)
    more = sens.more_members(flagged)
    print(
        f"experiments: last bits: {len(flagged)} runs move; {len(more)} more nudged flights "
        f"give their spread ({sens.ENSEMBLE} flights each)",
        file=sys.stderr,
    )
    got = execute(more, args.workers, args.scheduler, store=store)
    if len(got) < len(more):
        return None
    return sens.spread(runs, results, {**flown, **got})
