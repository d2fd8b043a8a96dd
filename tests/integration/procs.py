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

from dynamics.kernels import COMPILED_EVENT, COMPILING_EVENT
from flightstack.runtime.two_process import COMPILE_LIMIT_S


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
        """The first ``name`` event, within ``timeout_s``; the timer stops while the process
        says it compiles its kernels (a first run), as the product's own orchestration's does
        (:func:`flightstack.runtime.two_process._port_from`)."""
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
            if e.get("event") == COMPILING_EVENT:
                deadline = time.monotonic() + COMPILE_LIMIT_S
            elif e.get("event") == COMPILED_EVENT:
                deadline = time.monotonic() + timeout_s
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


# Above this share of cycles missed (or of ticks late), no host excuses it: in the noisiest
# hour measured here (2026-12-21: a 1-ms sleep late by > 1 ms 1 % of the time, against 0.05 %
# on 2026-12-18) a 250 Hz flight missed 6.6 % with the vehicle late on 12.0 % of its ticks; a
# loop whose work outgrows the period misses ~100 %.
HOST_CEILING = 0.25


class HostProbe:
    """A loop with no work of its own, run beside a flight: a thread of this process that
    sleeps one control period at a time under SCHED_FIFO (as the flights do, when permitted)
    and counts its wake-ups later than half a period.  Their share is what the host's stalls
    alone cost a real-time loop at that rate, in the same minutes as the flight."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.wakes = self.late = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import os
        import select

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (OSError, AttributeError):
            pass
        due = time.monotonic() + self.period_s
        while not self._stop.is_set():
            select.select([], [], [], max(0.0, due - time.monotonic()))
            now = time.monotonic()
            self.wakes += 1
            if now - due > 0.5 * self.period_s:
                self.late += 1
            due = max(due + self.period_s, now)

    @property
    def late_share(self) -> float:
        return self.late / self.wakes if self.wakes else 0.0

    def __enter__(self) -> HostProbe:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def assert_real_time(
    stats: dict[str, Any],
    cycles: int,
    miss_share: float,
    late_share: float | None = None,
    probe: HostProbe | None = None,
) -> None:
    """The real-time bounds of a flight, net of the host's stalls as the other process saw them.

    This VM's host now and then runs neither process for milliseconds, on some days far more
    often than on others; such a stall makes the vehicle's tick late and the stack's answer miss
    alike, while a regression makes one process fall behind alone.  So the stack's misses
    (counted by the vehicle) may exceed ``miss_share`` of the cycles by the share of the
    vehicle's own late ticks, and the vehicle's late ticks may exceed ``late_share`` by twice
    the stack's miss share; neither may pass :data:`HOST_CEILING` (25 %), whatever the host.
    With a :class:`HostProbe` run beside the flight, the stack's misses may also grow by twice
    its late share (the stalls of a process on the stack's side of the link, such as a
    pseudo-terminal relay), if that is more.
    """
    missed, late = stats["missed_cycles"] / cycles, stats["late_ticks"] / cycles
    host = max(late, 2.0 * probe.late_share) if probe is not None else late
    seen = f", a loop with no work late on {probe.late_share:.3%}" if probe is not None else ""
    print(f"real time: {missed:.3%} of {cycles} cycles missed, vehicle late on {late:.3%}{seen}")
    assert missed <= min(HOST_CEILING, miss_share + host), stats
    if late_share is not None:
        assert late <= min(HOST_CEILING, late_share + 2.0 * missed), stats
