"""Scheduling for real-time loops (the vehicle and the offboard stack)."""

from __future__ import annotations

import os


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
