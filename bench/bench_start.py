"""What a MAVLink flight costs before it flies: short lockstep flights, wall and CPU.

Run: ``.venv/bin/python bench/bench_start.py [--repeat 3] [--duration-s 0.5]``

A 0.5-s lockstep NT03 (hc, 100 Hz) is almost all fixed cost: two processes started, their
imports, their kernels loaded from Numba's cache, the handshake, the prestream, the landing
and the exits. The figures are medians of ``--repeat`` flights: the whole call's wall time and
the CPU time of both child processes (user + system, from ``getrusage``), which a busy host
stretches less than the wall. Every test and campaign row that flies over MAVLink pays this
once per flight. To compare two versions, alternate them in the same run (``PYTHONPATH`` set
to each checkout, as ``bench/bench_lockstep.py`` says).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import flightstack.cli  # noqa: F401 - registers the entry point
from flightstack.runtime.two_process import mavlink_flight


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration-s", type=float, default=0.5)
    args = parser.parse_args()
    if args.repeat < 1 or args.duration_s <= 0:
        raise SystemExit("--repeat must be at least 1 and --duration-s positive")
    os.chdir(tempfile.gettempdir())
    walls, cpus = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as d:
            cpu0, t0 = _children_cpu_s(), time.perf_counter()
            mavlink_flight(Path(d), "hc", "nt03", "physics", 100.0, args.duration_s)
            walls.append(time.perf_counter() - t0)
            cpus.append(_children_cpu_s() - cpu0)
    print(
        f"{args.duration_s:g}-s lockstep NT03, {args.repeat} flights: wall median "
        f"{statistics.median(walls):.2f} s, CPU of both processes median "
        f"{statistics.median(cpus):.2f} s"
    )


if __name__ == "__main__":
    main()
