"""Link quality: real-time NT03 flights over a lossy, late link, for hc and fc.

A sweep of odometry loss {0, 1, 5, 10, 20 %} x one-way odometry latency {0, 5, 10, 20, 50 ms}
(the vehicle's ``--loss`` and ``--latency-ms``), each an NT03 flight in real time at 100 Hz
through two processes over UDP on 127.0.0.1, on the per-motor path.  Records ‖e_p‖, e_a and
which failsafe fired, and writes a table (``link.md``), the raw results (``link.json``) and a
figure (``link.png``) into ``--out``.  Flights run ``--parallel`` at a time (each uses a few
per cent of a core at 100 Hz).  Not part of ``make test`` (it takes ~20 minutes); the test
suite flies two points of it.

Run: ``.venv/bin/python bench/bench_link.py --out docs/link-quality``
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration.procs import link_flight  # noqa: E402

LOSSES = (0.0, 0.01, 0.05, 0.10, 0.20)
LATENCIES_MS = (0.0, 5.0, 10.0, 20.0, 50.0)
CONTROLLERS = ("hc", "fc")
FLIES_EP_M = 0.10  # a flight "flies" when it completes, no failsafe fires and mean ‖e_p‖ < 10 cm


def flies(r: dict) -> bool:
    return (
        r["exit_code"] == 0
        and not r["vehicle_failsafe"]
        and r["kpi"] is not None
        and r["kpi"]["ep_norm_m"] < FLIES_EP_M
    )


def cell(r: dict) -> str:
    if r["kpi"] is None or r["exit_code"] != 0:
        why = "stale-odometry stop" if r["stale_odometry_stop"] else f"exit {r['exit_code']}"
        return f"failed ({why})"
    k = r["kpi"]
    mark = "" if flies(r) else " ✗"
    fs = " FS" if r["vehicle_failsafe"] else ""
    return f"{k['ep_norm_m'] * 100:.1f} cm / {k['ea_deg']:.2f}°{fs}{mark}"


def table(results: list[dict], controller: str) -> list[str]:
    rows = {(r["loss"], r["latency_ms"]): r for r in results if r["controller"] == controller}
    head = "| loss \\ latency | " + " | ".join(f"{x:g} ms" for x in LATENCIES_MS) + " |"
    out = [head, "|" + "---|" * (len(LATENCIES_MS) + 1)]
    for loss in LOSSES:
        cells = [cell(rows[(loss, lat)]) if (loss, lat) in rows else "—" for lat in LATENCIES_MS]
        out.append(f"| {loss * 100:g} % | " + " | ".join(cells) + " |")
    return out


def worst_flown(results: list[dict], controller: str) -> str:
    ok = [r for r in results if r["controller"] == controller and flies(r)]
    if not ok:
        return "none"
    lat = max(r["latency_ms"] for r in ok)
    at_max_lat = [r["loss"] for r in ok if r["latency_ms"] == lat]
    loss = max(r["loss"] for r in ok)
    at_max_loss = [r["latency_ms"] for r in ok if r["loss"] == loss]
    return (
        f"up to {lat:g} ms latency (with loss up to {max(at_max_lat) * 100:g} %) and up to "
        f"{loss * 100:g} % loss (with latency up to {max(at_max_loss):g} ms)"
    )


def figure(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, 2, figsize=(10, 8), constrained_layout=True)
    for col, controller in enumerate(CONTROLLERS):
        for row, (key, label, scale) in enumerate(
            (("ep_norm_m", "mean ‖e_p‖ [cm]", 100.0), ("ea_deg", "mean e_a [deg]", 1.0))
        ):
            grid = np.full((len(LOSSES), len(LATENCIES_MS)), np.nan)
            for r in results:
                if r["controller"] == controller and r["kpi"] and r["exit_code"] == 0:
                    i, j = LOSSES.index(r["loss"]), LATENCIES_MS.index(r["latency_ms"])
                    grid[i, j] = r["kpi"][key] * scale
            ax = axes[row, col]
            im = ax.imshow(np.log10(grid), origin="lower", cmap="viridis", aspect="auto")
            for i, j in itertools.product(range(len(LOSSES)), range(len(LATENCIES_MS))):
                text = "fail" if np.isnan(grid[i, j]) else f"{grid[i, j]:.2g}"
                ax.text(j, i, text, ha="center", va="center", color="w", fontsize=8)
            ax.set_xticks(range(len(LATENCIES_MS)), [f"{x:g}" for x in LATENCIES_MS])
            ax.set_yticks(range(len(LOSSES)), [f"{x * 100:g}" for x in LOSSES])
            ax.set_xlabel("one-way odometry latency [ms]")
            ax.set_ylabel("odometry loss [%]")
            ax.set_title(f"{controller}: {label}")
            fig.colorbar(im, ax=ax, label=f"log10 {label}")
    fig.suptitle("NT03 in real time at 100 Hz over a lossy, late link (per-motor path)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(results: list[dict], out: Path, wall_s: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "link.json").write_text(json.dumps(results, indent=1))
    figure(results, out / "link.png")
    lines = [
        "# Link quality: NT03 in real time over a lossy, late link",
        "",
        "Produced by `.venv/bin/python bench/bench_link.py --out docs/link-quality` "
        f"({len(results)} flights, {wall_s / 60:.0f} min on the 2-core development machine).",
        "Each cell: mean ‖e_p‖ / mean e_a over the 60 s task; `FS` = the vehicle's no-command",
        "failsafe fired; `✗` = does not fly by the criterion (completes, no failsafe, ‖e_p‖ < 10 cm).",
        "Loss and latency act on the vehicle's ODOMETRY (each lost sample is a cycle without a",
        "command); the commands travel without added delay.",
        "",
    ]
    for controller in CONTROLLERS:
        lines += [f"## {controller}", "", *table(results, controller), ""]
        lines += [f"Worst link {controller} still flies: {worst_flown(results, controller)}.", ""]
    lines += ["![link sweep](link.png)", ""]
    (out / "link.md").write_text("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/link-quality"))
    parser.add_argument("--parallel", type=int, default=3)
    parser.add_argument("--duration-s", type=float, default=None, help="shorten NT03 (tries)")
    args = parser.parse_args()
    grid = list(itertools.product(CONTROLLERS, LOSSES, LATENCIES_MS))
    results: list[dict] = []
    t0 = time.perf_counter()
    with TemporaryDirectory() as d, ThreadPoolExecutor(args.parallel) as pool:
        futures = [
            pool.submit(
                link_flight, Path(d), f"{c}_{loss}_{lat}", c, loss, lat, 100, args.duration_s
            )
            for c, loss, lat in grid
        ]
        try:
            for i, f in enumerate(futures):
                r = f.result()
                results.append(r)
                print(
                    f"[{i + 1}/{len(grid)} {time.perf_counter() - t0:.0f} s] {r['controller']} "
                    f"loss {r['loss'] * 100:g} % latency {r['latency_ms']:g} ms: {cell(r)}",
                    flush=True,
                )
        except KeyboardInterrupt:
            print("interrupted: writing what finished", file=sys.stderr)
            for f in futures:
                f.cancel()
        finally:
            write(results, args.out, time.perf_counter() - t0)
    print(f"wrote {args.out / 'link.md'}")


if __name__ == "__main__":
    main()
