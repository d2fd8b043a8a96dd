"""Wall time of the thesis campaign with 1 and 2 local workers.

Run: ``.venv/bin/python bench/bench_campaign.py [--quick] [--workers 1,2]``
(the full campaign takes several minutes per worker count on a 2-core machine).
"""

from __future__ import annotations

import argparse
import time

from flightstack.campaign.execute import execute
from flightstack.campaign.plan import plan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--workers", default="1,2")
    args = parser.parse_args()
    runs, _ = plan(quick=args.quick)
    for w in (int(x) for x in args.workers.split(",")):
        t0 = time.perf_counter()
        results = execute(runs, workers=w, progress=False)
        wall = time.perf_counter() - t0
        failed = sum(1 for r in results.values() if r["error"])
        print(
            f"{'quick' if args.quick else 'full'} campaign, {len(runs)} runs, {w} worker(s): wall {wall:.1f} s "
            f"({failed} failed)"
        )


if __name__ == "__main__":
    main()
