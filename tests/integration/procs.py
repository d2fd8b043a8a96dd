"""Real ``flightstack`` processes for integration tests: start, follow JSON events, clean up."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Proc:
    """A ``python -m flightstack ...`` child whose stdout/stderr lines are collected."""

    def __init__(self, *args: str) -> None:
        self.args = args
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "flightstack", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
            # A runner started in the background of a non-interactive shell passes SIGINT on
            # as ignored, and Python then installs no KeyboardInterrupt: give the child the
            # default disposition, as a terminal would.
            preexec_fn=_default_sigint,
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.seen: list[dict[str, Any]] = []
        for stream, sink in ((self.popen.stdout, self.out), (self.popen.stderr, self.err)):
            threading.Thread(target=self._drain, args=(stream, sink), daemon=True).start()

    def _drain(self, stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
            if line.startswith('{"event"'):
                try:
                    self.events.put(json.loads(line))
                except json.JSONDecodeError:
                    pass

    def wait_event(self, name: str, timeout_s: float = 30.0) -> dict[str, Any]:
        for e in self.seen:
            if e.get("event") == name:
                return e
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                e = self.events.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            self.seen.append(e)
            if e.get("event") == name:
                return e
        raise AssertionError(
            f"no {name!r} event from {self.args[0]} in {timeout_s} s; stderr: {''.join(self.err)[-2000:]}"
        )

    def all_events(self) -> list[dict[str, Any]]:
        """Every event printed so far (waited for or not)."""
        while not self.events.empty():
            self.seen.append(self.events.get())
        return self.seen

    def wait(self, timeout_s: float = 120.0) -> int:
        rc = self.popen.wait(timeout=timeout_s)
        time.sleep(0.05)  # let the drain threads finish
        return rc

    def stdout_json(self) -> dict[str, Any]:
        for line in reversed(self.out):
            if line.startswith("{") and '"controller"' in line:
                return json.loads(line)
        raise AssertionError(
            f"no JSON result; stdout: {''.join(self.out)[-2000:]} stderr: {''.join(self.err)[-2000:]}"
        )

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(timeout=10)


def fly(
    tmp_path, offboard_args: list[str], vehicle_args: list[str], name: str = "run"
) -> tuple[Proc, Proc]:
    """Offboard listening on an ephemeral port, then the vehicle sending to it; the vehicle's
    motion capture to the stack's own ephemeral port (forwarded as external vision), unless
    the vehicle flies on ground truth (``--odometry truth``) or the test wires it."""
    log = tmp_path / name
    truth = "truth" in vehicle_args and "--odometry" in vehicle_args
    wired = "--mocap" in offboard_args or "--mocap" in vehicle_args
    mocap_off = [] if wired else ["--mocap", "none" if truth else "udp:127.0.0.1:0"]
    if "--mocap" in vehicle_args and "--mocap" not in offboard_args:
        mocap_off = ["--mocap", "none"]  # the vehicle's motion capture goes elsewhere
    off = Proc(
        "offboard", "--link", "udp:127.0.0.1:0", "--log", str(log), "--json",
        *mocap_off, *offboard_args,
    )  # fmt: skip
    ready = off.wait_event("listening")
    port, mocap_port = ready["local_port"], ready.get("mocap_port")
    mocap_veh = []
    if not wired:
        mocap_veh = ["--mocap", "none" if truth else f"udpout:127.0.0.1:{mocap_port}"]
    veh = Proc("vehicle", "--link", f"udpout:127.0.0.1:{port}", *mocap_veh, *vehicle_args)
    return off, veh


def fly_to_end(
    tmp_path,
    offboard_args: list[str],
    vehicle_args: list[str],
    name: str = "run",
    timeout_s: float = 400.0,
) -> tuple[Proc, Proc, int]:
    """:func:`fly`, then wait for both processes to end (killed on the way out); the stack's
    exit code."""
    off, veh = fly(tmp_path, offboard_args, vehicle_args, name)
    try:
        rc = off.wait(timeout_s)
        veh.wait(120)
    finally:
        off.kill()
        veh.kill()
    return off, veh, rc


def link_flight(
    tmp_path,
    name: str,
    controller: str = "hc",
    loss: float = 0.0,
    latency_ms: float = 0.0,
    rate_hz: int = 100,
    duration_s: float | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """One real-time NT03 flight over a lossy, late link; what a link-quality study records.

    Returns the stack's exit code and KPIs (None when it stopped early), the failsafes that
    fired (the stack's stale-odometry stop, the vehicle's no-command descent) and the counts.
    """
    off_args = ["--controller", controller, "--task", "nt03", "--rate-hz", str(rate_hz)]
    if duration_s is not None:
        off_args += ["--duration-s", str(duration_s)]
    veh_args = [
        "--rate-hz",
        str(rate_hz),
        "--exit-when-landed",
        "--loss",
        str(loss),
        "--latency-ms",
        str(latency_ms),
        "--seed",
        str(seed),
    ]
    off, veh, rc = fly_to_end(tmp_path, off_args, veh_args, name)
    while not veh.events.empty():
        veh.seen.append(veh.events.get())
    events = veh.seen
    exit_event = next((e for e in events if e.get("event") == "exit"), {})
    failsafe = [
        e["reason"]
        for e in events
        if e.get("event") == "descent" and "no actuator command" in e.get("reason", "")
    ]
    try:
        result = off.stdout_json()
    except AssertionError:
        result = {}
    return {
        "controller": controller,
        "loss": loss,
        "latency_ms": latency_ms,
        "exit_code": rc,
        "stale_odometry_stop": rc == 3,
        "vehicle_failsafe": bool(failsafe),
        "kpi": result.get("kpi"),
        "cycles": result.get("cycles", 0),
        "stderr": "".join(off.err)[-300:] if rc != 0 else "",
        "vehicle": exit_event.get("stats", {}),
    }
