"""``flightstack preflight``'s session: connect to a vehicle as the companion computer does,
read what the checklist needs (:mod:`mavlink_bridge.px4.preflight`), and never arm or move it.

It reads every parameter (PARAM_REQUEST_LIST, the missing ones again by index), asks for
ODOMETRY at the control rate (MAV_CMD_SET_MESSAGE_INTERVAL) and measures what arrives, then puts
the stream back to its default (interval 0); it keeps the last SYS_STATUS (the arming-check
health bit) and the vehicle's STATUSTEXT.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import codec
from mavlink_bridge.link import MavEndpoint
from mavlink_bridge.px4 import events as px4_events
from mavlink_bridge.px4.params import decode_value
from mavlink_bridge.px4.preflight import Check
from mavlink_bridge.px4.streams import measured_rate_hz

HEARTBEAT_TIMEOUT_S = 5.0
PARAMS_TIMEOUT_S = 15.0
MEASURE_S = 1.0  # 100 samples at 100 Hz: enough for the rate, short for the user


@dataclass
class Readings:
    """What the vehicle showed."""

    heartbeat: bool = False
    values: dict[str, float] = field(default_factory=dict)
    param_count: int = 0
    odometry_hz: float | None = None
    eph_m: float | None = None  # the estimator's horizontal uncertainty (ODOMETRY covariance)
    interval_ack: int | None = None
    prearm_ok: bool | None = None
    statustext: list[str] = field(default_factory=list)
    # PX4's failing checks from its events (their text -> the modes each blocks), or None
    # while no report came (mavlink_bridge.px4.events)
    px4_checks: dict[str, int] | None = None
    signed: bool | None = None


class PreflightSession:
    def __init__(self, link: str, rate_hz: float, signing_key: bytes | None = None) -> None:
        self.rate_hz = rate_hz
        self.ep = MavEndpoint(
            link, codec.STACK_SYSTEM, codec.STACK_COMPONENT, peer_systems=(codec.VEHICLE_SYSTEM,),
            signing_key=signing_key,
        )  # fmt: skip
        self.r = Readings()
        self._next_hb = 0.0
        self._odo_usec: list[int] = []
        self._measuring = False
        self._texts = codec.StatustextJoiner()

    def _pump(self, timeout_s: float) -> list[Any]:
        now = time.monotonic()
        if now >= self._next_hb:
            self.ep.send(codec.stack_heartbeat())
            self._next_hb = now + 1.0
        msgs = [
            m for m in self.ep.poll(timeout_s) if m.get_srcComponent() == codec.VEHICLE_COMPONENT
        ]
        for m in msgs:
            kind = m.get_type()
            if kind == "HEARTBEAT":
                self.r.heartbeat = True
            elif kind == "PARAM_VALUE":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                name = name.split("\x00")[0]
                self.r.values[name] = decode_value(m.param_value, m.param_type)
                self.r.param_count = m.param_count
            elif kind == "SYS_STATUS":
                self.r.prearm_ok = bool(
                    m.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
                )
            elif kind == "STATUSTEXT":
                text = self._texts.add(m)
                if text is not None:
                    self.r.statustext.append(text)
            elif kind == "EVENT":
                d = px4_events.decode(m)
                if d is not None and d.modes is None:  # a report starts: its checks follow
                    self.r.px4_checks = {}
                elif d is not None and self.r.px4_checks is not None:
                    self.r.px4_checks[d.text] = d.modes
            elif kind == "ODOMETRY":
                var = codec.pose_variance(m)
                self.r.eph_m = None if var is None else math.sqrt(max(0.0, var[0] + var[1]))
                if self._measuring:
                    self._odo_usec.append(int(m.time_usec))
            elif kind == "COMMAND_ACK" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
                self.r.interval_ack = int(m.result)
        return msgs

    def _until(self, done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            self._pump(0.05)
        return done()

    def read(self) -> Readings:
        self.ep.open()
        try:
            if not self._until(lambda: self.r.heartbeat, HEARTBEAT_TIMEOUT_S):
                return self.r
            self._read_params()
            self._measure_odometry()
            self._until(lambda: self.r.prearm_ok is not None, 3.0)
            if self.r.prearm_ok is False:
                # the vehicle says why: PX4 v1.14 reports its checks as events when they
                # change, and at once when asked (MAV_CMD_RUN_PREARM_CHECKS, a forced report)
                self.ep.send(codec.command_long(mavlink2.MAV_CMD_RUN_PREARM_CHECKS))
                self._until(lambda: self.r.px4_checks is not None, 3.0)
            if self.ep.signed:
                self.r.signed = self.ep.stats.bad_signature == 0
        finally:
            self.ep.close()
        return self.r

    def _read_params(self) -> None:
        self.ep.send(mavlink2.MAVLink_param_request_list_message(codec.VEHICLE_SYSTEM, 1))
        full = lambda: self.r.param_count > 0 and len(self.r.values) >= self.r.param_count  # noqa: E731
        self._until(full, PARAMS_TIMEOUT_S / 3)
        for _ in range(3):  # what a lossy link dropped, again by index
            if full() or not self.r.param_count:
                break
            have = len(self.r.values)
            for i in range(self.r.param_count):
                if len(self.r.values) > have + 50:
                    break
                self.ep.send(mavlink2.MAVLink_param_request_read_message(
                    codec.VEHICLE_SYSTEM, 1, b"", i))  # fmt: skip
            self._until(full, PARAMS_TIMEOUT_S / 3)

    def _measure_odometry(self) -> None:
        msg = codec.message_interval_command(codec.ODOMETRY_ID, 1e6 / self.rate_hz)
        self.ep.send(msg)
        self._until(lambda: self.r.interval_ack is not None, 2.0)
        self._measuring = True
        self._until(lambda: False, MEASURE_S)
        self._measuring = False
        self.r.odometry_hz = measured_rate_hz(self._odo_usec[1:])
        self.ep.send(codec.message_interval_command(codec.ODOMETRY_ID, 0))  # back as it was


def no_link_check(link: str) -> Check:
    return Check(
        "link", False, f"no HEARTBEAT from the vehicle on {link} in {HEARTBEAT_TIMEOUT_S:g} s",
        "the wiring, MAV_1_CONFIG = 102 (TELEM 2) and SER_TEL2_BAUD = the line's baud",
    )  # fmt: skip
