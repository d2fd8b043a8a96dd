"""ESC telemetry and PX4's failure injection of motors (pure: the vehicle applies the answers).

**ESC telemetry.**  A PX4 whose ESCs report (DShot telemetry, UAVCAN) publishes ``esc_status``
and streams it as ESC_INFO and ESC_STATUS, four ESCs a message (``index`` 0, 4, ...;
``src/modules/mavlink/streams/ESC_INFO.hpp``, ``ESC_STATUS.hpp``), by default at 1 Hz on a
Normal link and 10 Hz on an Onboard one (``Mavlink::configure_streams_to_default``).  Here each
report is the simulated motor's: its speed in rpm, the battery's voltage, and the current its
shaft power draws through the battery model's efficiency (:class:`~.telemetry.Battery`).

**Failure injection.**  MAV_CMD_INJECT_FAILURE reaches PX4's failure injector only when
SYS_FAILURE_EN is 1; otherwise the MAVLink receiver answers DENIED
(``MavlinkReceiver::handle_message_command_both``, ``mavlink_receiver.cpp``).  v1.14's injector
(``FailureInjector::update``, ``src/modules/commander/failure_detector/FailureDetector.cpp``)
handles FAILURE_UNIT_SYSTEM_MOTOR: FAILURE_TYPE_OK clears, FAILURE_TYPE_OFF blocks the motor's
ESC telemetry (in SITL its simulator stops the motor), FAILURE_TYPE_WRONG makes the telemetry
lie (``manipulateEscStatus``: voltage and current × 0.1, rpm × 10); instance 0 means every
motor, 1..n one.  Here OFF also stops the simulated rotor, and FAILURE_TYPE_STUCK, which
v1.14 answers UNSUPPORTED for motors, holds the rotor at its speed (SPEC §16; the telemetry
then reports that speed, as a stuck motor's ESC would).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as m2

from mavlink_bridge import dialect

FAILURE_TYPE_OK = m2.FAILURE_TYPE_OK
FAILURE_TYPE_OFF = m2.FAILURE_TYPE_OFF
FAILURE_TYPE_STUCK = m2.FAILURE_TYPE_STUCK
FAILURE_TYPE_WRONG = m2.FAILURE_TYPE_WRONG
ESC_BATCH = 4  # ESCs per ESC_INFO / ESC_STATUS message
TEMPERATURE_UNKNOWN = 32767  # INT16_MAX: ESC_INFO's "no temperature"


@dataclass(frozen=True)
class Injection:
    """What the vehicle does for one MAV_CMD_INJECT_FAILURE: the ACK's result, and the rotors
    (0-based) to stop, to hold or to make work again."""

    result: int
    stop: tuple[int, ...] = ()
    stick: tuple[int, ...] = ()
    clear: tuple[int, ...] = ()
    text: str = ""


@dataclass
class FailureInjector:
    """The motor failures injected so far, as PX4's masks (bit i: motor i + 1)."""

    n_motors: int
    blocked: int = 0  # telemetry blocked (the motor is off)
    wrong: int = 0  # telemetry scaled wrong
    stuck: int = 0
    log: list[str] = field(default_factory=list)

    def command(self, enabled: bool, unit: int, kind: int, instance: int) -> Injection:
        """One MAV_CMD_INJECT_FAILURE (param1 unit, param2 type, param3 instance)."""
        if not enabled:
            return Injection(m2.MAV_RESULT_DENIED, text="failure injection off (SYS_FAILURE_EN 0)")
        if unit != m2.FAILURE_UNIT_SYSTEM_MOTOR:
            return Injection(m2.MAV_RESULT_UNSUPPORTED, text=f"failure unit {unit} not simulated")
        if instance == 0:
            motors = tuple(range(self.n_motors))
        elif 1 <= instance <= self.n_motors:
            motors = (instance - 1,)
        else:
            return Injection(
                m2.MAV_RESULT_UNSUPPORTED, text=f"no motor {instance} (1 to {self.n_motors})"
            )
        bits = sum(1 << i for i in motors)
        if kind == FAILURE_TYPE_OK:
            self.blocked &= ~bits
            self.wrong &= ~bits
            self.stuck &= ~bits
            return self._done(Injection(m2.MAV_RESULT_ACCEPTED, clear=motors), "ok", motors)
        if kind == FAILURE_TYPE_OFF:
            self.blocked |= bits
            self.stuck &= ~bits
            return self._done(Injection(m2.MAV_RESULT_ACCEPTED, stop=motors), "off", motors)
        if kind == FAILURE_TYPE_STUCK:
            self.stuck |= bits
            self.blocked &= ~bits
            return self._done(Injection(m2.MAV_RESULT_ACCEPTED, stick=motors), "stuck", motors)
        if kind == FAILURE_TYPE_WRONG:
            self.wrong |= bits
            return self._done(Injection(m2.MAV_RESULT_ACCEPTED), "esc telemetry wrong", motors)
        return Injection(m2.MAV_RESULT_UNSUPPORTED, text=f"failure type {kind} not simulated")

    def _done(self, inj: Injection, what: str, motors: tuple[int, ...]) -> Injection:
        text = f"CMD_INJECT_FAILURE, motor {', '.join(str(i + 1) for i in motors)} {what}"
        self.log.append(text)
        return Injection(inj.result, inj.stop, inj.stick, inj.clear, text)

    def manipulate(self, reports: EscReports) -> EscReports:
        """The telemetry as the injector leaves it (v1.14's ``manipulateEscStatus``)."""
        rpm, volt, amp = reports.rpm.copy(), reports.voltage_v.copy(), reports.current_a.copy()
        online = reports.online
        for i in range(len(rpm)):
            if self.blocked & (1 << i):
                rpm[i] = volt[i] = amp[i] = 0.0
                online &= ~(1 << i)
            elif self.wrong & (1 << i):
                volt[i] *= 0.1
                amp[i] *= 0.1
                rpm[i] *= 10.0
        return EscReports(rpm, volt, amp, online)


