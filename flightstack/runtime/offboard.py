"""Offboard runtime: fly a controller on a task against a MAVLink vehicle.

Sequence: open the link, wait for the vehicle's HEARTBEAT, stream idle setpoints, enter
OFFBOARD, arm there (PX4 v1.14 indoors: Hold needs a global position), then answer every
ODOMETRY with one HIL_ACTUATOR_CONTROLS computed by the controller, until the task ends
(then it commands a landing).  The time base is the vehicle's: ``t = time_usec - t0`` of the
first ODOMETRY after the arming was accepted, so lockstep runs are reproducible.  Stale or
non-finite odometry stops commanding with a message and a non-zero exit, and so does a
vehicle that leaves OFFBOARD on its own (its failsafe, a ground station, a pilot) or
disarms: its HEARTBEAT says so.  Ctrl-C commands a landing (PX4 refuses a disarm in the air).
Only COMMAND_ACKs addressed to the stack (1:191) count as answers.
Logs: the MAVLink traffic as ``offboard.tlog`` and the controller's time series as
``offboard.csv`` (written on every exit path).
"""

from __future__ import annotations

import gc
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle
from flightstack.kpi import compute_kpis
from flightstack.runtime.budget import CycleBudget
from flightstack.runtime.runner import RunConfig, RunResult, build_controller
from flightstack.runtime.setpoints import AttitudePath
from flightstack.runtime.timesync import ClockSync
from flightstack.tasks import ReferenceSampler, make_task, reference_row
from mavlink_bridge import codec, dialect
from mavlink_bridge.clock import GcWatch
from mavlink_bridge.link import MavEndpoint, load_signing_key
from mavlink_bridge.px4.modes import FlightMode, mode_name, split_custom_mode
from mavlink_bridge.px4.preflight import MAX_EPH_M
from mavlink_bridge.px4.streams import MIN_RATE_INTERVALS, measured_rate_hz

MAX_ODOMETRY_STEP_US = 1_000_000  # a later sample more than 1 s ahead is refused
FLY_ON_MAX_S = 30.0  # flying on after a rotor loss: landed by then, or an error
UART_921600_BYTES_S = 921_600 / 10.0  # 8N1: ten bits a byte

EXIT_STALE = 3
EXIT_NO_VEHICLE = 4
EXIT_REFUSED = 5
EXIT_MODE_LOST = 6
EXIT_RATE = 7
EXIT_POSITION = 8
EXIT_START = 9
MAX_START_OFFSET_M = 0.5  # the task's first point may be this far from the vehicle at arming
# motion capture older than this (vehicle time, against PX4's ODOMETRY) is lost: twice
# EV_MAX_INTERVAL, the gap after which EKF2 no longer starts vision fusion
MOCAP_TIMEOUT_US = 400_000
NAV_STATE_OFFBOARD = 14  # vehicle_status.msg: the mode the stack arms in
MIN_RATE_SHARE = 0.95  # of the control rate, the least ODOMETRY rate the stack flies on
# a prestream whose samples say less than MIN_RATE_SHARE goes on until they span this much of
# the vehicle's time or number this many, and is judged on those: a sample a late host skipped
# then takes 1 % off the rate, and five are needed to refuse a full-rate stream (over the 0.1 s
# the demo and the lockstep flights stream, one did it); one at the rate ends on time, so a
# lockstep flight starts when it did
RATE_WINDOW_SAMPLES = 100
RATE_WINDOW_US = 1_000_000
# PX4's refusals (STATUSTEXT) and the parameter that lifts each, for a lab flight with no RC
REFUSAL_FIXES = {
    "Preflight Fail: No manual control input": (
        "fly a mode that needs no sticks (the stack arms in OFFBOARD), or connect a transmitter"
    ),
    "Preflight Fail: No valid global position estimate": (
        "PX4 v1.14 holds only on a global position (a GPS): arm in OFFBOARD, as the stack does"
    ),
    "Preflight Fail: No offboard signal": "stream setpoints before arming in OFFBOARD",
    "Preflight Fail: No connection to the ground control station": (
        "set NAV_DLL_ACT to 0, or connect a ground station"
    ),
    "Preflight Fail: No valid local position estimate": (
        "forward motion capture (--mocap LINK) and let EKF2 fuse it: EKF2_EV_CTRL = 11, "
        "EKF2_HGT_REF = 3"
    ),
}


