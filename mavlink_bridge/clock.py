"""Scheduling for real-time loops (the vehicle and the offboard stack)."""

from __future__ import annotations

import gc
import os
import time


def request_realtime(priority: int) -> str:
    """Ask the OS to schedule this process ahead of ordinary work; says what it got.

    ``SCHED_FIFO`` at ``priority`` when permitted (root or CAP_SYS_NICE, as on a flight
    computer), else the best ``nice`` value allowed, else nothing.  Both loops block in
    ``select`` between cycles, so a real-time class does not starve the machine.
    """
    if priority <= 0:
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
        return f"SCHED_FIFO priority {min(priority, 99)}"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.nice(-min(priority, 20))
        return f"nice {os.nice(0)}"
    except (PermissionError, OSError):
        return "normal scheduling (no permission for a real-time class)"


class GcWatch:
    """Counts the collector's runs in a loop and the longest pause (a cause of missed cycles).

    Both loops call ``gc.freeze()`` before flight; this tells whether collections still happen
    and how long they stop the loop.  ``stop()`` detaches the callback.
    """

    def __init__(self) -> None:
        self.collections = 0
        self.max_pause_ms = 0.0
        self._t0 = 0.0
        gc.callbacks.append(self._callback)

    def _callback(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.collections += 1
            self.max_pause_ms = max(self.max_pause_ms, (time.perf_counter() - self._t0) * 1e3)

    def stop(self) -> dict[str, float]:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)
        return {"collections": self.collections, "max_pause_ms": round(self.max_pause_ms, 3)}
