"""How large a flood each side survives: a real-time NT03 flight while a stranger floods both
the stack's and the vehicle's UDP ports, at rising rates.

Each run is the real-time flight of ``tests/integration/test_fuzz.py`` (two processes, UDP on
127.0.0.1, 100 Hz, ``--duration-s`` of NT03).  Three seconds after OFFBOARD, two sender
processes (one a side) send COMMAND_INT frames, well formed and from the peer's own system
id, at ``RATE`` a second for ``--flood-s`` seconds, from an address that is not the peer's.
Per rate the bench reports what each sender achieved, and whether the flight survived: the
stack flew every cycle of its task (exit 0, no stale-odometry stop), the vehicle counted the
stack's misses, its own late ticks, the oldest odometry the stack judged, and how many of the
flood each side shed unread (``mavlink_bridge.link.StrangerBudget``).  The baseline, in the
same run, is rate 0: the same flight with no flood.

The senders run on the same two cores as the flight (a flood from another machine would cost
only the receive side): the figures are for this machine class with the flood's own cost
included.

Run: ``.venv/bin/python bench/bench_flood.py --rates 0 10000 20000 40000 80000``
(the previous code, for a comparison: ``PYTHONPATH=<its checkout> .venv/bin/python ...``)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration.procs import fly  # noqa: E402

RATE_HZ = 100
COMMAND_INT = 75

# One side's flood: COMMAND_INT (MAV_CMD_USER_1) from system 1, paced in batches of 100.
_SENDER = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as m2
port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
frame = bytes(m2.MAVLink_command_int_message(1, 1, 0, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0,
                                             0.0).pack(m2.MAVLink(None, 1, 191)))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
n, t0 = int(rate * seconds), time.monotonic()
for i in range(n):
    s.sendto(frame, ("127.0.0.1", port))
    if i % 100 == 99:
        time.sleep(max(0.0, t0 + (i + 1) / rate - time.monotonic()))
print(n, time.monotonic() - t0)
"""


def _flood(port: int, rate: float, seconds: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", _SENDER, str(port), str(rate), str(seconds)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip


def one(tmp: Path, rate: float, flight_s: float, flood_s: float) -> dict:
    off, veh = fly(
        tmp,
        ["--task", "nt03", "--rate-hz", str(RATE_HZ), "--duration-s", str(flight_s)],
        ["--rate-hz", str(RATE_HZ), "--exit-when-landed"],
        f"flood{int(rate)}",
    )
    senders: list[subprocess.Popen] = []
    try:
        veh_port = veh.wait_event("started", 60)["local_port"]
        off_port = off.wait_event("listening", 1)["local_port"]
        veh.wait_event("offboard", 60)
        time.sleep(3.0)
        if rate > 0:
            senders = [_flood(p, rate, flood_s) for p in (off_port, veh_port)]
        rc = off.wait(flight_s + 120)
        veh.wait(60)
        sent = []
        for s in senders:
            n, took = s.communicate(timeout=60)[0].split()
            sent.append(int(n) / float(took))
    finally:
        for s in senders:
            s.kill()
        off.kill()
        veh.kill()
    row: dict = {"rate_hz": rate, "stack_exit": rc, "sent_hz": [round(x) for x in sent]}
    exit_event = next((e for e in veh.all_events() if e.get("event") == "exit"), None)
    try:
        result = off.stdout_json()
    except AssertionError:
        result = None
    if result is not None:
        row["cycles_share"] = round(result["cycles"] / (flight_s * RATE_HZ), 4)
        row["oldest_odometry_ms"] = result["odometry_age"]["max_ms"]
        row["stack_shed"] = result["link"].get("shed_by_id", {}).get(str(COMMAND_INT), 0)
        row["ep_norm_m"] = result["kpi"]["ep_norm_m"] if result["kpi"] else None
    if exit_event is not None:
        st = exit_event["stats"]
        if result is not None:
            row["missed_share"] = round(st["missed_cycles"] / max(1, result["cycles"]), 4)
        row["longest_miss_run"] = st["longest_miss_run"]
        row["vehicle_late_ticks"] = st["late_ticks"]
        row["vehicle_shed"] = exit_event["link"].get("shed_by_id", {}).get(str(COMMAND_INT), 0)
    row["stack_said"] = [x.strip() for x in off.err if "stale" in x or "stopped" in x][-1:]
    row["survived"] = bool(
        rc == 0 and result is not None and row["cycles_share"] >= 0.97
        and row.get("missed_share", 1.0) <= 0.02
    )
    return row


def _share(x: float | None) -> str:
    return "-" if x is None else f"{x:.2%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[0, 10_000, 20_000, 40_000, 80_000],
                    help="flood rates to each side [frames/s] (0: the baseline, no flood)")
    ap.add_argument("--duration-s", type=float, default=12.0, help="the flight's NT03 [s]")
    ap.add_argument("--flood-s", type=float, default=4.0, help="how long each flood lasts [s]")
    ap.add_argument("--json", type=Path, help="write the rows here too")
    args = ap.parse_args()
    rows = []
    with TemporaryDirectory() as d:
        for rate in args.rates:
            print(f"flood of {rate:.0f}/s to each side for {args.flood_s} s ...", file=sys.stderr,
                  flush=True)
            row = one(Path(d), rate, args.duration_s, args.flood_s)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print("\n| flood to each side [/s] | sent (stack, vehicle) [/s] | survived | cycles flown | "
          "stack's misses | longest miss run | vehicle late ticks | oldest odometry [ms] | "
          "shed (stack, vehicle) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        sent = ", ".join(str(x) for x in r["sent_hz"]) or "-"
        print(f"| {r['rate_hz']:.0f} | {sent} | {'yes' if r['survived'] else 'no'} | "
              f"{r.get('cycles_share', 0):.1%} | {_share(r.get('missed_share'))} | "
              f"{r.get('longest_miss_run', '-')} | {r.get('vehicle_late_ticks', '-')} | "
              f"{r.get('oldest_odometry_ms') or float('nan'):.1f} | "
              f"{r.get('stack_shed', '-')}, {r.get('vehicle_shed', '-')} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