class OffboardError(RuntimeError):
    """The flight had to stop; ``exit_code`` tells the CLI how."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class _TerminateError(Exception):
    pass


# the odometry age each controller flies with [ms], below what the link sweep found it to lose
# the vehicle at (docs/link-quality/link.md, NT03 at 100 Hz, 0-20 % loss): the FC flies with
# 20 ms of latency and loses the vehicle at 50 ms; the HC flies every level swept, up to 50 ms
# (its limit is the sweep's edge, with a margin). The GC was not swept: the FC's limit.
MAX_ODOMETRY_AGE_MS = {"fc": 35.0, "gc": 35.0, "hc": 75.0, "hc-revised": 75.0, "hc-original": 75.0}
# TIMESYNC requests per second (the offset and whether the vehicle's clock runs in real time)
TIMESYNC_HZ = 2.0


@dataclass(frozen=True)
class OffboardConfig:
    """Options of ``flightstack offboard`` (units in names)."""

    link: str = "udp:127.0.0.1:14550"
    controller: str = "hc"
    task: str = "nt03"
    gains: str = "physics"
    rate_hz: float = 100.0
    reference_derivatives: str = "exact"
    smooth_wn_rad_s: float = 10.0
    nt02_attitude: str = "x0"
    w_d_dot: str = "filtered"
    fc_schedule: bool = False
    duration_s: float | None = None
    log_dir: str | None = None
    heartbeat_timeout_s: float = 10.0
    odometry_timeout_s: float = 0.2
    command_timeout_s: float = 2.0
    land_at_end: bool = True
    urdf: str | None = None
    signing_key: str | None = None  # a key file: sign everything sent, accept only signed
    # "motors": HIL_ACTUATOR_CONTROLS (per rotor); "attitude": SET_ATTITUDE_TARGET with a 3-D
    # thrust (PX4's offboard interface, SPEC §13)
    setpoint: str = "motors"
    prestream_s: float = 1.0  # setpoints streamed before OFFBOARD is asked for (PX4's rule)
    # a vehicle's rotors are bounded and lag: protection on (SPEC section 14) unless asked off
    actuator_protection: bool = True
    # > 0: wait for odometry by polling this long before blocking (mavlink_bridge.link.wait_any;
    # for lockstep, where the stack and the vehicle take turns; it costs CPU in real time)
    spin_wait_s: float = 0.0
    # a sample older than this (TIMESYNC-judged age) is stale; None: the controller's
    # tolerance (MAX_ODOMETRY_AGE_MS), 0: not judged
    max_odometry_age_ms: float | None = None
    # the motion-capture system's channel (None: none; its poses are forwarded to the vehicle
    # as external vision, codec.encode_vision) and what the controller flies on: "px4" (PX4's
    # estimate, its ODOMETRY) or "mocap" (the motion-capture sample, PX4's ODOMETRY still the
    # clock that paces the loop)
    mocap: str | None = None
    state: str = "px4"
    # "detect": watch for a lost rotor (flightstack.fault.LossMonitor: the wrench residual on
    # the motors path, ESC telemetry on both), say so and record it; "fly-on" (motors path):
    # then fly flightstack.control.rotor_loss's cascade on the rotors left, brake, hold, land;
    # "none": no watch
    rotor_loss: str = "none"
    # the motion capture's lag from capture to the stack [ms]: a lockstep vehicle offers no
    # clock, and a forwarded pose is then stamped with its capture time plus this
    mocap_latency_ms: float = 10.0

    def __post_init__(self) -> None:
        age = self.max_odometry_age_ms
        if age is not None and not (math.isfinite(age) and 0.0 <= age <= 5000.0):
            raise ValueError(f"max_odometry_age_ms must be in [0, 5000] ms, got {age!r}")
        if self.setpoint not in ("motors", "attitude"):
            raise ValueError(f"setpoint must be motors or attitude, got {self.setpoint!r}")
        if self.state not in ("px4", "mocap"):
            raise ValueError(f"state must be px4 or mocap, got {self.state!r}")
        if self.rotor_loss not in ("none", "detect", "fly-on"):
            raise ValueError(f"rotor_loss must be none, detect or fly-on, got {self.rotor_loss!r}")
        if self.state == "mocap" and not self.mocap:
            raise ValueError("state mocap flies on the motion capture: give its link (mocap)")
        if not 0.0 <= self.spin_wait_s <= 0.01:
            raise ValueError(f"spin_wait_s must be in [0, 0.01] s, got {self.spin_wait_s!r}")

    @property
    def age_limit_ms(self) -> float:
        """The odometry age beyond which a sample is stale [ms] (0: ages are not judged)."""
        if self.max_odometry_age_ms is not None:
            return self.max_odometry_age_ms
        return MAX_ODOMETRY_AGE_MS.get(self.controller, MAX_ODOMETRY_AGE_MS["hc"])

    def run_config(self) -> RunConfig:
        return RunConfig(
            controller=self.controller,
            task=self.task,
            gains=self.gains,
            reference_derivatives=self.reference_derivatives,
            smooth_wn_rad_s=self.smooth_wn_rad_s,
            control_hz=self.rate_hz,
            physics_hz=self.rate_hz,
            duration_s=self.duration_s,
            nt02_attitude=self.nt02_attitude,
            w_d_dot=self.w_d_dot,
            fc_schedule=self.fc_schedule,
            urdf=self.urdf,
            actuator_protection=self.actuator_protection,
        )


def _result_name(result: int) -> str:
    """MAV_RESULT's name for a COMMAND_ACK's result (its number when MAVLink has none)."""
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


class OffboardSession:
    """One offboard flight.  The constructor does no I/O; :meth:`fly` does."""

    def __init__(
        self, cfg: OffboardConfig, vehicle: VehicleModel | None = None, announce=print
    ) -> None:
        self.cfg = cfg
        self.vehicle = vehicle or load_vehicle(cfg.urdf or default_urdf_path())
        self.run_cfg = cfg.run_config()
        self.task = make_task(cfg.task, cfg.duration_s, cfg.nt02_attitude)
        from dynamics.kernels import warm_up_said
        from flightstack.control.kernels import warm_up

        # the laws' kernels, before the link opens (no flight waits for a compiler): loaded from
        # their cache in ~0.1 s, compiled on a machine's first run (or a new CPU: the cache is
        # per CPU) in ~10-30 s, which is said before and after
        warm_up_said(warm_up, lambda event: announce(json.dumps(event)))
        self.controller = build_controller(self.run_cfg, self.vehicle)
        self.attitude_path = (
            AttitudePath(self.vehicle, getattr(self.controller, "alloc", None))
            if cfg.setpoint == "attitude"
            else None
        )
        dt = 1.0 / cfg.rate_hz
        self.n = int(round(self.task.duration_s * cfg.rate_hz))
        self.t_grid = np.arange(self.n) * dt
        self.table = ReferenceSampler(
            self.task, cfg.reference_derivatives, dt, cfg.smooth_wn_rad_s
        ).sample(self.t_grid)
        log_dir = Path(cfg.log_dir) if cfg.log_dir else None
        self.log_dir = log_dir
        # called each control cycle with (t_s, state, u): a live view's hook
        self.observer: Callable[[float, Any, np.ndarray], None] | None = None
        self.ep = MavEndpoint(
            cfg.link,
            codec.STACK_SYSTEM,
            codec.STACK_COMPONENT,
            peer_systems=(codec.VEHICLE_SYSTEM,),
            tlog=log_dir / "offboard.tlog" if log_dir else None,
            signing_key=load_signing_key(cfg.signing_key) if cfg.signing_key else None,
        )
        self.ep.spin_s = cfg.spin_wait_s
        from mavlink_bridge.mocap import MOCAP_SYSTEM

        self.mocap_ep = (
            MavEndpoint(cfg.mocap, codec.STACK_SYSTEM, codec.STACK_COMPONENT, (MOCAP_SYSTEM,))
            if cfg.mocap
            else None
        )
        self.mocap_last: codec.Odometry | None = None
        self.mocap_stats = {"received": 0, "forwarded": 0, "rejected": 0}
        self.loss: Any = None
        if cfg.rotor_loss != "none":
            from flightstack.fault import LossMonitor

            self.loss = LossMonitor(self.vehicle, motors_path=self.attitude_path is None)
        self._loss_said = False
        # fly-on: the cascade for each rotor's loss, built now (its modules, scipy's solvers
        # and the allocation over the other rotors: ~0.8 CPU-s in a fresh process), not at the
        # loss, where a busy host would leave PX4 without a setpoint for COM_OF_LOSS_T
        self._cascades: dict[int, Any] = {}
        if cfg.rotor_loss == "fly-on":
            self._cascades = self._build_cascades()
        self._flyer: Any = None  # fly-on: the cascade, and its LandingPlan
        self._plan: Any = None
        self.fly_on: dict[str, Any] | None = None
        self._mocap_lost_said = False
        self.px4_eph_m: float | None = None  # PX4's horizontal uncertainty, last ODOMETRY
        self._idle_p_W: Any = None  # the vehicle's position in the last idle answer
        self._idle_odo: Any = None  # the sample the last idle setpoint answered
        self._vision_out: list[codec.Odometry] = []  # poses to forward with the next sample
        # a real-time flight's poses (and their arrival stamps) to forward after the setpoint
        self._vision_late: list[tuple[codec.Odometry, int]] = []
        self._forwarded_us: int | None = None  # the capture time of the last pose forwarded
        self._flight_t0_us: int | None = None  # the flight's first sample time
        self.announce = announce
        nrot = self.vehicle.n_rotors
        self.log = {
            k: np.full((self.n, m), np.nan)
            for k, m in (("p", 3), ("v", 3), ("q", 4), ("w", 3), ("u", nrot))
        }
        self.filled = np.zeros(self.n, dtype=bool)
        self.rejected_odometry = 0
        self.rejected_heartbeats = 0
        self.cycles = 0
        self.budget = CycleBudget(self.n, cfg.rate_hz)
        self._next_heartbeat = 0.0
        self._pending: list[Any] = []
        self._seen_usec = -1  # the vehicle's clock before the flight (ODOMETRY time_usec)
        self._flying = False
        self._streaming = False
        self._idle_sent = 0
        self._gc_watch: GcWatch | None = None
        self._interrupted = False  # a SIGINT or SIGTERM has stopped the flight
        self.gc_stats: dict[str, float] = {}
        self.clock = ClockSync()
        self._next_timesync = 0.0
        self.ages_ms: list[float] = []  # of each sample judged (a real-time vehicle's)
        self._oldest: tuple[float, int] = (-1.0, 0)  # the oldest judged sample: age, stamp
        self.old_odometry = 0  # samples older than cfg.age_limit_ms, left unanswered
        self._last_old_ms = 0.0
        self._sample_usec: list[int] = []  # the prestream's sample times: the rate we get
        self.odometry_rate: dict[str, Any] = {}
        self._prestream_counts = (0, 0)
        self.statustext: list[str] = []  # what the vehicle said (PX4's reasons for a refusal)
        self._texts = codec.StatustextJoiner()
        # PX4's failing checks, from its events (the last report: text -> the modes blocked)
        self.px4_checks: dict[str, int] = {}
        self._event_seq: int | None = None

    # --- helpers ----------------------------------------------------------------------------

    def _poll(self, timeout_s: float) -> list[Any]:
        if self._pending:
            out, self._pending = self._pending, []
            return out
        msgs = self.ep.poll(timeout_s)
        # the motion capture is read when a sample of the vehicle's came (it is needed then),
        # not for every batch: a flood of other messages costs no extra reads
        if self.mocap_ep is not None and (
            not self._flying or any(m.get_type() == "ODOMETRY" for m in msgs)
        ):
            self._drain_mocap()
        for msg in msgs:
            kind = msg.get_type()
            if kind == "TIMESYNC" and msg.tc1 != 0:  # an answer to one of ours
                self.clock.add(msg.ts1, msg.tc1, time.monotonic_ns())
            elif kind == "TIMESYNC" and msg.get_srcSystem() == codec.VEHICLE_SYSTEM:
                # PX4's own request (10 Hz on Onboard): answered with this clock, its ts1
                # echoed, as MAVSDK and MAVROS answer; PX4 judges the round trip
                self.ep.send(mavlink2.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1))
            elif kind == "STATUSTEXT" and msg.get_srcComponent() == codec.VEHICLE_COMPONENT:
                self._statustext(msg)
            elif kind == "EVENT" and msg.get_srcSystem() == codec.VEHICLE_SYSTEM:
                self._px4_event(msg)
            elif kind in ("ESC_STATUS", "ESC_INFO") and self.loss is not None and self._flying:
                self.loss.esc_message(msg)
        if not self._flying:
            for msg in msgs:
                if msg.get_type() == "ODOMETRY":
                    self._follow_clock(msg)
                    if self._streaming:
                        self._answer_idle(msg)
        return msgs

    def _drain_mocap(self) -> None:
        """What the motion capture sent meanwhile: each pose forwarded to the vehicle as
        external vision (PX4's docs: ODOMETRY, frame_id LOCAL_FRD), stamped on arrival
        (:meth:`_vehicle_now_us`), the newest kept.  Forwarded
        before the answer to the ODOMETRY that came with it, on the same socket, so the vehicle
        has it first (and a lockstep flight stays deterministic)."""
        assert self.mocap_ep is not None
        for msg in self.mocap_ep.poll(0.0):
            if msg.get_type() != "ODOMETRY":
                continue
            try:
                odo = codec.decode_odometry(msg)
            except codec.CodecError:
                self.mocap_stats["rejected"] += 1
                continue
            last = self.mocap_last
            t0 = self._flight_t0_us
            if t0 is not None and odo.time_usec < t0:
                continue  # captured before the flight (the vehicle restarted its sensors)
            if last is not None and odo.time_usec <= last.time_usec:
                self.mocap_stats["rejected"] += 1  # out of order or repeated
                continue
            self.mocap_last = odo
            self.mocap_stats["received"] += 1
            if not codec.vision_due(odo.time_usec, self._forwarded_us):
                continue  # the controller may fly on it; PX4 gets VISION_HZ of them
            self._forwarded_us = odo.time_usec
            if self._real_time_clock():
                if self._flying:  # after this cycle's setpoint: it must not wait behind a pose
                    self._vision_late.append((odo, self._vehicle_now_us()))
                else:
                    self._forward(odo, self._vehicle_now_us())
            else:
                self._vision_out.append(odo)

    def _start_flight_vision(self, t0_us: int) -> None:
        """The flight's first sample: motion capture from before it is not flown on nor
        forwarded any more, and the forwarding's decimation starts again (a lockstep vehicle
        restarts its sensors here, and a run must not depend on the wall-clock time before)."""
        self._flight_t0_us = t0_us
        self._forwarded_us = None
        self._vision_out = [o for o in self._vision_out if o.time_usec >= t0_us]
        if self.mocap_last is not None and self.mocap_last.time_usec < t0_us:
            self.mocap_last = None

    def _real_time_clock(self) -> bool:
        return self.clock.offset_ns is not None and self.clock.real_time

    def _forward(self, odo: codec.Odometry, stamp_us: int) -> None:
        if self.ep.send(codec.encode_vision(odo.state, max(odo.time_usec, stamp_us))):
            self.mocap_stats["forwarded"] += 1

    def _forward_pending(self) -> None:
        """A vehicle whose clock does not run in real time (lockstep) has no clock to stamp
        an arrival with: the poses that came are forwarded as its next ODOMETRY is handled,
        stamped with their capture time plus the motion capture's nominal lag (the arrival a
        real-time vehicle's clock would show).  Stamps and forwarding then depend on capture
        times alone, not on how the reads fell between the two sockets (a pose one turn late
        is fused at the same instant: EKF2's horizon covers it), and a run repeats."""
        lag_us = int(round(self.cfg.mocap_latency_ms * 1000))
        for odo in self._vision_out:
            self._forward(odo, odo.time_usec + lag_us)
        self._vision_out.clear()

    def _vehicle_now_us(self) -> int:
        """The vehicle's clock now (TIMESYNC's offset; a vehicle whose clock runs in real
        time): what a forwarded pose is stamped with, its arrival here, as a companion stamps
        poses (EKF2_EV_DELAY is then the capture-to-arrival lag)."""
        off = self.clock.offset_ns
        assert off is not None
        return (time.monotonic_ns() + off) // 1000

    def _px4_eph(self, msg: Any) -> float | None:
        """PX4's horizontal position uncertainty from an ODOMETRY's pose covariance (None: the
        sender gives none, as a truth-fed simulation does)."""
        var = codec.pose_variance(msg)
        if var is None:
            return None
        return math.sqrt(max(0.0, float(var[0] + var[1])))

    def check_position(self) -> None:
        """Before arming: PX4 flies the auto modes (and arms in Hold) only on a valid local
        position; refuse with what provides one when its ODOMETRY says it has none."""
        eph = self.px4_eph_m
        if eph is not None and eph > MAX_EPH_M:
            got = (
                f"motion capture arrives ({self.mocap_stats['forwarded']} poses forwarded), so "
                "PX4 does not fuse it: EKF2_EV_CTRL must include bits 0 and 1 and EKF2_EV_DELAY "
                "cover its latency"
                if self.mocap_stats["forwarded"]
                else "no motion capture is forwarded: give --mocap LINK (the simulated vehicle "
                "sends it to udp:127.0.0.1:14600 by default)"
            )
            raise OffboardError(
                f"PX4 has no local position (its ODOMETRY says eph {eph:.1f} m, limit "
                f"{MAX_EPH_M:g} m): {got}; `flightstack preflight` shows the estimator's lines",
                EXIT_POSITION,
            )

    def check_start(self) -> None:
        """Before arming: the task must begin where the vehicle is. A reference that starts
        metres away (``--task hover`` is at 1 m over the origin; the vehicle stands where
        ``vehicle --start-m`` or the lab put it) is a step the controller would fly at full
        effort the moment it is armed."""
        p = self._idle_p_W
        if p is None:
            return
        start = self.task.initial_state.p_W
        off = float(np.linalg.norm(np.asarray(p) - start))
        if off > MAX_START_OFFSET_M:
            raise OffboardError(
                f"the task {self.task.name!r} starts at ({start[0]:.2f}, {start[1]:.2f}, "
                f"{start[2]:.2f}) m, {off:.2f} m from the vehicle at ({p[0]:.2f}, {p[1]:.2f}, "
                f"{p[2]:.2f}) m (ENU; limit {MAX_START_OFFSET_M:g} m): fly a task that begins "
                "where the vehicle is (a waypoint file whose first point is its position), "
                "or move the vehicle (the simulated one: `vehicle --start-m X,Y,Z`)",
                EXIT_START,
            )

    def _px4_event(self, msg: Any) -> None:
        """PX4's events (:mod:`mavlink_bridge.px4.events`): a check report is a summary, then
        one event per failing check; a gap in the sequence is asked for again (REQUEST_EVENT)."""
        from mavlink_bridge.px4 import events

        seq = int(msg.sequence)
        last = self._event_seq
        if last is not None and 0 < ((seq - last) & 0xFFFF) < 0x8000:
            if seq != (last + 1) & 0xFFFF:  # some were lost on the way: ask for them
                self.ep.send(dialect.MAVLink_request_event_message(
                    codec.VEHICLE_SYSTEM, codec.VEHICLE_COMPONENT, (last + 1) & 0xFFFF,
                    (seq - 1) & 0xFFFF,
                ))  # fmt: skip
            self._event_seq = seq
        elif last is None:
            self._event_seq = seq
        d = events.decode(msg)
        if d is None:
            return
        if d.modes is None:  # a new report: the checks that follow are the failing ones
            self.px4_checks = {}
        else:
            self.px4_checks[d.text] = d.modes

    def _px4_reasons(self, nav_state: int) -> list[str]:
        """The failing checks PX4's events named that block ``nav_state``, in PX4's words."""
        return [f"Preflight Fail: {t}" for t, m in self.px4_checks.items() if m >> nav_state & 1]

    def _statustext(self, msg: Any) -> None:
        """Keep the vehicle's texts, a chunked one joined."""
        text = self._texts.add(msg)
        if text is not None and len(self.statustext) < 50:
            self.statustext.append(text)

    def _answer_idle(self, msg: Any) -> None:
        """Before the flight, every ODOMETRY is answered with an idle setpoint: the stream
        PX4 wants to see before (and while) it switches to OFFBOARD."""
        try:
            odo = codec.decode_odometry(msg)
        except codec.CodecError:
            self.rejected_odometry += 1
            return
        if self._vision_out:
            self._forward_pending()
        self.ep.send(self._idle_setpoint(odo))
        self._idle_sent += 1
        self._idle_p_W = odo.state.p_W
        self._idle_odo = odo
        if len(self._sample_usec) < 10_000:
            self._sample_usec.append(odo.time_usec)

    def _follow_clock(self, msg: Any) -> None:
        """Before the flight: follow the vehicle's clock, as it streams, so that the flight's
        first sample must continue it (a stray sample cannot reset the time base)."""
        try:
            t = codec.decode_odometry(msg).time_usec
        except codec.CodecError:
            return
        self.px4_eph_m = self._px4_eph(msg)
        if self._seen_usec < 0 or self._seen_usec < t <= self._seen_usec + MAX_ODOMETRY_STEP_US:
            self._seen_usec = t

    def _heartbeat(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self.ep.send(codec.stack_heartbeat())
            self._next_heartbeat = now + 1.0
        if now >= self._next_timesync:
            self.ep.send(mavlink2.MAVLink_timesync_message(0, time.monotonic_ns()))
            self._next_timesync = now + 1.0 / TIMESYNC_HZ

    def _wait(
        self, what: str, timeout_s: float, accept, resend=None, code: int = EXIT_NO_VEHICLE
    ) -> Any:
        deadline = time.monotonic() + timeout_s
        next_resend = 0.0
        while True:
            now = time.monotonic()
            if now > deadline:
                raise OffboardError(f"no {what} within {timeout_s:g} s on {self.ep.spec}", code)
            self._heartbeat(now)
            if resend is not None and now >= next_resend:
                resend()
                next_resend = now + 0.5
            msgs = self._poll(min(0.1, max(0.0, deadline - now)))
            for i, msg in enumerate(msgs):
                got = accept(msg)
                if got is not None:
                    self._pending = msgs[i + 1 :] + self._pending  # keep what came after
                    return got

    @staticmethod
    def _for_us(m: Any) -> bool:
        """A reply addressed to the stack (or broadcast), from the vehicle's autopilot."""
        return (
            m.get_srcComponent() == codec.VEHICLE_COMPONENT
            and m.target_system in (0, codec.STACK_SYSTEM)
            and m.target_component in (0, codec.STACK_COMPONENT)
        )

    def _command(self, msg: Any, name: str, stop_stream: bool = False) -> None:
        """Send ``msg`` until its COMMAND_ACK.  ``stop_stream``: the idle stream stops as the
        command leaves, so that every idle setpoint reaches the vehicle before it (one
        socket keeps the order) and none can be taken for an answer of the flight."""

        def send() -> None:
            if stop_stream:
                self._streaming = False
                if self._idle_odo is not None:
                    # one idle setpoint just ahead of each attempt (one socket keeps the
                    # order): PX4 arms in OFFBOARD only with a setpoint younger than
                    # COM_OF_LOSS_T, and a resend after a lost ACK must not find it stale
                    self.ep.send(self._idle_setpoint(self._idle_odo))
            self.ep.send(msg)

        refusals: list[int] = []

        def accept(m: Any) -> bool | None:
            if m.get_type() == "COMMAND_ACK" and m.command == msg.command and self._for_us(m):
                if m.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED:
                    # e.g. OFFBOARD before the stream is seen, or an arming check that fails
                    # (PX4 v1.14's Commander answers TEMPORARILY_REJECTED to an arm it
                    # denies): stream again, and ask again until the time is up
                    self._streaming = self._streaming or stop_stream
                    refusals.append(m.result)
                    return None
                if m.result != mavlink2.MAV_RESULT_ACCEPTED:
                    raise OffboardError(
                        f"the vehicle refused {name} ({_result_name(m.result)})", EXIT_REFUSED
                    )
                return True
            return None

        said = len(self.statustext)
        try:
            self._wait(
                f"COMMAND_ACK for {name}",
                self.cfg.command_timeout_s,
                accept,
                send,
                EXIT_REFUSED,
            )
        except OffboardError as exc:
            if refusals and "no COMMAND_ACK" in str(exc):
                n = len(refusals)
                exc = OffboardError(
                    f"the vehicle refused {name} ({_result_name(refusals[-1])}"
                    + (f", {n} times in {self.cfg.command_timeout_s:g} s)" if n > 1 else ")"),
                    EXIT_REFUSED,
                )
            said_now = self.statustext[said:]
            if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:  # and PX4's events' checks
                said_now += self._px4_reasons(NAV_STATE_OFFBOARD)
            reasons = list(dict.fromkeys(said_now))  # PX4's words, once each
            if not reasons:
                raise exc from None
            fixes = [f for f in (REFUSAL_FIXES.get(r) for r in reasons) if f]
            # what happened (a refusal with its MAV_RESULT, or no answer), then PX4's words
            raise OffboardError(
                f"{exc}: {'; '.join(reasons)}" + (f" ({'; '.join(fixes)})" if fixes else ""),
                EXIT_REFUSED,
            ) from exc

    # --- flight -----------------------------------------------------------------------------

    def connect(self) -> None:
        self.ep.open()
        if self.mocap_ep is not None:
            self.mocap_ep.open()
        self.announce(
            json.dumps(
                {
                    "event": "listening" if self.ep.spec.kind == "udpin" else "started",
                    "link": str(self.ep.spec),
                    "local_port": self.ep.local_port,
                    "mocap_port": None if self.mocap_ep is None else self.mocap_ep.local_port,
                }
            )
        )
        hint = (
            " If both ends listen (udp:/udpin:), start the vehicle with udpout:HOST:PORT."
            if self.ep.spec.kind == "udpin"
            else " Is the vehicle listening on that port?"
        )
        if self.ep.spec.kind == "serial":
            hint += (
                " On a Pixhawk: MAVLink runs on TELEM 2 only with MAV_1_CONFIG = 102, at "
                f"SER_TEL2_BAUD, which must be this line's {self.ep.spec.baud} baud."
            )
        try:
            self._wait(
                "HEARTBEAT from the vehicle (system 1)",
                self.cfg.heartbeat_timeout_s,
                lambda m: (
                    True
                    if m.get_type() == "HEARTBEAT"
                    and m.get_srcComponent() == codec.VEHICLE_COMPONENT
                    else None
                ),
            )
        except OffboardError as exc:
            raise OffboardError(
                f"{exc}: is the vehicle running and sending to this port?{hint}", exc.exit_code
            ) from None

    def request_odometry_rate(self) -> None:
        """Ask for ODOMETRY at the control rate (MAV_CMD_SET_MESSAGE_INTERVAL): PX4 streams it
        at its MAVLink mode's rate (Onboard: 30 Hz) until a companion asks; and turn off the
        Onboard streams the stack does not read (:data:`~mavlink_bridge.codec.STREAMS_NOT_READ`),
        which cost it a parse each and the UART its bytes."""
        msg = codec.message_interval_command(codec.ODOMETRY_ID, 1e6 / self.cfg.rate_hz)
        self._command(msg, "ODOMETRY at the control rate (SET_MESSAGE_INTERVAL)")
        # the streams it does not read, off: their ACKs (DENIED for one a vehicle lacks) come
        # after the one awaited above and are not waited for
        for msg_id in codec.STREAMS_NOT_READ:
            if self.loss is not None and msg_id in (codec.ESC_INFO_ID, codec.ESC_STATUS_ID):
                continue  # read: the rotor-loss watch's ESC telemetry (Onboard: 10 Hz)
            self.ep.send(codec.message_interval_command(msg_id, -1))
        if self.loss is not None and self.attitude_path is not None:
            # the attitude path knows a loss from the ESCs alone: ESC_STATUS at 50 Hz (its
            # rpm; ~5 kB/s), so that the cascade takes over before PX4's five-rotor allocation
            # has thrown the vehicle about (10 Hz: 0.3 s, and metres, later)
            from flightstack.fault import ESC_STATUS_ATTITUDE_HZ

            us = 1e6 / ESC_STATUS_ATTITUDE_HZ
            self.ep.send(codec.message_interval_command(codec.ESC_STATUS_ID, us))

    def _stream_rate(self) -> tuple[float | None, float]:
        """The prestream's ODOMETRY rate (None: not measurable) and the share of the link's
        messages that arrived meanwhile (the rate is scaled back by it: the samples the link
        lost are the stream's, as the sequence numbers say)."""
        got_n = self.ep.stats.received - self._prestream_counts[0]
        lost_n = self.ep.stats.seq_lost - self._prestream_counts[1]
        kept = got_n / (got_n + lost_n) if got_n + lost_n > 0 else 1.0
        measured = measured_rate_hz(self._sample_usec[1:])  # the first may predate the request
        return (None if measured is None else measured / max(kept, 0.01)), kept

    def check_odometry_rate(self) -> None:
        """The rate the samples of the prestream came at (their own timestamps, host stalls left
        out: :func:`~mavlink_bridge.px4.streams.measured_rate_hz`) against the control rate;
        refuse to fly below 95 % of it, naming what limits a PX4 stream."""
        samples = self._sample_usec[1:]
        want = self.cfg.rate_hz
        got, kept = self._stream_rate()
        if got is None:  # the prestream waits for enough; a stream of equal stamps has none
            raise OffboardError(
                f"ODOMETRY's rate cannot be measured: {len(samples) + 1} samples in the prestream "
                "and their timestamps do not advance; is the vehicle's estimator running "
                "(`flightstack preflight`)?",
                EXIT_RATE,
            )
        self.odometry_rate = {
            "requested_hz": want,
            "measured_hz": round(got, 2),
            "samples": len(samples),
            "link_kept_share": round(kept, 4),
        }
        if got < MIN_RATE_SHARE * want:
            raise OffboardError(
                f"ODOMETRY arrives at {got:.1f} Hz, the control rate is {want:g} Hz: PX4 sends "
                "it no faster than EKF2 updates (IMU_INTEG_RATE's samples summed per "
                "EKF2_PREDICT_US, in whole samples: 125 Hz at 250 and 10000; `flightstack "
                "px4-params` writes a pair for the rate) and slows every stream when the link's "
                "data rate is exceeded (MAV_1_RATE: 92160 B/s for a 921600-baud TELEM2); "
                "`flightstack preflight` shows which",
                EXIT_RATE,
            )

    def fly(self) -> RunResult:
        """Connect, arm, enter OFFBOARD and fly the task; returns the logged time series.

        Interrupted (SIGINT or SIGTERM), it commands PX4's landing, writes the logs and raises
        KeyboardInterrupt, with SIGINT ignored from the interruption on: a second press must
        cancel neither the hand-over nor the logs."""
        wall0 = time.perf_counter()
        self._interrupted = False
        previous = signal.signal(signal.SIGTERM, self._on_signal)
        previous_int = signal.signal(signal.SIGINT, self._on_signal)
        try:
            self.connect()
            self.request_odometry_rate()
            self._prestream(self.cfg.prestream_s)
            self.check_odometry_rate()
            self.check_position()
            self.check_start()
            # keep the start-up heap out of collections during the control loop; collected
            # before arming, so that the first samples of the flight do not wait out its pause
            gc.collect()
            gc.freeze()
            # the lab's sequence on PX4 v1.14: OFFBOARD while the setpoints stream, then arm
            # there (indoors Hold needs a global position and refuses to arm; OFFBOARD needs
            # only the attitude, the rates and the offboard signal: mode_requirements.cpp)
            self._command(codec.offboard_mode_command(), "OFFBOARD mode")
            self._command(codec.arm_command(True), "arm", stop_stream=True)
            self._gc_watch = GcWatch()
            self.budget.begin()
            try:
                self._loop()
            finally:
                self.budget.end()
            if self.cfg.land_at_end:
                self.ep.send(codec.land_command())
        except (KeyboardInterrupt, _TerminateError):
            # a second Ctrl-C (an impatient user, or a supervisor that signals the process
            # group) must not cancel the hand-over nor the log writing: `_on_signal` raises
            # once only
            # PX4 refuses a disarm in the air: hand the vehicle to its own landing instead
            self.announce(json.dumps({"event": "interrupted", "action": "land"}))
            self._safe_send(codec.land_command())
            raise KeyboardInterrupt from None
        finally:
            try:
                if self._gc_watch is not None:
                    self.gc_stats = self._gc_watch.stop()
                result = self.result(time.perf_counter() - wall0)
                self.write_logs(result)
                self.ep.close()
                if self.mocap_ep is not None:
                    self.mocap_ep.close()
            finally:
                # after an interruption SIGINT stays ignored: the caller is on its way out
                # (the command line exits 130), and a press meanwhile must not kill it
                signal.signal(signal.SIGTERM, previous)
                signal.signal(signal.SIGINT, signal.SIG_IGN if self._interrupted else previous_int)
        return result

    def _idle_setpoint(self, odo: codec.Odometry) -> Any:
        """What the stack streams before the flight: no thrust, the attitude it has."""
        if self.cfg.setpoint == "attitude":
            from dynamics.frames import q_enu_flu_to_ned_frd

            return codec.encode_attitude_target(
                q_enu_flu_to_ned_frd(odo.state.q_WB), np.zeros(3), odo.time_usec // 1000
            )
        return codec.encode_actuators(
            np.zeros(self.vehicle.n_rotors), self.vehicle.max_speed_hz, odo.time_usec, armed=False
        )

    def _rate_settled(self) -> bool:
        """Whether the prestream's samples settle ODOMETRY's rate: past the first, enough of
        them to measure one, and either at the control rate or :data:`RATE_WINDOW_SAMPLES` of
        them (:data:`RATE_WINDOW_US` of the vehicle's time) to judge a slower one on."""
        t = self._sample_usec[1:]
        if len(t) < MIN_RATE_INTERVALS + 1:
            return False
        if len(t) >= RATE_WINDOW_SAMPLES or t[-1] - t[0] >= RATE_WINDOW_US:
            return True
        got, _ = self._stream_rate()
        return got is not None and got >= MIN_RATE_SHARE * self.cfg.rate_hz

    def _prestream(self, seconds: float) -> None:
        """PX4 enters OFFBOARD only while setpoints already stream: answer the vehicle's
        odometry with idle setpoints for ``seconds`` (and on, until the flight starts)."""
        self._streaming = True
        self._prestream_counts = (self.ep.stats.received, self.ep.stats.seq_lost)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline or self._idle_sent < 3 or not self._rate_settled():
            now = time.monotonic()
            if now > deadline + self.cfg.heartbeat_timeout_s:
                n = len(self._sample_usec)
                raise OffboardError(
                    (f"only {n} ODOMETRY samples" if n else "no ODOMETRY to answer")
                    + f" within {seconds + self.cfg.heartbeat_timeout_s:g} s on "
                    f"{self.ep.spec}: the vehicle streams "
                    + ("too slowly to measure its rate?" if n else "none?"),
                    EXIT_NO_VEHICLE,
                )
            self._heartbeat(now)
            self._poll(0.05)

    def _on_signal(self, signum: int, _frame: object) -> None:
        # the first SIGINT or SIGTERM interrupts the flight; any after it is ignored, however
        # soon it comes (even before the handler of the first has run a line)
        if self._interrupted:
            return
        self._interrupted = True
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise _TerminateError()

    def _safe_send(self, msg: Any) -> None:
        try:
            self.ep.send(msg)
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass

    def _loop(self) -> None:
        cfg = self.cfg
        t0_us: int | None = None
        last_us = self._seen_usec
        self._flying = True
        self._streaming = False
        last_valid = time.monotonic()
        state_ref = None
        last_answer: Any = None  # the command sent for the last sample (resent on a repeat)
        budget = self.budget
        cpu = budget.cpu_ns
        c0 = cpu()
        while True:
            now = time.monotonic()
            self._heartbeat(now)
            # Read what arrived before judging staleness: if this process was not run for a
            # while (a host stall), the samples that came meanwhile are waiting in the socket.
            msgs = self._poll(max(0.0, cfg.odometry_timeout_s - (now - last_valid)))
            woke = time.monotonic_ns()
            if not msgs:
                stale = time.monotonic() - last_valid
                if stale > cfg.odometry_timeout_s:
                    old = (
                        f"; the samples that came were {self._last_old_ms:.0f} ms old "
                        f"(limit {cfg.age_limit_ms:g} ms)"
                        if self.old_odometry and self._last_old_ms > 0
                        else ""
                    )
                    raise OffboardError(
                        f"stale odometry: no valid ODOMETRY for {stale:.2f} s "
                        f"(limit {cfg.odometry_timeout_s} s){old}; stopped commanding",
                        EXIT_STALE,
                    )
            for msg in msgs:
                if msg.get_type() == "HEARTBEAT":
                    self._check_heartbeat(msg)
                    continue
                if msg.get_type() != "ODOMETRY":
                    continue
                try:
                    odo = codec.decode_odometry(msg)
                except codec.CodecError:
                    self.rejected_odometry += 1
                    continue
                first = t0_us is None
                if not first and odo.time_usec == last_us and last_answer is not None:
                    # the vehicle sent the sample again (its answer was lost on the way, in
                    # lockstep): answer it again
                    self.ep.send(last_answer)
                    last_valid = time.monotonic()
                    continue
                if last_us >= 0 and not (
                    (last_us < odo.time_usec or (first and odo.time_usec == last_us))
                    and odo.time_usec <= last_us + MAX_ODOMETRY_STEP_US
                ):
                    # time going backwards, repeated, or leaping ahead: not the vehicle's clock
                    self.rejected_odometry += 1
                    continue
                if self._too_old(odo):
                    continue  # the vehicle's, but late: unanswered, and the stale timer runs on
                if first:
                    self._start_flight_vision(odo.time_usec)
                if self._vision_out:
                    self._forward_pending()
                state = self._flight_state(msg, odo)
                if self.loss is not None:
                    self.loss.sample(odo.time_usec * 1e-6, state)
                    self._say_loss(odo.time_usec)
                last_valid = time.monotonic()
                last_us = odo.time_usec
                if t0_us is None:
                    t0_us = odo.time_usec
                k = int(round((odo.time_usec - t0_us) * 1e-6 * cfg.rate_hz))
                if k >= self.n and self._flyer is None:
                    return
                if self._flyer is not None and self._fly_on_over(odo, state):
                    return
                c1 = cpu()
                ref = reference_row(self.table, min(k, self.n - 1))
                if state_ref is None:
                    self.controller.reset(self.t_grid[k], state, ref)
                    state_ref = True
                t_k = (odo.time_usec - t0_us) * 1e-6
                if (
                    self._flyer is None
                    and self.fly_on is None  # not refused before
                    and cfg.rotor_loss == "fly-on"
                    and self.loss.first
                ):
                    self._take_over(t_k, state)
                if self._flyer is not None:
                    ref = self._plan.reference(t_k)
                    u = self._flyer.update(t_k, state, ref)
                else:
                    u = self.controller.update(self.t_grid[k], state, ref)
                if not np.all(np.isfinite(u)):
                    raise OffboardError(
                        f"controller produced a non-finite command at t = {self.t_grid[k]:.3f} s; "
                        "stopped commanding",
                        1,
                    )
                if self.attitude_path is not None:
                    flying = self._flyer if self._flyer is not None else self.controller
                    sp = self.attitude_path.setpoint(flying, u, ref)
                    c2 = cpu()
                    last_answer = codec.encode_attitude_target(
                        sp.q_ned_frd, sp.thrust_body, odo.time_usec // 1000, sp.yaw_rate_ned
                    )
                else:
                    c2 = cpu()
                    last_answer = codec.encode_actuators(
                        u, self.vehicle.max_speed_hz, odo.time_usec, armed=True
                    )
                if self.loss is not None:
                    self.loss.sent(odo.time_usec * 1e-6, u)
                self.ep.send(last_answer)
                if self._vision_late:  # on a UART a pose ahead would delay the setpoint 2.6 ms
                    for pose, stamp in self._vision_late:
                        self._forward(pose, stamp)
                    self._vision_late.clear()
                c3 = cpu()
                s = state
                if k >= self.n:  # flying on past the task's end: commanded, not logged
                    self.cycles += 1
                    c0 = cpu()
                    continue
                self.log["p"][k], self.log["v"][k], self.log["q"][k], self.log["w"][k] = (
                    s.p_W,
                    s.v_W,
                    s.q_WB,
                    s.w_B,
                )
                self.log["u"][k] = u
                # for a replay of this .tlog: the reference and the unclipped command of cycle k
                if self.ep.logging:
                    self.ep.log_only(codec.rotor_record(odo.time_usec, u))
                    self.ep.log_only(codec.reference_record(self.t_grid[k], ref.p_W))
                if self.observer is not None:
                    self.observer(self.t_grid[k], s, u)
                self.filled[k] = True
                self.cycles += 1
                c4 = cpu()
                budget.record(woke, c0, c1, c2, c3, c4)
                c0 = c4

    def _build_cascades(self) -> dict[int, Any]:
        """The fly-on cascade for the loss of each rotor (or why the others cannot hover)."""
        from flightstack.control.rotor_loss import RotorLossController

        out: dict[int, Any] = {}
        for rotor in range(self.vehicle.n_rotors):
            try:
                out[rotor] = RotorLossController(self.vehicle, (rotor,), 1.0 / self.cfg.rate_hz)
            except ValueError as exc:
                out[rotor] = exc
        return out

    def _take_over(self, t_s: float, state: Any) -> None:
        """Fly on without the rotor found lost: the cascade and its landing (or, when the
        others cannot hover, say so and fly on as before)."""
        from flightstack.control.rotor_loss import LandingPlan

        d = self.loss.first
        flyer = self._cascades.get(d.rotor)
        if flyer is None:
            flyer = self._build_cascades()[d.rotor]
        if isinstance(flyer, ValueError):
            self.fly_on = {"refused": str(flyer)}
            self.announce(json.dumps({"event": "no flying on", "reason": str(flyer)}))
            return
        self._flyer = flyer
        self._plan = LandingPlan(t_s, state.p_W, state.v_W)
        self._flyer.reset(t_s, state, self._plan.reference(t_s))
        self.fly_on = {"from_s": round(t_s, 4), "rotor": d.rotor + 1,
                       "tilt_deg": round(self._flyer.tilt_deg, 2), "hold_error_max_m": 0.0}  # fmt: skip
        self.announce(json.dumps({"event": "flying on", "rotor": d.rotor + 1,
                                  "t_s": round(t_s, 4), "tilt_deg": self.fly_on["tilt_deg"]}))  # fmt: skip

    def _fly_on_over(self, odo: Any, state: Any) -> bool:
        """While flying on: the hold's worst error, and the end (on the ground after the
        descent, or FLY_ON_MAX_S after the loss: then an error)."""
        assert self._plan is not None and self.fly_on is not None and self._flight_t0_us is not None
        t = (odo.time_usec - self._flight_t0_us) * 1e-6
        if t < self._plan.descent_at_s:
            err = float(np.linalg.norm(state.p_W - self._plan.reference(t).p_W))
            self.fly_on["hold_error_max_m"] = round(max(self.fly_on["hold_error_max_m"], err), 4)
        if t > self._plan.descent_at_s and state.p_W[2] < 0.05 and abs(state.v_W[2]) < 0.05:
            self.fly_on["landed_s"] = round(t, 3)
            return True
        if t - self._plan.t0_s > FLY_ON_MAX_S:
            raise OffboardError(
                f"flew on for {FLY_ON_MAX_S:g} s without landing; stopped commanding", 1
            )
        return False

    def _say_loss(self, now_us: int) -> None:
        """Announce the first rotor judged lost (once); the flight goes on."""
        d = None if self.loss is None else self.loss.first
        if d is None or self._loss_said:
            return
        self._loss_said = True
        t0 = self._flight_t0_us or now_us
        self.announce(json.dumps({
            "event": "rotor lost", "rotor": d.rotor + 1, "source": d.source,
            "t_s": round(d.t_s - t0 * 1e-6, 4), "share": round(d.share, 3),
        }))  # fmt: skip

    def rotor_loss_summary(self) -> dict[str, Any] | None:
        """Both detectors' findings (times from the flight's start, vehicle clock)."""
        if self.loss is None:
            return None
        t0 = (self._flight_t0_us or 0) * 1e-6

        def said(d: Any) -> Any:
            return None if d is None else {"rotor": d.rotor + 1, "t_s": round(d.t_s - t0, 4),
                                           "share": round(d.share, 3)}  # fmt: skip

        res = self.loss.residual
        return {
            "residual": said(res.detection) if res is not None else "n/a (attitude path)",
            "esc": said(self.loss.esc.detection),
            "fly_on": self.fly_on,
        }

    def _flight_state(self, msg: Any, odo: codec.Odometry) -> Any:
        """The state this cycle flies on: PX4's estimate (while its uncertainty allows) or the
        newest motion-capture sample (while it is recent, in vehicle time)."""
        eph = self._px4_eph(msg)
        self.px4_eph_m = eph
        m = self.mocap_last
        t0 = self._flight_t0_us if self._flight_t0_us is not None else odo.time_usec
        since = odo.time_usec - (m.time_usec if m is not None else t0)
        if self.mocap_ep is not None and since > MOCAP_TIMEOUT_US:
            if self.cfg.state == "mocap":
                raise OffboardError(
                    f"motion capture lost: no pose for more than {MOCAP_TIMEOUT_US / 1e6:g} s of "
                    "vehicle time (--state mocap flies on it); stopped commanding, PX4's "
                    "offboard-loss failsafe takes over",
                    EXIT_STALE,
                )
            if not self._mocap_lost_said:
                self._mocap_lost_said = True
                self.announce(json.dumps({"event": "mocap lost", "t_us": odo.time_usec}))
        if self.cfg.state == "mocap" and m is not None:
            return m.state  # (until the flight's first pose has come, its latency: PX4's)
        if eph is not None and eph > MAX_EPH_M:
            raise OffboardError(
                f"PX4 lost its local position (eph {eph:.1f} m > {MAX_EPH_M:g} m: no external "
                "vision fused for too long); stopped commanding, PX4's failsafe takes over",
                EXIT_POSITION,
            )
        return odo.state

    def _too_old(self, odo: codec.Odometry) -> bool:
        """Judge a sample's age (a real-time vehicle's, once TIMESYNC knows its clock); warn at
        the first one older than the limit."""
        age_s = self.clock.age_s(odo.time_usec, time.monotonic_ns())
        if age_s is None:
            return False
        age_ms = age_s * 1e3
        self.ages_ms.append(age_ms)
        if age_ms > self._oldest[0]:
            self._oldest = (age_ms, odo.time_usec)
        limit = self.cfg.age_limit_ms
        if limit <= 0 or age_ms <= limit:
            return False
        if not self.old_odometry:
            self.announce(
                json.dumps({"event": "old odometry", "age_ms": round(age_ms, 1), "limit_ms": limit})
            )
        self.old_odometry += 1
        self._last_old_ms = age_ms
        return True

    def odometry_age(self) -> dict[str, Any]:
        """The distribution of the judged samples' ages [ms] and the limit."""
        a = np.array(self.ages_ms)
        rtt = self.clock.round_trip_ns
        return {
            "judged": int(a.size),
            "median_ms": float(np.median(a)) if a.size else None,
            "p99_ms": float(np.percentile(a, 99)) if a.size else None,
            "max_ms": float(a.max()) if a.size else None,
            # the oldest sample's stamp, in the vehicle's clock [s]: where to look in its log
            "max_at_vehicle_s": round(self._oldest[1] * 1e-6, 3) if a.size else None,
            "too_old": self.old_odometry,
            "limit_ms": self.cfg.age_limit_ms,
            "vehicle_clock_real_time": self.clock.real_time,
            "timesync_round_trip_ms": None if rtt is None else rtt / 1e6,
        }

    def _check_heartbeat(self, msg: Any) -> None:
        """Stop commanding when the vehicle left OFFBOARD or disarmed on its own."""
        if msg.get_srcComponent() != codec.VEHICLE_COMPONENT:
            return
        main, sub = split_custom_mode(msg.custom_mode)
        if (
            msg.autopilot != mavlink2.MAV_AUTOPILOT_PX4
            or not msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            or mode_name(main, sub) == "UNKNOWN"
        ):
            self.rejected_heartbeats += 1  # no PX4 autopilot sends this: corrupt or hostile
            return
        armed = codec.heartbeat_armed(msg)
        if armed and FlightMode.from_px4(main, sub) is FlightMode.OFFBOARD:
            return
        now = mode_name(main, sub) + ("" if armed else ", disarmed")
        raise OffboardError(
            f"the vehicle left OFFBOARD (now {now}): its failsafe, a ground station or a pilot "
            "took over; stopped commanding",
            EXIT_MODE_LOST,
        )

    # --- results ----------------------------------------------------------------------------

    def result(self, wall_s: float) -> RunResult:
        m = self.filled
        u_max = np.array([r.max_u_hz2 for r in self.vehicle.rotors])
        lg = self.log
        kpi = None
        if m.sum() >= 2:
            kpi = compute_kpis(
                self.t_grid[m],
                lg["p"][m],
                lg["q"][m],
                self.table["p"][m],
                self.table["q"][m],
                lg["u"][m],
                u_max,
            )
        return RunResult(
            self.run_cfg,
            self.t_grid[m],
            lg["p"][m],
            lg["v"][m],
            lg["q"][m],
            lg["w"][m],
            self.table["p"][m],
            self.table["q"][m],
            lg["u"][m],
            u_max,
            kpi,
            None,
            wall_s,
        )

    def link_utilisation(self) -> dict[str, float]:
        """Bytes per second of vehicle time each way, and their share of a 921 600-baud UART
        (8N1: 92 160 bytes/s), the Raspberry Pi to Pixhawk 4 TELEM2 link."""
        seconds = max(self.cycles, 1) / self.cfg.rate_hz
        st = self.ep.stats
        sent, received = st.bytes_sent / seconds, st.bytes_received / seconds
        uart = UART_921600_BYTES_S
        return {
            "sent_B_s": round(sent, 1),
            "received_B_s": round(received, 1),
            "sent_pct_921600": round(100 * sent / uart, 2),
            "received_pct_921600": round(100 * received / uart, 2),
        }

    def write_logs(self, result: RunResult) -> None:
        if self.log_dir is None:
            return
        self.log_dir.mkdir(parents=True, exist_ok=True)
        result.write_csv(self.log_dir / "offboard.csv")
        summary = {
            "link_utilisation": self.link_utilisation(),
            "cycles": self.cycles,
            "rejected_odometry": self.rejected_odometry,
            "rejected_heartbeats": self.rejected_heartbeats,
            "link": self.ep.stats.as_dict(),
            "gc": self.gc_stats,
            "odometry_age": self.odometry_age(),
            "cycle_budget": self.budget.summary(),
            "odometry_rate": self.odometry_rate,
            "state": self.cfg.state,
            "mocap": self.mocap_stats if self.mocap_ep is not None else None,
            "rotor_loss": self.rotor_loss_summary(),
            "kpi": None if result.kpi is None else result.kpi.as_dict(),
        }
        (self.log_dir / "summary.json").write_text(json.dumps(summary, indent=2))


def eprint(*a: object) -> None:
    print(*a, file=sys.stderr, flush=True)
