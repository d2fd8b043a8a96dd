"""NT03 through the MAVLink vehicle in lockstep at 100 Hz: the wall time of a whole flight.

Run: ``.venv/bin/python bench/bench_lockstep.py [--repeat 5] [--controller hc]``

Two figures per flight: ``mavlink_flight``'s own wall (from the stack's start to its exit, the
campaign's figure) and the whole call (both processes started, the vehicle's landing and exit
included).  Medians of ``--repeat`` flights, nothing else should run on the machine.  To time
another version of the code, run it from that checkout: ``PYTHONPATH=CHECKOUT python
bench/bench_lockstep.py`` (the child processes inherit the path).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from flightstack.runtime.two_process import mavlink_flight


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--controller", default="hc")
    args = parser.parse_args()
    # one flight first: a checkout whose kernels are not yet in its cache compiles them here
    with tempfile.TemporaryDirectory() as d:
        mavlink_flight(Path(d), args.controller, "nt03")
    walls, whole = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            _, _, wall = mavlink_flight(Path(d), args.controller, "nt03")
            whole.append(time.perf_counter() - t0)
            walls.append(wall)
    print(f"NT03 lockstep, {args.controller}, 100 Hz, {args.repeat} flights")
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
