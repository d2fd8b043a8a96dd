"""NT03 through the MAVLink vehicle in lockstep at 100 Hz: the wall time of a whole flight.

Run: ``.venv/bin/python bench/bench_lockstep.py [--repeat 5] [--controller hc]
[--setpoint motors|attitude] [--start exec|fork]``

Two figures per flight: ``mavlink_flight``'s own wall (from the stack's start to its exit, the
campaign's figure) and the whole call (both processes started, the vehicle's landing and exit
included).  Medians of ``--repeat`` flights, nothing else should run on the machine.  To time
another version of the code, run it from that checkout: ``PYTHONPATH=CHECKOUT python
bench/bench_lockstep.py`` (the child processes inherit the path; the flights run from a
temporary folder, since ``python -m`` would put the working directory ahead of it).
``--start fork`` starts both processes as copies of this one (the campaign's way).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import flightstack.cli  # noqa: F401 - registers the entry point a forked copy runs
from flightstack.runtime.two_process import START_METHODS, mavlink_flight, prepare_fork


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--controller", default="hc")
    parser.add_argument("--setpoint", choices=("motors", "attitude"), default="motors")
    parser.add_argument("--start", choices=START_METHODS, default="exec")
    parser.add_argument(
        "--odometry", choices=("estimate", "truth"), default="estimate",
        help="the vehicle's ODOMETRY: PX4's estimator on the forwarded motion capture, or truth",
    )  # fmt: skip
    args = parser.parse_args()
    os.chdir(tempfile.gettempdir())
    if args.start == "fork" and not prepare_fork():
        raise SystemExit("--start fork: this platform cannot fork")

    def flight(d: str) -> float:
        return mavlink_flight(
            Path(d), args.controller, "nt03", setpoint=args.setpoint, start=args.start,
            odometry=args.odometry,
        )[2]  # fmt: skip

    # one flight first: a checkout whose kernels are not yet in its cache compiles them here
    with tempfile.TemporaryDirectory() as d:
        flight(d)
    walls, whole = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            walls.append(flight(d))
            whole.append(time.perf_counter() - t0)
    print(
        f"NT03 lockstep, {args.controller}, {args.setpoint} path, {args.start} start, 100 Hz, "
        f"odometry {args.odometry}, {args.repeat} flights"
    )
    print(
        f"  mavlink_flight wall: median {statistics.median(walls):.2f} s "
        f"({', '.join(f'{w:.2f}' for w in walls)})"
    )
    print(
        f"  whole call:          median {statistics.median(whole):.2f} s "
        f"({', '.join(f'{w:.2f}' for w in whole)})"
    )


if __name__ == "__main__":
    main()
