"""Soak: one real-time flight of ``--minutes`` (default 30) with both processes watched.

The offboard stack flies NT03 stretched to the whole soak (take-off, the y manoeuvre, then
the circle with its attitude thirds, at 100 Hz; both loops ask for SCHED_FIFO); the vehicle
prints a ``stats`` event every ``--every-s`` seconds.  Beside it the script reads each
process's resident memory from ``/proc``.  It writes ``soak.json``, ``soak.md`` and
``soak.png`` (memory, missed cycles and the round trip against time) into ``--out``.
Run once, not in CI:

``.venv/bin/python bench/bench_soak.py --minutes 30 --out docs/soak``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration.procs import fly  # noqa: E402


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def figure(samples: list[dict], stats: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    t = [s["wall_s"] / 60 for s in samples]
    axes[0].plot(t, [s["offboard_mb"] for s in samples], label="offboard stack")
    axes[0].plot(t, [s["vehicle_mb"] for s in samples], label="vehicle")
    axes[0].set_ylabel("resident memory [MB]")
    axes[0].legend()
    ts = [s["wall_s"] / 60 for s in stats]
    axes[1].step(ts, [s["missed_cycles"] for s in stats], where="post", label="stack missed")
    axes[1].step(ts, [s["late_ticks"] for s in stats], where="post", label="vehicle late")
    axes[1].set_ylabel("cycles (cumulative)")
    axes[1].legend()
    axes[2].plot(ts, [s["round_trip_ms"]["median"] for s in stats], label="median")
    axes[2].plot(ts, [s["round_trip_ms"]["p99"] for s in stats], label="p99")
    axes[2].plot(ts, [s["round_trip_ms"]["max"] for s in stats], ".", label="max")
    axes[2].set_yscale("log")
    axes[2].set_ylabel("round trip per interval [ms]")
    axes[2].set_xlabel("wall time [min]")
    axes[2].legend()
    fig.suptitle("Soak: real-time NT03 (stretched) at 100 Hz, two processes over UDP")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--every-s", type=float, default=30.0)
    parser.add_argument("--out", type=Path, default=Path("docs/soak"))
    args = parser.parse_args()
    duration = args.minutes * 60.0
    rt = ["--rt-priority", "10"]
    samples: list[dict] = []
    t0 = time.monotonic()
    with TemporaryDirectory() as d:
        off, veh = fly(
            Path(d),
            ["--task", "nt03", "--duration-s", str(duration), *rt],
            ["--exit-when-landed", "--stats-interval-s", str(args.every_s), *rt],
            "soak",
        )
        try:
            while off.popen.poll() is None:
                samples.append(
                    {
                        "wall_s": time.monotonic() - t0,
                        "offboard_mb": rss_mb(off.popen.pid),
                        "vehicle_mb": rss_mb(veh.popen.pid),
                    }
                )
                s = samples[-1]
                print(
                    f"[{s['wall_s'] / 60:5.1f} min] RSS offboard {s['offboard_mb']} MB, "
                    f"vehicle {s['vehicle_mb']} MB",
                    flush=True,
                )
                time.sleep(args.every_s)
            rc = off.wait(60)
            veh.wait(120)
        finally:
            off.kill()
            veh.kill()
    events = list(veh.seen)
    while not veh.events.empty():
        events.append(veh.events.get())
    stats = [e for e in events if e.get("event") == "stats"]
    for s in stats:
        s["wall_s"] = s["t_s"]  # vehicle time runs with the wall clock in real time
    final = next(e for e in events if e.get("event") == "exit")["stats"]
    result = off.stdout_json() if rc == 0 else {}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "soak.json").write_text(
        json.dumps(
            {"samples": samples, "stats": stats, "final": final, "offboard": result}, indent=1
        )
    )
    figure(samples, stats, args.out / "soak.png")
    mem = [s for s in samples if s["offboard_mb"] and s["vehicle_mb"]]
    first, last = mem[min(2, len(mem) - 1)], mem[-1]
    rtt = final["round_trip_ms"]
    lines = [
        f"# Soak: {args.minutes:g} minutes of real-time flight",
        "",
        f"`.venv/bin/python bench/bench_soak.py --minutes {args.minutes:g} --out {args.out}`",
        "",
        f"- stack exit code {rc}; {result.get('cycles', 0)} control cycles; "
        f"KPIs ‖e_p‖ {result.get('kpi', {}).get('ep_norm_m', float('nan')):.4f} m, "
        f"e_a {result.get('kpi', {}).get('ea_deg', float('nan')):.3f}°",
        f"- missed cycles {final['missed_cycles']} of {final['commands']} "
        f"({100 * final['missed_cycles'] / max(final['commands'], 1):.4f} %), longest run "
        f"{final['longest_miss_run']}; vehicle late wake-ups {final['late_ticks']}",
        f"- round trip: median {rtt['median']:.3f} ms, p99 {rtt['p99']:.3f} ms, "
        f"p99.9 {rtt['p99_9']:.3f} ms, max {rtt['max']:.2f} ms over {rtt['n']} cycles",
        f"- resident memory from minute {first['wall_s'] / 60:.1f} to {last['wall_s'] / 60:.1f}: "
        f"offboard {first['offboard_mb']:.1f} → {last['offboard_mb']:.1f} MB, vehicle "
        f"{first['vehicle_mb']:.1f} → {last['vehicle_mb']:.1f} MB",
        f"- collector: vehicle {final['gc']}",
        "",
        "![soak](soak.png)",
        "",
    ]
    (args.out / "soak.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
