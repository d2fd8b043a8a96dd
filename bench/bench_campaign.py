"""Wall time of the whole thesis campaign, as a user runs it: ``flightstack experiments thesis
--workers N`` in a fresh folder (empty results store), process start and report included.

Run: ``.venv/bin/python bench/bench_campaign.py [--repeat 3] [--workers 2] [--quick]
[--setup docs/thesis-report/identify/identified.json] [--baseline CHECKOUT] [--no-spread-too]``

``--no-spread-too`` times this checkout with ``--no-spread`` as well (the campaign without its
last-bits probe), alternating, to give the probe's cost.

``--baseline CHECKOUT`` times the same command from another checkout of the repository too
(its packages first on ``PYTHONPATH``), alternating with this one, so that both medians come
from the same session; nothing else should run on the machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent  # this checkout


def _campaign(args: argparse.Namespace, checkout: str | None, flags: tuple[str, ...] = ()) -> float:
    # run from a neutral folder: `python -m` puts the working directory ahead of PYTHONPATH
    env = dict(os.environ)
    root = str(Path(checkout).resolve()) if checkout else str(HERE)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    setup = ["--setup", str(Path(args.setup).resolve())] if args.setup else []
    extra = (["--quick"] if args.quick else []) + setup + list(flags)
    with tempfile.TemporaryDirectory(prefix="hr01-bench-campaign-") as d:
        cmd = [sys.executable, "-m", "flightstack", "experiments", "thesis", "--out", d,
               "--workers", str(args.workers), *extra]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, cwd=d, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            sys.exit(f"campaign failed ({checkout or 'this checkout'}): {proc.stderr[-800:]}")
        summary = proc.stdout.strip().splitlines()[-1]
    label = ("baseline" if checkout else "this") + "".join(f" {f}" for f in flags)
    print(f"  {label:<20} {wall:6.1f} s  {summary}", flush=True)
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--setup", help="an identified.json: the identified column too")
    parser.add_argument("--baseline", help="another checkout to time alongside")
    parser.add_argument(
        "--no-spread-too", action="store_true", help="this checkout with --no-spread too"
    )
    args = parser.parse_args()
    if args.baseline and not (Path(args.baseline) / "flightstack").is_dir():
        sys.exit(f"--baseline {args.baseline}: not a checkout of this repository")
    if args.setup and not Path(args.setup).is_file():
        sys.exit(f"--setup {args.setup}: no such file")
    kinds: list[tuple[str | None, tuple[str, ...]]] = [(None, ())]
    if args.no_spread_too:
        kinds.append((None, ("--no-spread",)))
    if args.baseline:
        kinds.append((args.baseline, ()))
    walls: dict[tuple[str | None, tuple[str, ...]], list[float]] = {k: [] for k in kinds}
    for k, _ in kinds:  # one flight of each first: kernels compiled into each checkout's cache
        _campaign(argparse.Namespace(**{**vars(args), "quick": True}), k)
    for _ in range(args.repeat):
        for k, flags in kinds:
            walls[(k, flags)].append(_campaign(args, k, flags))
    what = "quick" if args.quick else "full"
    for (k, flags), w in walls.items():
        who = ("baseline " + k if k else "this checkout") + "".join(f" {f}" for f in flags)
        print(
            f"{what} campaign, {args.workers} workers, {who}: "
            f"median {statistics.median(w):.1f} s ({', '.join(f'{x:.1f}' for x in w)})"
        )


if __name__ == "__main__":
    main()
