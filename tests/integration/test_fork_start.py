"""The campaign's fork start of the two MAVLink processes (flightstack.runtime.two_process):
the same flight as the exec start, the logs written, and a failing copy reported.  Run in a
fresh single-threaded interpreter, as the campaign's pool workers are (pytest's own workers
have threads)."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = r"""
import json, sys, tempfile
from pathlib import Path
import flightstack.cli  # registers the entry point the copies run
from flightstack.runtime.two_process import mavlink_flight, prepare_fork
assert prepare_fork()
out = {}
for start in ("exec", "fork"):
    with tempfile.TemporaryDirectory() as d:
        result, events, wall = mavlink_flight(Path(d), "fc", "nt03", duration_s=4.0, start=start,
                                              setpoint=sys.argv[1])
        logs = sorted(p.name for p in Path(d).iterdir())
    out[start] = {"kpi": result["kpi"], "cycles": result["cycles"], "logs": logs,
                  "events": sorted({e["event"] for e in events})}
try:
    with tempfile.TemporaryDirectory() as d:
        mavlink_flight(Path(d), "no-such-law", "nt03", duration_s=1.0, start="fork")
except RuntimeError as exc:
    out["error"] = str(exc)
print(json.dumps(out))
"""


def _both(setpoint: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, setpoint], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_fork_start_flies_the_exec_flight_and_reports_a_failing_copy():
    got = _both("attitude")
    assert got["fork"]["cycles"] == got["exec"]["cycles"] == 400
    assert got["fork"]["kpi"] == got["exec"]["kpi"]  # lockstep: the same numbers
    assert got["fork"]["logs"] == got["exec"]["logs"]
    assert {"offboard.csv", "offboard.tlog", "vehicle.tlog"} <= set(got["fork"]["logs"])
    assert got["fork"]["events"] == got["exec"]["events"] and "touchdown" in got["fork"]["events"]
    assert "offboard stack failed (exit 2)" in got["error"] and "no-such-law" in got["error"]
