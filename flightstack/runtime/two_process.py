"""The two-process flight: the simulated vehicle and the offboard stack as real processes.

The offboard stack listens on an ephemeral UDP port of 127.0.0.1; the vehicle (lockstep,
physics mode) sends to it.  Used by ``flightstack demo`` and by the campaign's physics-based
runs; :func:`read_run_csv` reads the ``offboard.csv`` either writes.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def read_run_csv(path: Path) -> SimpleNamespace:
    """The columns of a run CSV (``RunResult.write_csv``) as arrays."""
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: data[:, i] for i, name in enumerate(header)}

    def stack(names: list[str]) -> np.ndarray:
        return np.column_stack([col[n] for n in names])

    return SimpleNamespace(
        t_s=col["t_s"],
        p_W=stack(["p_x_m", "p_y_m", "p_z_m"]),
        q_WB=stack(["q_w", "q_x", "q_y", "q_z"]),
        p_r=stack(["p_ref_x_m", "p_ref_y_m", "p_ref_z_m"]),
        q_r=stack(["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]),
        u_hz2=stack(
            sorted(
                (c for c in header if c.startswith("u") and c.endswith("_hz2")),
                key=lambda c: int(c[1:-4]),
            )
        ),
    )


def _start(args: list[str], stdin: int | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "flightstack", *args],
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _port_from(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    deadline = time.monotonic() + timeout_s
    assert proc.stderr is not None
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            continue
        if obj.get("event") == "listening":
            return int(obj["local_port"])
    raise RuntimeError("the offboard process did not report its port")


LOCKSTEP_ODOMETRY_TIMEOUT_S = 5.0
LOCKSTEP_SPIN_WAIT_MS = 2.0
LOCKSTEP_PRESTREAM_S = 0.1


def mavlink_flight(
    out: Path,
    controller: str = "hc",
    task: str = "nt03",
    gains: str = "physics",
    rate_hz: float = 100.0,
    duration_s: float | None = None,
    reference_derivatives: str = "exact",
    timeout_s: float = 600.0,
    setpoint: str = "motors",
    actuator_protection: bool = True,
) -> tuple[dict, list[dict], float]:
    """Fly ``task`` with the offboard stack and the lockstep vehicle as two processes.

    ``setpoint``: ``motors`` (HIL_ACTUATOR_CONTROLS) or ``attitude`` (SET_ATTITUDE_TARGET
    through the vehicle's emulation of PX4's inner loop).

    Returns the offboard's JSON result, the vehicle's events and the wall time.  The offboard
    listens on an ephemeral port of 127.0.0.1; logs go to ``out``.
    """
    out.mkdir(parents=True, exist_ok=True)
    extra = [] if duration_s is None else ["--duration-s", str(duration_s)]
    off = _start(
        [
            "offboard",
            "--link",
            "udp:127.0.0.1:0",
            "--controller",
            controller,
            "--task",
            task,
            "--gains",
            gains,
            "--rate-hz",
            str(rate_hz),
            "--log",
            str(out),
            "--json",
            "--reference-derivatives",
            reference_derivatives,
            "--setpoint",
            setpoint,
            "--actuator-protection",
            "on" if actuator_protection else "off",
            # lockstep: vehicle time waits for the stack, so a wall-clock gap (a loaded machine
            # not running the vehicle for a moment) is not stale odometry
            "--odometry-timeout-s",
            str(LOCKSTEP_ODOMETRY_TIMEOUT_S),
            # the two processes take turns: poll for the next sample before blocking
            "--spin-wait-ms",
            str(LOCKSTEP_SPIN_WAIT_MS),
            # the simulated vehicle, like PX4's commander, asks for one recent setpoint
            "--prestream-s",
            str(LOCKSTEP_PRESTREAM_S),
            *extra,
        ]
    )
    veh = None
    t0 = time.perf_counter()
    try:
        # both processes start at once (each takes ~0.4 s to import and load): the vehicle
        # reads the stack's port from its stdin when it is ready to open its link
        veh = _start(
            [
                "vehicle",
                "--link",
                "udpout:127.0.0.1:14550",
                "--link-port-from-stdin",
                "--lockstep",
                "--rate-hz",
                str(rate_hz),
                "--exit-when-landed",
                "--tlog",
                str(out / "vehicle.tlog"),
            ],
            stdin=subprocess.PIPE,
        )
        port = _port_from(off)
        assert veh.stdin is not None
        veh.stdin.write(f"{port}\n")
        veh.stdin.flush()  # left open: communicate() closes it
        stdout, stderr = off.communicate(timeout=timeout_s)
        wall = time.perf_counter() - t0
        try:
            veh_out, _ = veh.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            veh.terminate()
            veh_out, _ = veh.communicate()
    finally:
        for proc in (off, veh):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    if off.returncode != 0:
        raise RuntimeError(
            f"the offboard stack failed (exit {off.returncode}): {stderr.strip()[-500:]}"
        )
    result = json.loads(stdout.strip().splitlines()[-1])
    events = [json.loads(x) for x in veh_out.splitlines() if x.startswith("{")]
    return result, events, wall
