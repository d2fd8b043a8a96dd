"""The noisy tables of the thesis campaign over many seeds: 2 local workers against a Dask
LocalCluster of 2 single-threaded workers, the same runs, one run of this script.

A user sizing a cluster reads the seconds per flight from it: the wall time on N workers is
about (flights x seconds per flight) / N plus the start-up shown here.  The LocalCluster binds
127.0.0.1 only and serves no dashboard.

Run: ``.venv/bin/python bench/bench_seeds.py [--seeds 100] [--policies exact]``
"""

from __future__ import annotations

import argparse
import time

from flightstack.campaign.execute import execute
from flightstack.campaign.plan import plan
from flightstack.runtime.runner import warm_up


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--policies", default="exact", help="comma-separated reference policies")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    warm_up()
    runs, _ = plan(seeds=args.seeds, policies=tuple(args.policies.split(",")))
    noisy = [r for r in runs if r.config.noise and not r.mavlink]
    sim_s = sum(60.0 if r.config.duration_s is None else r.config.duration_s for r in noisy)
    print(f"{len(noisy)} noisy in-process flights ({args.seeds} seeds), ~{sim_s:.0f} s of flight")

    t0 = time.perf_counter()
    local = execute(noisy, workers=args.workers, progress=False)
    wall_local = time.perf_counter() - t0
    failed = sum(1 for r in local.values() if r["error"])
    print(
        f"| {args.workers} local workers (process pool) | {wall_local:.1f} s | "
        f"{wall_local * args.workers / len(noisy):.3f} s per flight per worker | {failed} failed |"
    )

    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(
        n_workers=args.workers, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
        processes=True,
    ) as cluster, Client(cluster):  # fmt: skip
        t_up = time.perf_counter() - t0
        t1 = time.perf_counter()
        dask = execute(noisy, scheduler=cluster.scheduler_address, progress=False)
        wall_dask = time.perf_counter() - t1
    failed = sum(1 for r in dask.values() if r["error"])
    same = all(dask[k]["kpi"] == local[k]["kpi"] for k in local)
    print(
        f"| Dask LocalCluster, {args.workers} workers x 1 thread | {wall_dask:.1f} s "
        f"(+ {t_up:.1f} s start-up) | {wall_dask * args.workers / len(noisy):.3f} s per flight "
        f"per worker | {failed} failed |"
    )
    print(f"same KPIs on both: {same}")


if __name__ == "__main__":
    main()
