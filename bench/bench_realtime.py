"""Real-time flights, many times: how often does the stack miss a control cycle, and why?

Each run is the real-time NT03 flight of ``make test`` (two processes, UDP on 127.0.0.1, both
asking for SCHED_FIFO) at ``--rate-hz``.  The vehicle reports per run the cycles the stack
missed (it had at least half a period and did not answer), the longest run of misses, its own
late wake-ups, and the odometry -> command round trip.  The baseline, measured in the same
run, is the host's wake-up latency: a process that only sleeps 1 ms in ``select`` under the
same scheduling class, for as long as one flight; every gap above ``3 ms`` is a stall that no
code of ours causes.

With ``--compare-telemetry`` the runs alternate between the vehicle's PX4 telemetry (SYS_STATUS,
ATTITUDE, positions, home, battery at PX4's default rates) and ``--telemetry minimal`` (ODOMETRY
and HEARTBEAT only): the cost of the ground-station streams, with its baseline in the same run.

Run: ``.venv/bin/python bench/bench_realtime.py --runs 20 --rate-hz 250``
or ``.venv/bin/python bench/bench_realtime.py --runs 6 --rate-hz 100 --compare-telemetry``
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration.procs import fly_to_end  # noqa: E402

_WAKEUP_PROBE = r"""
import os, select, sys, time
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
except (AttributeError, PermissionError, OSError):
    pass
end = time.monotonic() + float(sys.argv[1])
last = time.monotonic()
late = []
while last < end:
    select.select([], [], [], 0.001)
    now = time.monotonic()
    late.append(now - last - 0.001)
    last = now
print(" ".join(f"{x * 1e3:.4f}" for x in late))
"""


def wakeup_latency_ms(seconds: float) -> np.ndarray:
    """Late wake-ups (ms) of a 1 ms sleep loop in a fresh process: the host's own jitter."""
    out = subprocess.run(
        [sys.executable, "-c", _WAKEUP_PROBE, str(seconds)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return np.array([float(x) for x in out.split()])


def flight(tmp: Path, name: str, rate_hz: int, telemetry: str = "px4") -> dict:
    rt = ["--rt-priority", "10"]
    off, veh, rc = fly_to_end(
        tmp,
        ["--task", "nt03", "--rate-hz", str(rate_hz), *rt],
        ["--rate-hz", str(rate_hz), "--exit-when-landed", "--telemetry", telemetry, *rt],
        name,
    )
    if rc != 0:
        raise SystemExit(f"offboard failed: {''.join(off.err)[-1000:]}")
    return veh.wait_event("exit", 5)["stats"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--rate-hz", type=int, default=250)
    parser.add_argument("--json", type=Path, default=None, help="write every run's stats here")
    parser.add_argument(
        "--compare-telemetry",
        action="store_true",
        help="alternate PX4 telemetry and --telemetry minimal runs, and compare them",
    )
    args = parser.parse_args()
    if args.compare_telemetry:
        compare_telemetry(args)
        return
    runs = []
    t0 = time.perf_counter()
    with TemporaryDirectory() as d:
        for i in range(args.runs):
            stats = flight(Path(d), f"r{i}", args.rate_hz)
            runs.append(stats)
            rt = stats["round_trip_ms"]
            print(
                f"run {i + 1:>2}/{args.runs}: missed {stats['missed_cycles']:>3} of "
                f"{stats['commands']} (longest run {stats['longest_miss_run']}), vehicle late "
                f"{stats['late_ticks']:>3}, round trip p50 {rt['median']:.3f} p99 {rt['p99']:.3f} "
                f"p99.9 {rt['p99_9']:.3f} max {rt['max']:.2f} ms, gc {stats['gc']} "
                f"[{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )
    base = wakeup_latency_ms(60.0)
    missed = [r["missed_cycles"] for r in runs]
    cycles = [r["commands"] for r in runs]
    print()
    print(f"{args.runs} real-time NT03 flights at {args.rate_hz} Hz ({cycles[0]} cycles each):")
    print(
        f"  runs with zero misses: {sum(m == 0 for m in missed)}/{len(missed)}; misses per run "
        f"median {statistics.median(missed)}, max {max(missed)} "
        f"({100 * max(m / c for m, c in zip(missed, cycles)):.3f} % of cycles); "
        f"longest run of misses {max(r['longest_miss_run'] for r in runs)}"
    )
    late = [r["late_ticks"] for r in runs]
    print(f"  vehicle late wake-ups per run: median {statistics.median(late)}, max {max(late)}")
    for key in ("median", "p99", "p99_9", "max"):
        vals = [r["round_trip_ms"][key] for r in runs]
        print(
            f"  round trip {key:>6}: median over runs {statistics.median(vals):.3f} ms, worst {max(vals):.3f} ms"
        )
    print(
        f"baseline, host wake-up latency of a 1 ms sleep (60 s, SCHED_FIFO): "
        f"p50 {np.median(base):.3f} ms, p99.9 {np.percentile(base, 99.9):.3f} ms, "
        f"max {base.max():.2f} ms, {int((base > 3).sum())} stalls > 3 ms, "
        f"{int((base > 8).sum())} > 8 ms"
    )
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "rate_hz": args.rate_hz}, indent=1))


def compare_telemetry(args: argparse.Namespace) -> None:
    by: dict[str, list[dict]] = {"px4": [], "minimal": []}
    t0 = time.perf_counter()
    with TemporaryDirectory() as d:
        for i in range(args.runs):
            kind = "px4" if i % 2 == 0 else "minimal"
            stats = flight(Path(d), f"r{i}", args.rate_hz, kind)
            by[kind].append(stats)
            rt = stats["round_trip_ms"]
            print(
                f"run {i + 1:>2}/{args.runs} ({kind:>7}): missed {stats['missed_cycles']:>3} of "
                f"{stats['commands']}, round trip p50 {rt['median']:.3f} p99 {rt['p99']:.3f} "
                f"max {rt['max']:.2f} ms [{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )
    print(f"\nNT03 at {args.rate_hz} Hz, {args.runs} real-time flights alternating:")
    print("| telemetry | flights | missed cycles (total) | round trip p50 | p99 | p99.9 | max |")
    print("|---|---|---|---|---|---|---|")
    for kind, runs in by.items():
        if not runs:
            continue
        med = {
            k: statistics.median(r["round_trip_ms"][k] for r in runs)
            for k in ("median", "p99", "p99_9")
        }
        print(
            f"| {kind} | {len(runs)} | {sum(r['missed_cycles'] for r in runs)} of "
            f"{sum(r['commands'] for r in runs)} | {med['median']:.3f} ms | {med['p99']:.3f} ms | "
            f"{med['p99_9']:.3f} ms | {max(r['round_trip_ms']['max'] for r in runs):.2f} ms |"
        )
    if args.json:
        args.json.write_text(json.dumps({"rate_hz": args.rate_hz, **by}, indent=1))


if __name__ == "__main__":
    main()
