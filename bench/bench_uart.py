"""The serial link budget: both setpoint paths in real time over the 921 600-baud UART emulation.

Four real-time NT03 flights (two processes, SCHED_FIFO): {motors, attitude} x {100, 250 Hz},
the vehicle with ``--baud 921600`` (8N1, 1500-byte buffers, whole messages dropped when full)
and its default PX4 telemetry.  Per flight: the stack's link utilisation each way (bytes per
second of vehicle time and their share of the line), the messages the UART dropped, the missed
cycles, the round trip (which now includes the serialisation of ODOMETRY, ~2.7 ms at this
rate) and the tracking.  The baseline in the same run is the same flight without ``--baud``.

Run: ``.venv/bin/python bench/bench_uart.py``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration.procs import fly_to_end  # noqa: E402


def flight(tmp: Path, name: str, setpoint: str, rate_hz: int, baud: int | None) -> dict:
    rt = ["--rt-priority", "10"]
    veh = ["--rate-hz", str(rate_hz), "--exit-when-landed", *rt]
    if baud:
        veh += ["--baud", str(baud)]
    off, v, rc = fly_to_end(
        tmp, ["--task", "nt03", "--rate-hz", str(rate_hz), "--setpoint", setpoint, *rt], veh, name
    )
    if rc != 0:
        raise SystemExit(f"{name}: offboard failed: {''.join(off.err)[-800:]}")
    result = off.stdout_json()
    ex = v.wait_event("exit", 5)
    return {
        "use": result["link_utilisation"],
        "dropped": ex["link"]["uart_dropped"],
        "missed": ex["stats"]["missed_cycles"],
        "cycles": ex["stats"]["commands"],
        "rt": ex["stats"]["round_trip_ms"],
        "kpi": result["kpi"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baud", type=int, default=921_600)
    args = parser.parse_args()
    print(
        "| path | rate | link | stack → vehicle | vehicle → stack | UART drops | missed | "
        "round trip p50 / p99 | ‖e_p‖ | e_a |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    with TemporaryDirectory() as d:
        for setpoint in ("motors", "attitude"):
            for rate in (100, 250):
                for baud in (args.baud, None):
                    r = flight(Path(d), f"{setpoint}{rate}{baud}", setpoint, rate, baud)
                    u, rt, k = r["use"], r["rt"], r["kpi"]
                    link = f"UART {baud}" if baud else "UDP (baseline)"
                    print(
                        f"| {setpoint} | {rate} Hz | {link} | {u['sent_B_s'] / 1e3:.1f} kB/s "
                        f"({u['sent_pct_921600']:.1f} %) | {u['received_B_s'] / 1e3:.1f} kB/s "
                        f"({u['received_pct_921600']:.1f} %) | {r['dropped']} | {r['missed']} of "
                        f"{r['cycles']} | {rt['median']:.2f} / {rt['p99']:.2f} ms | "
                        f"{k['ep_norm_m']:.4f} m | {k['ea_deg']:.3f}° |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
