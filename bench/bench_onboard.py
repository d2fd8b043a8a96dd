"""The flight computer's install, measured: the wheel built from this checkout installed with
its core dependencies only (no extras) into a fresh venv; its size beside the full install's
(``.venv``), the time it takes, and the stack's cold start (process start to its first
setpoint sent) with a cold and then a warm kernel cache.

Run: ``.venv/bin/python bench/bench_onboard.py`` (downloads the dependencies from the package
registry unless pip's cache holds them; a few minutes).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _du(path: Path) -> float:
    """Size of a tree [MB]."""
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            p = Path(dirpath) / f
            if not p.is_symlink():
                total += p.stat().st_size
    return total / 1e6


def _timed(cmd: list[str], **kw) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)
    return time.perf_counter() - t0


def cold_start(python: Path, cwd: Path, site: Path, cold: bool) -> float:
    """Seconds from starting ``flightstack offboard`` to its first setpoint, the vehicle
    already up (its OFFBOARD event, less the 0.3-s prestream, says when setpoints flow);
    ``cold``: the stack's kernel caches removed first."""
    if cold:
        for f in (site / "flightstack").rglob("*.nb[ic]"):
            f.unlink()
    veh = subprocess.Popen(
        [str(python), "-m", "flightstack", "vehicle", "--link", "udp:127.0.0.1:0",
         "--exit-when-landed"],
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    assert veh.stdout is not None
    port = None
    for line in veh.stdout:
        if line.startswith("{") and json.loads(line).get("event") == "started":
            port = json.loads(line)["local_port"]
            break
    t0 = time.perf_counter()
    off = subprocess.Popen(
        [str(python), "-m", "flightstack", "offboard", "--link", f"udpout:127.0.0.1:{port}",
         "--task", "takeoff", "--duration-s", "3", "--json", "--prestream-s", "0.3"],
        cwd=cwd, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    first = None
    for line in veh.stdout:
        if '"event": "offboard"' in line:
            first = time.perf_counter() - t0 - 0.3
            break
    off.wait(300)
    veh.wait(300)
    if first is None:
        sys.exit("the stack never reached OFFBOARD")
    return first


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="hr01-onboard-") as d:
        tmp = Path(d)
        t_wheel = _timed([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                          str(tmp / "w"), str(ROOT)])  # fmt: skip
        (wheel,) = (tmp / "w").glob("*.whl")
        _timed([sys.executable, "-m", "venv", str(tmp / "venv")])
        py = tmp / "venv" / "bin" / "python"
        t_install = _timed([str(py), "-m", "pip", "install", "-q", str(wheel)])
        site = next((tmp / "venv" / "lib").glob("python*/site-packages"))
        onboard_mb = _du(site)
        full = next((ROOT / ".venv" / "lib").glob("python*/site-packages"), None)
        full_mb = _du(full) if full else float("nan")
        cold_start(py, tmp, site, cold=False)  # the vehicle's kernels compiled, once
        cold = cold_start(py, tmp, site, cold=True)
        warm = cold_start(py, tmp, site, cold=False)
    print(f"wheel built in {t_wheel:.1f} s; onboard install (core dependencies) {t_install:.0f} s")
    print(
        f"installed size: onboard {onboard_mb:.0f} MB, full (.venv, with dev tools) {full_mb:.0f} MB"
    )
    print(
        f"cold start to the first setpoint: {cold:.1f} s (cold kernel cache), {warm:.2f} s (warm)"
    )


if __name__ == "__main__":
    main()
