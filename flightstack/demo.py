"""``flightstack demo``: the simulated vehicle and the offboard stack as two real processes.

The offboard stack listens on an ephemeral UDP port of 127.0.0.1; the vehicle (lockstep,
physics mode) sends to it.  NT03 is flown with the chosen controller and the ``physics``
gains; the KPI table is printed and the tracking figure of both phases is written.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from flightstack.kpi import Kpis, Rmse, format_kpi_table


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
    )


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "flightstack", *args],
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


def run_demo(
    out: Path, controller: str = "hc", duration_s: float | None = None, rate_hz: float = 100.0
) -> int:
    out.mkdir(parents=True, exist_ok=True)
    extra = [] if duration_s is None else ["--duration-s", str(duration_s)]
    print(
        f"demo: starting the offboard stack ({controller}, NT03, physics gains) on udp:127.0.0.1:0 ..."
    )
    off = _start(
        [
            "offboard",
            "--link",
            "udp:127.0.0.1:0",
            "--controller",
            controller,
            "--task",
            "nt03",
            "--gains",
            "physics",
            "--rate-hz",
            str(rate_hz),
            "--log",
            str(out),
            "--json",
            *extra,
        ]
    )
    port = _port_from(off)
    print(
        f"demo: offboard listens on 127.0.0.1:{port}; starting the simulated vehicle (lockstep) ..."
    )
    veh = _start(
        [
            "vehicle",
            "--link",
            f"udpout:127.0.0.1:{port}",
            "--lockstep",
            "--rate-hz",
            str(rate_hz),
            "--exit-when-landed",
            "--tlog",
            str(out / "vehicle.tlog"),
        ]
    )
    t0 = time.perf_counter()
    try:
        stdout, stderr = off.communicate(timeout=600)
    except KeyboardInterrupt:
        off.terminate()
        veh.terminate()
        raise
    wall = time.perf_counter() - t0
    try:
        veh_out, _ = veh.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        veh.terminate()
        veh_out, _ = veh.communicate()
    if off.returncode != 0:
        print(stderr, file=sys.stderr)
        print(f"demo: the offboard stack failed (exit {off.returncode})", file=sys.stderr)
        return 1
    result = json.loads(stdout.strip().splitlines()[-1])
    k = result["kpi"]
    kpis = Kpis(**{**k, "rmse": Rmse(**k["rmse"])})
    print(format_kpi_table([(f"{controller}/nt03 MAVLink", kpis)]))
    events = [json.loads(x) for x in veh_out.splitlines() if x.startswith("{")]
    touchdown = [e for e in events if e.get("event") == "touchdown"]
    print(
        f"demo: {result['cycles']} control cycles over MAVLink in {wall:.1f} s wall; "
        f"link {result['link']}"
    )
    if touchdown:
        print(f"demo: landed at {touchdown[-1]['speed_m_s']:.2f} m/s and disarmed")
    from flightstack.plots import tracking_figure

    run = read_run_csv(out / "offboard.csv")
    split = 20.0
    f1 = tracking_figure(
        [(controller, run)],
        out / "nt03_takeoff.png",
        "NT03 take-off and entry (0-20 s)",
        (0, split),
    )
    f2 = tracking_figure(
        [(controller, run)], out / "nt03_circle.png", "NT03 circle (20 s on)", (split, 1e9)
    )
    print(
        f"demo: figures {f1} and {f2}; logs in {out}/ (offboard.tlog, vehicle.tlog, offboard.csv)"
    )
    return 0
