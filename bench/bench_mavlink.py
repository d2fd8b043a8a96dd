"""MAVLink benchmarks with real processes on 127.0.0.1.

* odometry -> command round trip (median, p99) measured by the vehicle, real-time mode, at
  100 Hz and 250 Hz (NT03 for ``--seconds`` of flight);
* wall time of the full NT03 (60 s of flight) in lockstep at 100 Hz, beside the same
  configuration flown in process (the baseline without MAVLink).

Run: ``.venv/bin/python bench/bench_mavlink.py [--seconds 20] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flightstack.runtime.runner import physics_nt03, run_closed_loop  # noqa: E402
from tests.integration.procs import fly  # noqa: E402


def _run(
    tmp: Path, name: str, rate: int, seconds: float | None, lockstep: bool
) -> tuple[float, dict]:
    off_args = ["--task", "nt03", "--rate-hz", str(rate)] + (
        [] if seconds is None else ["--duration-s", str(seconds)]
    )
    veh_args = ["--rate-hz", str(rate), "--exit-when-landed"] + (["--lockstep"] if lockstep else [])
    t0 = time.perf_counter()
    off, veh = fly(tmp, off_args, veh_args, name)
    try:
        rc = off.wait(600)
        wall = time.perf_counter() - t0
        veh.wait(120)
    finally:
        off.kill()
        veh.kill()
    if rc != 0:
        raise SystemExit(f"offboard failed: {''.join(off.err)[-1000:]}")
    return wall, veh.wait_event("exit", 5)["stats"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with TemporaryDirectory() as d:
        tmp = Path(d)
        for rate in (100, 250):
            _, stats = _run(tmp, f"rt{rate}", rate, args.seconds, lockstep=False)
            rt = stats["round_trip_ms"]
            print(
                f"real time {rate:>3} Hz: odometry->command round trip median {rt['median']:.3f} ms, "
                f"p99 {rt['p99']:.3f} ms over {rt['n']} cycles; missed cycles {stats['missed_cycles']}"
            )
        walls = [_run(tmp, f"ls{i}", 100, None, lockstep=True)[0] for i in range(args.repeats)]
        base = []
        for _ in range(args.repeats):
            r = run_closed_loop(physics_nt03("hc"))
            base.append(r.wall_s)
        print(
            f"NT03 lockstep 100 Hz over MAVLink: median wall {statistics.median(walls):.2f} s "
            f"(includes process start-up and the landing) for 60 s of flight"
        )
        print(
            f"NT03 same configuration in process (baseline): median wall {statistics.median(base):.2f} s"
        )


if __name__ == "__main__":
    main()
