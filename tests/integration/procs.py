"""Real ``flightstack`` processes for integration tests: start, follow JSON events, clean up."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
from typing import Any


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
    """Offboard listening on an ephemeral port, then the vehicle sending to it."""
    log = tmp_path / name
    off = Proc("offboard", "--link", "udp:127.0.0.1:0", "--log", str(log), "--json", *offboard_args)
    port = off.wait_event("listening")["local_port"]
    veh = Proc("vehicle", "--link", f"udpout:127.0.0.1:{port}", *vehicle_args)
    return off, veh
