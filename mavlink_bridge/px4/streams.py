"""The streams of one MAVLink instance, as PX4 v1.14 schedules them.

What a PX4 link sends unasked depends on its MAVLink mode (MAV_x_MODE), whose default rates
``Mavlink::configure_streams_to_default`` sets (``src/modules/mavlink/mavlink_main.cpp``, v1.14.3;
here only the messages this vehicle encodes):

* Normal (a ground station's link, MAV_0_MODE's default): ATTITUDE 15 Hz, ATTITUDE_QUATERNION
  10 Hz, GLOBAL_POSITION_INT 5 Hz, LOCAL_POSITION_NED, SYS_STATUS and EXTENDED_SYS_STATE 1 Hz,
  HOME_POSITION and BATTERY_STATUS 0.5 Hz; no ODOMETRY;
* Onboard (a companion computer's, TELEM2's MAV_1_MODE): ATTITUDE 100 Hz, ATTITUDE_QUATERNION and
  GLOBAL_POSITION_INT 50 Hz, LOCAL_POSITION_NED and **ODOMETRY 30 Hz**, SYS_STATUS and
  EXTENDED_SYS_STATE 5 Hz, HOME_POSITION and BATTERY_STATUS 0.5 Hz;
* ESC_INFO and ESC_STATUS 1 Hz on Normal, 10 Hz on Onboard (sent only by a vehicle whose ESCs
  report; two messages each for six ESCs, four to a message);
* TIMESYNC 10 Hz on Onboard: PX4's own requests (``streams/TIMESYNC.hpp``), which the
  companion answers (``MavlinkTimesync::handle_message``, ``Timesync::update``: the answer's
  round trip, kept below 10 ms, gives the offset);
* the further streams whose topics this vehicle publishes (Normal / Onboard, Hz):
  HIGHRES_IMU - / 50, ALTITUDE 1 / 10, ATTITUDE_TARGET 2 / 10, POSITION_TARGET_LOCAL_NED
  1.5 / 10, SERVO_OUTPUT_RAW 1 / 10, VFR_HUD 4 / 10, ESTIMATOR_STATUS 0.5 / 1, SCALED_PRESSURE
  1 / 1, GPS_GLOBAL_ORIGIN 1 / 1, SYSTEM_TIME - / 1, PING 0.1 / 1, VIBRATION 0.1 / 0.5.  A
  stream whose topic is not published sends nothing, as PX4's (no attitude setpoint before
  the inner loop flies, no position setpoint but in the position modes, no origin nor clock
  indoors); the rest of v1.14's lists (distance sensor, RC, gimbal, ADS-B, ...) have no topic
  here.

MAV_CMD_SET_MESSAGE_INTERVAL changes one stream of one link (-1 off, 0 the mode's default).

When it is sent (``MavlinkStream::update``, ``mavlink_stream.cpp``): a stream is looked at on
every pass of the link's loop and sent when its interval, divided by the link's rate multiplier,
has passed (less a slack of 0.3 main-loop delays); its last-sent time then advances by one
interval, keeping its grid, unless it was more than half an interval late.  ODOMETRY is sent
only when the estimator has published a new sample (``vehicle_odometry``, once per EKF2
update: :func:`~.estimator.ekf2_update_hz`, IMU_INTEG_RATE's samples summed per EKF2_PREDICT_US,
100 Hz by default), so it cannot come faster than that rate, whatever a client asks.

The data rate (``Mavlink::update_rate_mult``): a link has a budget in bytes per second
(MAV_x_RATE; 0 means half the UART's, baud / 20); when the streams' sizes times their rates exceed
it, every stream but HEARTBEAT is slowed by one factor (the rate multiplier, at least 0.05);
a link that is not a UART (UDP here) has no budget.  Sizes are PX4's: the message's full
payload plus 12 bytes of MAVLink 2 framing.

Times are the vehicle's, in seconds.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import dialect  # noqa: F401 - ESC_INFO and ESC_STATUS in pymavlink's map

m2 = mavlink2
ODOMETRY = m2.MAVLINK_MSG_ID_ODOMETRY
ESC_INFO, ESC_STATUS = 290, 291  # mavlink_bridge.dialect's (pymavlink's common lacks them)

MODE_NORMAL = 0
MODE_ONBOARD = 2
MODE_NAMES = {MODE_NORMAL: "Normal", MODE_ONBOARD: "Onboard"}

RATES_HZ: dict[int, dict[int, float]] = {
    MODE_NORMAL: {
        m2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        m2.MAVLINK_MSG_ID_ATTITUDE: 15.0,
        m2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
        m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
        m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        m2.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        m2.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        ESC_INFO: 1.0,
        ESC_STATUS: 1.0,
        m2.MAVLINK_MSG_ID_ALTITUDE: 1.0,
        m2.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
        m2.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
        m2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
        m2.MAVLINK_MSG_ID_PING: 0.1,
        m2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
        m2.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
        m2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
        m2.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        m2.MAVLINK_MSG_ID_VIBRATION: 0.1,
    },
    MODE_ONBOARD: {
        m2.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
        m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        m2.MAVLINK_MSG_ID_ATTITUDE: 100.0,
        m2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
        m2.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        m2.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        ODOMETRY: 30.0,
        ESC_INFO: 10.0,
        ESC_STATUS: 10.0,
        # PX4 starts the clock exchange itself (streams/TIMESYNC.hpp: tc1 0, ts1 its boot time
        # in ns) on Onboard links, not on Normal ones
        m2.MAVLINK_MSG_ID_TIMESYNC: 10.0,
        m2.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
        m2.MAVLINK_MSG_ID_ALTITUDE: 10.0,
        m2.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
        m2.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
        m2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
        m2.MAVLINK_MSG_ID_PING: 1.0,
        m2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        m2.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
        m2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
        m2.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        m2.MAVLINK_MSG_ID_VFR_HUD: 10.0,
        m2.MAVLINK_MSG_ID_VIBRATION: 0.5,
    },
}
# every stream a client may turn on or ask for (the union of the modes' streams)
STREAMABLE = frozenset(k for rates in RATES_HZ.values() for k in rates)
FRAMING_B = 12  # MAVLINK_NUM_NON_PAYLOAD_BYTES for MAVLink 2 (no signature)
HEARTBEAT_B = 9 + FRAMING_B
MIN_RATE_MULT = 0.05
MAIN_LOOP_S = 0.001  # MAVLINK_MIN_INTERVAL: the loop of a fast link runs at 1 kHz
SLACK_S = 0.3 * MAIN_LOOP_S


def wire_size(msg_id: int) -> int:
    """PX4's size of a message on the wire [B]: its full payload and the framing."""
    return int(m2.mavlink_map[msg_id].unpacker.size) + FRAMING_B


