"""The vehicle's clock seen from the stack (MAVLink TIMESYNC), and the age of its samples.

Over a real link the stack cannot tell from a sample's arrival how old it is: a link that
delays every sample by 50 ms still delivers one per period (the link sweep lost the FC at
50 ms with no failsafe firing, docs/link-quality/link.md).  PX4 stamps ODOMETRY with its boot
clock and answers a TIMESYNC request (``tc1 = 0``, ``ts1`` = the sender's clock) with its own
clock in ``tc1`` and the request's ``ts1`` (``src/modules/mavlink/mavlink_timesync.cpp``,
``MavlinkTimesync::handle_message``, v1.14; MAVSDK's ``Timesync`` plugin asks the same way).
The round trip then gives the offset between the clocks: PX4 smooths the offsets it observes
with a double exponential filter (``src/lib/timesync/Timesync.cpp``, ``Timesync::add_sample``);
here the exchange with the shortest round trip of the last :data:`WINDOW` is taken (the least
delayed one, whose midpoint guess is the best: NTP's rule), which follows a step at once.  A
sample's age is the stack's clock, moved into the vehicle's, less the sample's stamp.

Each exchange bounds the true offset to its midpoint guess ± half its round trip.  When the
newest exchange's bounds and the chosen one's do not meet (beyond :data:`STEP_MARGIN_NS`), the
vehicle's clock has stepped: the window restarts from the newest exchange, as PX4's
``Timesync`` resets its filter on a run of deviating samples.  Kept, the old offset would age
every later sample by the step, and a step back of more than the age limit would leave the
stack refusing every sample as too old.

A vehicle whose clock does not run at wall-clock speed (a lockstep simulation, faster than
real time) has no meaningful age: :attr:`ClockSync.real_time` says so, and no age is judged.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

# exchanges kept: the offset is the fastest one's, the clock's rate is judged over all of them
WINDOW = 8
# the vehicle's clock counts as real time when it runs at the stack's rate, to this share, over
# the window and between each two exchanges RATE_SPAN_S or more apart in it
RATE_TOLERANCE = 0.05
RATE_SPAN_S = 0.4
# slack on the bounds of two exchanges before their disagreement counts as a step of the clock:
# far above a crystal's drift over the window (50 ppm × 4 s = 0.2 ms)
STEP_MARGIN_NS = 1_000_000


@dataclass
class ClockSync:
    """Offset of the vehicle's clock from this process's (``time.monotonic_ns``), from TIMESYNC
    exchanges; all times in nanoseconds."""

    # (round trip, offset, our clock at the midpoint, the vehicle's clock) of each exchange
    _samples: deque[tuple[int, int, int, int]] = field(default_factory=lambda: deque(maxlen=WINDOW))
    # whether the vehicle's clock is known to run at wall-clock speed (judged at each exchange)
    real_time: bool = False
    steps: int = 0  # steps of the vehicle's clock seen (each restarted the window)

    def add(self, ts1_ns: int, tc1_ns: int, now_ns: int) -> bool:
        """One answer: our request sent at ``ts1_ns``, the vehicle's clock ``tc1_ns`` when it
        answered, back at ``now_ns``.  False (and ignored) when it cannot be an answer to us."""
        rtt = now_ns - ts1_ns
        if not (0 <= rtt < 1_000_000_000) or tc1_ns <= 0:
            return False
        middle = ts1_ns + rtt // 2  # our clock when the vehicle read its own, at best guess
        offset = tc1_ns - middle
        if self._samples:
            best_rtt, best_offset = min(self._samples)[:2]
            if abs(offset - best_offset) > (rtt + best_rtt) // 2 + STEP_MARGIN_NS:
                self._samples.clear()  # the clock stepped: what came before no longer holds
                self.steps += 1
        self._samples.append((rtt, offset, middle, tc1_ns))
        self.real_time = self._judge_rate()
        return True

    @property
    def offset_ns(self) -> int | None:
        """The vehicle's clock less ours (from the fastest recent exchange), None before one."""
        return min(self._samples)[1] if self._samples else None

    @property
    def round_trip_ns(self) -> int | None:
        return min(self._samples)[0] if self._samples else None

    def _judge_rate(self) -> bool:
        """Whether the vehicle's clock is known to run at wall-clock speed: over the window,
        and between every two exchanges of it far enough apart (a lockstep vehicle's clock
        stands still, races or crawls; it is seen within one exchange of changing pace)."""
        pts = [(m, v) for _, _, m, v in self._samples]
        if len(pts) < 2 or pts[-1][0] - pts[0][0] < RATE_SPAN_S * 1e9:
            return False
        anchor = pts[0]
        for m, v in pts[1:]:
            if m - anchor[0] >= RATE_SPAN_S * 1e9:
                if abs((v - anchor[1]) / (m - anchor[0]) - 1.0) > RATE_TOLERANCE:
                    return False
                anchor = (m, v)
        first, last = pts[0], pts[-1]
        return abs((last[1] - first[1]) / (last[0] - first[0]) - 1.0) <= RATE_TOLERANCE

    def age_s(self, stamp_us: int, now_ns: int) -> float | None:
        """How old a sample stamped ``stamp_us`` (the vehicle's clock) is at ``now_ns`` (ours);
        None while the vehicle's clock is not known to be real time."""
        offset = self.offset_ns
        if offset is None or not self.real_time:
            return None
        return (now_ns + offset - stamp_us * 1000) * 1e-9
