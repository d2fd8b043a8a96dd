"""PX4's events interface, as v1.14 reports its health and arming checks through it.

PX4 v1.14 words a failing check as an *event* (``reporter.armingCheckFailure(...,
events::ID("check_modes_global_pos"), ..., "No valid global position estimate")`` in
``HealthAndArmingChecks/checks/modeCheck.cpp``), not as STATUSTEXT: the mode checks send none
(PX4 v1.14 SITL sent no STATUSTEXT with a refused arm).  On the wire (``mavlink_events.cpp``):

* EVENT carries the event's **id** (``events::ID``: FNV-1a 32-bit of its name, the low 24
  bits, the autopilot's component, 1, in the top 8; ``px4_platform_common/events.h``), a
  **sequence** number (16 bits, from 65 525, wrapping), the boot time in ms, the log levels
  (internal << 4 | external) and up to 40 bytes of **arguments**: for a check, the modes it
  fails (navigation_mode_group_t, bit n for nav_state n) and the health component's index;
* the checks are reported when their result changes (at most every 2 s), as
  ``commander_arming_check_summary`` (error, warning, can_arm and can_run bits) followed by one
  event per failing check; a refused arm with nothing changed sends none;
* CURRENT_EVENT_SEQUENCE every 3 s says the latest sequence, so that a client sees what it
  missed and asks for it (REQUEST_EVENT, a range), answered from the last 20 events, or with
  RESPONSE_EVENT_ERROR (UNAVAILABLE) for one no longer kept.

A client words an event from PX4's event metadata (``all_events.json``, served through
COMPONENT_METADATA); :data:`METADATA` is the part of it the stack needs: the checks this
emulation reports, with v1.14's texts.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from mavlink_bridge import dialect

# libevents' log levels (Log::Error, Log::Protocol); an event's byte is internal << 4 | external
LOG_ERROR, LOG_WARNING, LOG_PROTOCOL = 3, 4, 8
SEQUENCE_START = 65_525  # events.cpp: 65535 - 10, so that the wrap is met early
BUFFER = 20  # mavlink_main.cpp: the events kept for REQUEST_EVENT
CURRENT_SEQUENCE_S = 3.0  # mavlink_events.cpp: current_sequence_interval
REPORT_MIN_S = 2.0  # HealthAndArmingChecks: min_reporting_interval
SUMMARY = "commander_arming_check_summary"
ALL_MODES = 0xFFFFFFFF

# health_component_t's bit index (src/lib/events/enums.json)
COMMUNICATION_LINKS, SYSTEM, LOCAL_POSITION, GLOBAL_POSITION = 12, 20, 17, 24


def event_id(name: str, component: int = 1) -> int:
    """``events::ID(name)``: FNV-1a 32-bit over the name's bytes, the low 24 bits, with the
    component (the autopilot's: 1) in the top 8."""
    h = 0x811C9DC5
    for b in name.encode():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return (h & 0xFFFFFF) | (component << 24)


@dataclass(frozen=True)
class CheckEvent:
    name: str
    text: str  # v1.14's words
    component: int  # health_component_t index
    level: int = LOG_ERROR


# the checks this emulation reports, in v1.14's words (modeCheck.cpp, rcAndDataLinkCheck.cpp)
METADATA: dict[str, CheckEvent] = {
    c.name: c
    for c in (
        CheckEvent("check_modes_global_pos", "No valid global position estimate", GLOBAL_POSITION),
        CheckEvent("check_modes_local_pos", "No valid local position estimate", LOCAL_POSITION),
        CheckEvent("check_modes_offboard_signal", "No offboard signal", SYSTEM),
        CheckEvent("check_modes_manual_control", "No manual control input", 7),
        CheckEvent(
            "check_rc_dl_no_dllink", "No connection to the ground control station",
            COMMUNICATION_LINKS,
        ),  # fmt: skip
    )
}
BY_TEXT = {c.text: c for c in METADATA.values()}
# the legacy checks that also send STATUSTEXT (their mavlink_log_critical): the ground-station
# link's; modeCheck.cpp's send events only
STATUSTEXT_TOO = frozenset({"No connection to the ground control station"})
EVENTS_ONLY = frozenset(BY_TEXT) - STATUSTEXT_TOO
BY_ID = {event_id(n): c for n, c in METADATA.items()}
SUMMARY_ID = event_id(SUMMARY)


def _args(*fields: tuple[str, int]) -> list[int]:
    raw = b"".join(struct.pack("<" + code, value) for code, value in fields)
    return list(raw.ljust(dialect.EVENT_ARGUMENTS_B, b"\0"))


class EventReporter:
    """One vehicle's events: numbered, kept for REQUEST_EVENT, the checks reported when their
    result changes (see the module docstring)."""

    def __init__(self) -> None:
        self.sequence = SEQUENCE_START  # the next event's
        self._kept: deque[Any] = deque(maxlen=BUFFER)
        self._reported: tuple[tuple[str, int], ...] | None = None
        self._reported_at = -1e9

    def _event(self, name: str, level: int, t_ms: int, args: list[int]) -> Any:
        msg = dialect.MAVLink_event_message(
            0, 0, event_id(name), t_ms & 0xFFFFFFFF, self.sequence, level << 4 | level, args
        )
        self.sequence = (self.sequence + 1) & 0xFFFF
        self._kept.append(msg)
        return msg

    def checks(
        self,
        failing: Iterable[tuple[str, int]],
        now_s: float,
        t_ms: int | None = None,
        force: bool = False,
    ) -> list[Any]:
        """The events for ``failing`` checks, each (text, the modes it fails as a nav-state
        bitmask), if they differ from the last report and REPORT_MIN_S has passed since it
        (``now_s``; or ``force``, PX4's forced report); else none.  ``t_ms``: the boot time
        they carry (default ``now_s``'s)."""
        now = tuple(failing)
        if not force and (now == self._reported or now_s - self._reported_at < REPORT_MIN_S):
            return []
        self._reported, self._reported_at = now, now_s
        t_ms = int(now_s * 1000) if t_ms is None else t_ms
        cannot = 0
        errors = 0
        for text, modes in now:
            cannot |= modes
            errors |= 1 << BY_TEXT[text].component
        can = ALL_MODES & ~cannot
        out = [self._event(SUMMARY, LOG_PROTOCOL, t_ms,
                           _args(("B", 0), ("I", errors), ("I", 0), ("I", can), ("I", can)))]  # fmt: skip
        for text, modes in now:
            c = BY_TEXT[text]
            out.append(self._event(c.name, c.level, t_ms, _args(("I", modes), ("B", c.component))))
        return out

    def current_sequence(self) -> Any:
        """CURRENT_EVENT_SEQUENCE: the latest event's number (RESET while none was sent)."""
        if not self._kept:
            return dialect.MAVLink_current_event_sequence_message(
                (self.sequence - 1) & 0xFFFF, dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
            )
        return dialect.MAVLink_current_event_sequence_message(self._kept[-1].sequence, 0)

    def request(self, first: int, last: int, system: int, component: int) -> list[Any]:
        """REQUEST_EVENT's answer: each kept event from ``first`` to ``last`` (inclusive, over
        the wrap), or RESPONSE_EVENT_ERROR for the first one no longer kept."""
        kept = {m.sequence: m for m in self._kept}
        oldest = self._kept[0].sequence if self._kept else self.sequence
        out: list[Any] = []
        n = ((last - first) & 0xFFFF) + 1
        for k in range(min(n, BUFFER + 1)):
            seq = (first + k) & 0xFFFF
            if seq in kept:
                out.append(kept[seq])
            elif 0 < ((self.sequence - seq) & 0xFFFF) <= 0x7FFF:  # sent before: gone
                out.append(dialect.MAVLink_response_event_error_message(
                    system, component, seq, oldest, dialect.MAV_EVENT_ERROR_REASON_UNAVAILABLE
                ))  # fmt: skip
                break
        return out


@dataclass(frozen=True)
class Decoded:
    name: str
    text: str
    sequence: int
    modes: int | None  # a check's failing modes (nav-state bits); None for the summary


def decode(msg: Any) -> Decoded | None:
    """An EVENT worded from :data:`METADATA` (None: an event it does not know)."""
    raw = bytes(msg.arguments)
    if msg.id == SUMMARY_ID:
        return Decoded(SUMMARY, "", int(msg.sequence), None)
    c = BY_ID.get(int(msg.id))
    if c is None:
        return None
    (modes,) = struct.unpack_from("<I", raw, 0)
    return Decoded(c.name, c.text, int(msg.sequence), int(modes))