def default_datarate(baud: int | None, mav_rate_b_s: float) -> float | None:
    """The link's budget [B/s]: MAV_x_RATE, or baud / 20 when it is 0 (PX4's default, half a
    UART's 8N1 byte rate); None (no budget) for a link that is not a UART."""
    if baud is None:
        return None
    return float(mav_rate_b_s) if mav_rate_b_s > 0 else baud / 20.0


class StreamSet:
    """The streams of one link: interval per message id, rate multiplier, due times.

    ``topic_hz``: the estimator's publication rate (EKF2's update rate), the fastest ODOMETRY.
    ``datarate_b_s``: the link's budget (:func:`default_datarate`), None for none.
    ``minimal``: only ODOMETRY until a client asks for more (a test aid, not a PX4 mode).
    """

    def __init__(
        self,
        mode: int = MODE_ONBOARD,
        topic_hz: float = 250.0,
        datarate_b_s: float | None = None,
        minimal: bool = False,
    ) -> None:
        if mode not in RATES_HZ:
            raise ValueError(f"MAVLink mode {mode} is not emulated (0 Normal, 2 Onboard)")
        self.mode = mode
        self.topic_hz = float(topic_hz)
        self.datarate_b_s = datarate_b_s
        defaults = RATES_HZ[mode]
        self.interval_s: dict[int, float | None] = {k: None for k in STREAMABLE}
        for k, hz in defaults.items():
            if not minimal or k == ODOMETRY:
                self.interval_s[k] = 1.0 / hz
        self._last: dict[int, float] = {}
        self.rate_mult = 1.0
        self._update_rate_mult()

    def default_interval_s(self, msg_id: int) -> float | None:
        hz = RATES_HZ[self.mode].get(msg_id)
        return None if hz is None else 1.0 / hz

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 the mode's default, else microseconds;
        False for a message this link cannot stream or a bad interval."""
        if msg_id not in STREAMABLE or not math.isfinite(interval_us) or interval_us < -1:
            return False
        if interval_us == -1:
            self.interval_s[msg_id] = None
        elif interval_us == 0:
            self.interval_s[msg_id] = self.default_interval_s(msg_id)
        else:
            self.interval_s[msg_id] = interval_us * 1e-6
        self._last.pop(msg_id, None)
        self._update_rate_mult()
        return True

    def interval_us(self, msg_id: int) -> int:
        iv = self.interval_s.get(msg_id)
        return -1 if iv is None else int(round(iv * 1e6))

    def demand_b_s(self) -> float:
        """Bytes per second the streams ask for at their nominal rates (HEARTBEAT included)."""
        return HEARTBEAT_B + sum(
            wire_size(k) * min(1.0 / iv, self.topic_hz if k == ODOMETRY else math.inf)
            for k, iv in self.interval_s.items()
            if iv is not None
        )

    def _update_rate_mult(self) -> None:
        if self.datarate_b_s is None:
            self.rate_mult = 1.0
            return
        rate = self.demand_b_s() - HEARTBEAT_B
        mult = (self.datarate_b_s - HEARTBEAT_B) / rate if rate > 0 else 1.0
        self.rate_mult = min(1.0, max(MIN_RATE_MULT, mult))

    def effective_hz(self, msg_id: int) -> float:
        """The rate a stream really goes out at: its interval over the rate multiplier, and
        for ODOMETRY no faster than the estimator publishes."""
        iv = self.interval_s.get(msg_id)
        if iv is None:
            return 0.0
        hz = self.rate_mult / iv
        return min(hz, self.topic_hz) if msg_id == ODOMETRY else hz

    def mark_sent(self, msg_id: int, t_s: float) -> None:
        """A message of this stream went out at ``t_s`` outside the schedule (a lockstep
        flight's first sample): the schedule goes on from there."""
        if self.interval_s.get(msg_id) is not None:
            self._last[msg_id] = t_s

    def due(self, t_s: float, odometry_new: bool = True) -> list[int]:
        """The message ids to send on this pass at vehicle time ``t_s``; ``odometry_new``:
        the estimator published a sample since the last pass."""
        out = []
        for msg_id, iv in self.interval_s.items():
            if iv is None or (msg_id == ODOMETRY and not odometry_new):
                continue
            interval = iv / self.rate_mult
            last = self._last.get(msg_id)
            if last is None:
                out.append(msg_id)
                self._last[msg_id] = t_s
                continue
            dt = t_s - last
            if dt > interval - SLACK_S:
                out.append(msg_id)
                self._last[msg_id] = last + interval if 1.5 * interval > dt else t_s
        return out


STALL_FACTOR = 2.5  # an interval this many times the median is a stall of the host, not the rate
MIN_RATE_INTERVALS = 5  # fewer intervals than this measure no rate


def measured_rate_hz(times_usec: list[int]) -> float | None:
    """The rate of a stream from its samples' own timestamps: intervals over their count, less
    those longer than :data:`STALL_FACTOR` times the median (a host that did not run a process
    for a while); None below :data:`MIN_RATE_INTERVALS` intervals.  A mean, not a median: samples of a 200 Hz estimator
    sent on a 250 Hz loop come 4, 4, 4 and 8 ms apart, whose median says 250 Hz."""
    t = [b - a for a, b in zip(times_usec, times_usec[1:]) if b > a]
    if len(t) < MIN_RATE_INTERVALS:
        return None
    med = sorted(t)[len(t) // 2]
    kept = [x for x in t if x <= STALL_FACTOR * med]
    return 1e6 * len(kept) / sum(kept)
