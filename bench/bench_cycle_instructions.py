"""The stack's control cycle counted in instructions, and a Raspberry Pi 4 estimate from them.

`bench/bench_cycle.py` times the cycle on this machine and scales the time by an interpreter
ratio; its figure carries this VM's cold wake-ups.  This counts the instructions instead
(``valgrind --tool=callgrind``: the same count for the same code and input, whatever else the
machine is doing), which gives the cycle's cost on a core whose caches are warm:

* the stack's user-space instructions per cycle: two lockstep NT03 flights of different length
  with the stack under callgrind, the difference of their totals over the difference of their
  cycles (start-up, imports and the landing cancel out);
* the same count for one step of the n-body benchmark of `bench/bench_cycle.py`, whose time on
  a Raspberry Pi 4 at 1.5 GHz is published (158.3 s for five million steps): the Pi's rate of
  such instructions, assuming CPython on aarch64 runs about as many instructions per bytecode
  as on x86-64 (the two builds differ by some tens of per cent);
* the Pi's cycle, warm = instructions per cycle / that rate.  The kernel's part (the socket
  calls: 8-19 % of the cycle's CPU time in bench_cycle.py) is not counted, and a core that
  slept between samples is slower than a warm one, so this is the estimate's lower bound
  where bench_cycle.py's is its upper.

Run: ``.venv/bin/python bench/bench_cycle_instructions.py [--controller hc] [--rate-hz 100]``
(about ten minutes: the stack runs some 50x slower under callgrind).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bench_cycle import PI4_NBODY_5M_S, PI4_NBODY_STEPS  # noqa: E402


def _callgrind(out: Path) -> list[str]:
    return ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--dump-instr=no"]


def _total_ir(out: Path) -> int:
    """The instructions a callgrind run counted (its ``totals:`` or ``summary:`` line)."""
    text = out.read_text(errors="replace")
    m = re.search(r"^(?:totals|summary):\s+(\d+)", text, re.M)
    if m is None:
        raise RuntimeError(f"no total in {out}")
    return int(m.group(1))


def nbody_ir_per_step(tmp: Path, steps: tuple[int, int] = (20_000, 60_000)) -> float:
    totals = []
    for n in steps:
        out = tmp / f"nbody-{n}.cg"
        code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); from bench.bench_cycle import _nbody; _nbody({n})"
        subprocess.run([*_callgrind(out), sys.executable, "-c", code], check=True,
                       capture_output=True, timeout=3600)  # fmt: skip
        totals.append(_total_ir(out))
    return (totals[1] - totals[0]) / (steps[1] - steps[0])


# the laws' kernels compiled for a baseline x86-64 (valgrind's CPU lacks this one's AVX-512, and
# Numba's cache is keyed on the CPU): a first flight outside callgrind fills the cache for it
NUMBA_ENV = {
    "NUMBA_CPU_NAME": "generic",
    "NUMBA_CPU_FEATURES": "+64bit,+cmov,+cx8,+fxsr,+mmx,+sse,+sse2",
}


def _patient_params(tmp: Path) -> Path:
    """HR01's parameter file with COM_OF_LOSS_T at 10 s: a stack slowed down some 50x by
    callgrind answers the real-time prestream too late for PX4's 1 s ("No offboard signal")."""
    out = tmp / "patient.params"
    if not out.exists():
        subprocess.run([sys.executable, "-m", "flightstack", "px4-params", "--out", str(out)],
                       check=True, capture_output=True, cwd=ROOT)  # fmt: skip
        rows = [r.split("\t") for r in out.read_text().splitlines()]
        for r in rows:
            if len(r) == 5 and r[2] == "COM_OF_LOSS_T":
                r[3] = "10"
        out.write_text("\n".join("\t".join(r) for r in rows) + "\n")
    return out


def flight_ir(
    tmp: Path, name: str, controller: str, rate_hz: int, seconds: float, counted: bool = True
) -> tuple[int, int]:
    """(instructions, cycles) of the stack in one lockstep NT03 flight under callgrind
    (``counted`` False: not under it, instructions 0)."""
    out = tmp / f"{name}.cg"
    log = tmp / name
    off = subprocess.Popen(
        [*(_callgrind(out) if counted else []), sys.executable, "-m", "flightstack", "offboard",
         "--link", "udp:127.0.0.1:0", "--log", str(log), "--json", "--mocap", "udp:127.0.0.1:0",
         "--task", "nt03", "--controller", controller, "--rate-hz", str(rate_hz),
         "--duration-s", str(seconds), "--heartbeat-timeout-s", "120",
         "--odometry-timeout-s", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, **NUMBA_ENV},
    )  # fmt: skip
    assert off.stderr is not None
    ready: dict = {}
    deadline = time.monotonic() + 900
    while not ready and time.monotonic() < deadline:
        line = off.stderr.readline()
        if not line:
            raise RuntimeError("the stack ended before it listened")
        if line.startswith('{"event": "listening"'):
            ready = json.loads(line)
    veh = subprocess.Popen(
        [sys.executable, "-m", "flightstack", "vehicle", "--lockstep", "--exit-when-landed",
         "--params", str(_patient_params(tmp)),
         "--rate-hz", str(rate_hz), "--link", f"udpout:127.0.0.1:{ready['local_port']}",
         "--mocap", f"udpout:127.0.0.1:{ready['mocap_port']}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    try:
        stdout, stderr = off.communicate(timeout=3600)
        veh.wait(120)
    finally:
        off.kill()
        veh.kill()
    if off.returncode != 0:
        raise RuntimeError(f"the stack failed: {stderr[-1500:]}")
    result = next(json.loads(x) for x in reversed(stdout.splitlines()) if '"controller"' in x)
    return (_total_ir(out) if counted else 0), int(result["cycle_budget"]["cycles"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="hc")
    ap.add_argument("--rate-hz", type=int, default=100)
    ap.add_argument("--durations-s", default="3,6", help="the two flights' lengths")
    args = ap.parse_args()
    d1, d2 = (float(x) for x in args.durations_s.split(","))
    with TemporaryDirectory() as d:
        tmp = Path(d)
        nb = nbody_ir_per_step(tmp)
        pi_rate = nb / (PI4_NBODY_5M_S / PI4_NBODY_STEPS)  # instructions per second on the Pi
        print(f"n-body: {nb:.0f} instructions per step; on a Pi 4 {pi_rate / 1e6:.0f} M/s",
              flush=True)  # fmt: skip
        flight_ir(tmp, "warm", args.controller, args.rate_hz, 1.0, counted=False)
        print("kernels compiled for a baseline x86-64", flush=True)
        i1, c1 = flight_ir(tmp, "short", args.controller, args.rate_hz, d1)
        i2, c2 = flight_ir(tmp, "long", args.controller, args.rate_hz, d2)
    per_cycle = (i2 - i1) / (c2 - c1)
    pi_us = per_cycle / pi_rate * 1e6
    print(f"{args.controller} at {args.rate_hz} Hz: {c1} and {c2} cycles, "
          f"{per_cycle / 1e3:.0f} k instructions per cycle (user space)")  # fmt: skip
    for hz in (100, 250):
        print(f"  on a Pi 4, warm: {pi_us:.0f} µs per cycle; margin at {hz} Hz: "
              f"{1e6 / hz / pi_us:.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