@dataclass(frozen=True, eq=False)
class EscReports:
    """Every ESC's report at one instant."""

    rpm: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray
    online: int  # bit i: ESC i reports


def esc_reports(
    speed_hz: np.ndarray, torque_coeff: np.ndarray, voltage_v: float, efficiency: float
) -> EscReports:
    """The ESCs' reports of motors spinning at ``speed_hz`` [rev/s]: rpm, the bus voltage, and
    the current of each shaft's power (drag torque c_tau w² times 2 pi w) over ``efficiency``."""
    w = np.abs(np.asarray(speed_hz, dtype=float))
    power = np.abs(torque_coeff) * w**2 * 2.0 * math.pi * w / efficiency
    n = len(w)
    return EscReports(60.0 * w, np.full(n, voltage_v), power / max(voltage_v, 1.0), (1 << n) - 1)


def esc_status_messages(r: EscReports, time_usec: int) -> list[Any]:
    """ESC_STATUS, four ESCs a message."""
    out = []
    for i0 in range(0, len(r.rpm), ESC_BATCH):
        sl = slice(i0, i0 + ESC_BATCH)
        pad = ESC_BATCH - len(r.rpm[sl])
        out.append(
            dialect.MAVLink_esc_status_message(
                i0,
                time_usec,
                [int(round(x)) for x in r.rpm[sl]] + [0] * pad,
                [float(x) for x in r.voltage_v[sl]] + [0.0] * pad,
                [float(x) for x in r.current_a[sl]] + [0.0] * pad,
            )
        )
    return out


def esc_info_messages(r: EscReports, time_usec: int, counter: int) -> list[Any]:
    """ESC_INFO, four ESCs a message: DShot, the online bits, no failure flags or errors."""
    n = len(r.rpm)
    out = []
    for i0 in range(0, n, ESC_BATCH):
        k = min(ESC_BATCH, n - i0)
        out.append(
            dialect.MAVLink_esc_info_message(
                i0,
                time_usec,
                counter & 0xFFFF,
                n,
                dialect.ESC_CONNECTION_TYPE_DSHOT,
                (r.online >> i0) & ((1 << k) - 1),
                [0] * ESC_BATCH,
                [0] * ESC_BATCH,
                [TEMPERATURE_UNKNOWN] * ESC_BATCH,
            )
        )
    return out
