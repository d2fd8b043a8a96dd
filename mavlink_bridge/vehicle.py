"""The simulated vehicle: a process that owns the physics and speaks MAVLink like PX4.

Towards any MAVLink client it behaves as a PX4 multicopter does (SPEC §11, §11.1): HEARTBEAT
at 1 Hz with a valid PX4 custom mode, the telemetry streams of :mod:`.px4.telemetry` at PX4's
default rates (each changeable with MAV_CMD_SET_MESSAGE_INTERVAL, each obtainable with
MAV_CMD_REQUEST_MESSAGE), the parameter protocol over the PX4 airframe of its URDF
(:mod:`.px4.params`), "no mission" for the mission protocol, PING and TIMESYNC answered
(TIMESYNC from the clock ODOMETRY is stamped with, in real time only).
Commands are obeyed from any system when addressed to system 1 (or 0) component 1 (or 0),
answered to their sender, unknown ones with MAV_RESULT_UNSUPPORTED; an allow-list and MAVLink 2
signing restrict who may command.  Arming, modes (OFFBOARD, AUTO.TAKEOFF, AUTO.LOITER,
AUTO.LAND) and the offboard-loss failsafe follow :mod:`.px4.commander`; the auto modes fly
PX4's chain: v1.14's position controller (:mod:`.px4.mc_pos_control`), then the same attitude
loop, rate loop and allocator as OFFBOARD's attitude path (:mod:`.px4.inner_loop`).

In OFFBOARD it applies HIL_ACTUATOR_CONTROLS from the offboard computer (its own system id)
while armed.  In ``lockstep`` mode, once OFFBOARD is active, vehicle time advances by one
control period per received command (deterministic, faster than real time); otherwise it
runs on the wall clock.  Events go to stdout as JSON lines so that supervisors and tests can
follow.  It may serve several links at once (``links``), like PX4's MAVLink instances.
"""

from __future__ import annotations

import gc
import json
import math
import resource
import signal
import sys
import time
import zlib
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.failures import RotorFailure, parse_rotor_failure
from dynamics.frames import (
    enu_to_ned,
    frd_to_flu,
    ned_to_enu,
    q_enu_flu_to_ned_frd,
    q_ned_frd_to_enu_flu,
    quat_from_euler_zyx,
)
from dynamics.motors import MotorConfig
from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle
from dynamics.wind import WindConfig
from mavlink_bridge import codec
from mavlink_bridge.clock import GcWatch
from mavlink_bridge.link import LinkError, MavEndpoint, load_signing_key, parse_link, wait_any
from mavlink_bridge.mocap import MOCAP_COMPONENT, MOCAP_SYSTEM, MocapConfig, MotionCapture
from mavlink_bridge.px4 import esc
from mavlink_bridge.px4 import events as px4_events
from mavlink_bridge.px4 import mavlink_receiver as rx
from mavlink_bridge.px4 import streams as px4_streams
from mavlink_bridge.px4 import telemetry as tm
from mavlink_bridge.px4.airframe import airframe_values, mav_type
from mavlink_bridge.px4.commander import COMMANDER_COMMANDS, Commander
from mavlink_bridge.px4.control_chain import ControlChain, OffboardSetpoint
from mavlink_bridge.px4.estimator import (
    Estimate,
    Estimator,
    EstimatorParams,
    Imu,
    ImuNoise,
    ekf2_update_hz,
)
from mavlink_bridge.px4.inner_loop import hover_thrust, tuned_gains
from mavlink_bridge.px4.mc_pos_control import Setpoint, yaw_of
from mavlink_bridge.px4.modes import FlightMode
from mavlink_bridge.px4.param_files import apply_param_file, read_param_file
from mavlink_bridge.px4.params import (
    OBL_ACTIONS,
    PX4_PARAMS_RATE_HZ,
    PX4_V1_14_DEFAULTS,
    load_px4_defaults,
    vehicle_params,
)

m2 = mavlink2
PARAMS_PER_TICK = 8  # PARAM_VALUE answers to a list request, paced per loop turn
FAILURE_CHECK_S = 0.01  # PX4's motor-failure detector's period (commander's monitoring loop)
PX4_DEFAULTS = "px4-defaults"  # --params: PX4 v1.14's stock values instead of a file
MOCAP_INTERNAL = "internal"  # --mocap: the motion capture fed to the estimator directly
LOSS_ACTIONS = {v: k for k, v in OBL_ACTIONS.items()}


# Every message the vehicle reads, and what it does with it: `handle` ignores any other, and
# the guide's MAVLink reference is built from this table.
RECEIVED_MESSAGES: dict[str, str] = {
    "HIL_ACTUATOR_CONTROLS": "per-rotor command of the offboard computer (system 1 only): "
    "``controls[i] = w_i / w_max``; in lockstep it answers the last ODOMETRY and advances time",
    "HEARTBEAT": "a ground station's (MAV_TYPE_GCS) keeps NAV_DLL_ACT's link-loss check satisfied",
    "SET_ATTITUDE_TARGET": "OFFBOARD on PX4's attitude interface: quaternion and 3-D "
    "``thrust_body`` (type_mask bit 32), a scalar thrust, or body rates",
    "SET_POSITION_TARGET_LOCAL_NED": "OFFBOARD position and/or velocity setpoints, flown by the "
    "emulated mc_pos_control",
    "ODOMETRY": "external vision from the companion (frame MAV_FRAME_LOCAL_FRD), fused by the "
    "estimator as EKF2_EV_CTRL says",
    "VISION_POSITION_ESTIMATE": "external vision, the older message; fused as ODOMETRY is",
    "COMMAND_LONG": "commands: the table below",
    "COMMAND_INT": "commands: the table below",
    "PARAM_REQUEST_LIST": "every parameter as PARAM_VALUE, index and count, int32 bytewise",
    "PARAM_REQUEST_READ": "one parameter by name or index",
    "PARAM_SET": "a writable parameter changed and echoed; a read-only one echoed unchanged",
    "MISSION_REQUEST_LIST": "MISSION_COUNT 0 (no missions)",
    "MISSION_COUNT": "MISSION_ACK, unsupported (no missions)",
    "MISSION_CLEAR_ALL": "MISSION_ACK accepted",
    "PING": "answered with the sender's sequence",
    "FILE_TRANSFER_PROTOCOL": "NAK: no FTP (QGroundControl falls back to the parameter protocol)",
    "REQUEST_EVENT": "PX4's events again by sequence number (EVENT, or RESPONSE_EVENT_ERROR for "
    "one no longer among the last 20)",
    "TIMESYNC": "a request answered from the clock ODOMETRY is stamped with (not in lockstep); "
    "an answer to PX4's own requests (10 Hz on Onboard) counted with its round trip",
}


@dataclass(frozen=True)
class VehicleConfig:
    """Options of the simulated vehicle (units in names)."""

    link: str = "udpout:127.0.0.1:14550"
    extra_links: tuple[str, ...] = ()  # more MAVLink instances (a ground station's, say)
    # take the port of ``link`` from the first line of stdin, read once the model is loaded
    # and the kernels are warm: an orchestrator starts the vehicle beside a stack that is
    # still starting and hands it the stack's port when the stack reports it
    link_port_from_stdin: bool = False
    urdf: str | None = None
    rate_hz: float = 100.0
    physics_hz: float = 1000.0
    lockstep: bool = False
    start_m: tuple[float, float, float] = (2.0, 0.0, 0.0)
    start_yaw_deg: float = 0.0
    latency_ms: float = 0.0  # odometry latency: wall clock in real time, vehicle time in lockstep
    loss: float = 0.0
    noise: bool = False
    seed: int = 0
    # COM_OF_LOSS_T [s] and COM_OBL_RC_ACT ("land" 4, "hold" 5); None: the parameter file's
    # value, else 0.5 s and land.  Given here, they win over the file.
    command_timeout_s: float | None = None
    loss_action: str | None = None
    # ODOMETRY's velocity: "local_ned", as v1.14's stream sends EKF2's vehicle_odometry
    # (velocity_frame NED: child_frame_id MAV_FRAME_LOCAL_NED, ODOMETRY.hpp), or "body_frd"
    velocity_frame: str = "local_ned"
    max_sim_s: float | None = None
    stats_interval_s: float = 0.0  # > 0: a "stats" event this often (wall clock)
    aero: bool = True  # the motor model's rotor aerodynamics (physics mode)
    # the plant: "compiled" (dynamics.kernels, the default here: the physics runs in real time
    # beside the links) or "pinocchio" (the reference; both agree to round-off)
    engine: str = "compiled"
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    exit_when_landed: bool = False
    tlog: str | None = None
    home: tuple[float, float, float] = tm.DEFAULT_HOME
    allow_systems: tuple[int, ...] | None = None  # None: any system may command
    signing_key: str | None = None  # a key file (see mavlink_bridge.link.load_signing_key)
    telemetry: str = "px4"  # "px4": PX4's default streams; "minimal": ODOMETRY and HEARTBEAT
    params_file: str | None = None  # a px4-params file (qgc or airframe format)
    baud: int | None = None  # the main link behaves like a UART of this baud rate (8N1)
    # what ODOMETRY and PX4's own position controller fly on: "estimate" (the estimator
    # stand-in of .px4.estimator on the simulated IMU and the forwarded external vision, as
    # on the real vehicle) or "truth" (the simulator's state, as the thesis' Gazebo flights
    # fed their controllers; a simulation option, never the default)
    odometry: str = "estimate"
    # a simulated GPS (an outdoor session, as PX4 SITL has one by default): EKF2 then has a
    # global position where EKF2_GPS_CTRL fuses it (PX4's 7 unless a parameter file says
    # otherwise), and Hold, which needs one, can run; off: the lab, motion capture only
    gps: bool = False
    # the simulated motion-capture system's channel to the companion (None: no system;
    # "internal": straight into the estimator, as a companion forwarding it would, for a
    # session with no companion, a ground station flying the vehicle)
    mocap: str | None = None
    mocap_rate_hz: float = 100.0
    mocap_latency_ms: float = 10.0
    mocap_stop_s: float | None = None  # the motion-capture system goes blind at this time
    # the ESCs report (DShot telemetry): ESC_INFO and ESC_STATUS stream (.px4.esc)
    esc_telemetry: bool = True
    # rotors that fail at a vehicle time, each "N@T[:KIND]" (dynamics.failures; the same as
    # MAV_CMD_INJECT_FAILURE but planned, so that a lockstep run repeats)
    rotor_failures: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (1.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"rate_hz must be in [1, 1000], got {self.rate_hz}")
        ratio = self.physics_hz / self.rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a multiple of rate_hz ({self.rate_hz})"
            )
        if not (0.0 <= self.loss < 1.0):
            raise ValueError(f"loss must be a probability in [0, 1), got {self.loss}")
        if not (0 <= self.latency_ms <= 1000):
            raise ValueError(f"latency_ms must be in [0, 1000], got {self.latency_ms}")
        if self.command_timeout_s is not None and not (0.05 <= self.command_timeout_s <= 60.0):
            raise ValueError(
                f"command_timeout_s (COM_OF_LOSS_T) must be in [0.05, 60], got {self.command_timeout_s}"
            )
        if self.loss_action is not None and self.loss_action not in LOSS_ACTIONS:
            raise ValueError(f"loss_action must be land or hold, got {self.loss_action!r}")
        if self.lockstep:
            periods = self.latency_ms * 1e-3 * self.rate_hz
            if abs(periods - round(periods)) > 1e-6:
                raise ValueError(
                    f"latency_ms ({self.latency_ms}) must be a whole number of control periods "
                    f"({1e3 / self.rate_hz:g} ms) in lockstep, where it is vehicle time"
                )
        wind = WindConfig(self.wind_m_s, self.turbulence)
        if wind.active and not self.aero:
            raise ValueError("wind and turbulence act through the rotor aerodynamics: aero on")
        if self.stats_interval_s < 0:
            raise ValueError(f"stats_interval_s must be >= 0, got {self.stats_interval_s}")
        if self.odometry not in ("estimate", "truth"):
            raise ValueError(f"odometry must be estimate or truth, got {self.odometry!r}")
        if self.noise and self.odometry == "estimate":
            raise ValueError(
                "noise adds the thesis' Table 4.12 noise to ground truth (odometry truth); the "
                "estimate has the noise of its IMU and of the motion capture"
            )
        MocapConfig(self.mocap_rate_hz, self.mocap_latency_ms)
        if self.telemetry not in ("px4", "minimal"):
            raise ValueError(f"telemetry must be px4 or minimal, got {self.telemetry!r}")
        if self.baud is not None and not (1200 <= self.baud <= 20_000_000):
            raise ValueError(f"baud must be in [1200, 20000000], got {self.baud}")
        if self.allow_systems is not None:
            bad = [s for s in self.allow_systems if not (1 <= s <= 255)]
            if bad or not self.allow_systems:
                raise ValueError(
                    f"allow_systems must be system ids 1-255, got {self.allow_systems}"
                )


class _Link:
    """One MAVLink instance of the vehicle: its endpoint, streams and pending answers."""

    def __init__(self, ep: MavEndpoint, streams: px4_streams.StreamSet) -> None:
        self.ep = ep
        self.streams = streams
        self.param_queue: deque[str] = deque()
        self.enabled = True  # False: PX4 runs no MAVLink instance there (MAV_x_CONFIG, baud)


GCS_TIMEOUT_S = 5.0  # a ground station counts as connected this long after its HEARTBEAT
ARMING_REPORT_S = 2.0  # failing arming checks are reported again this often (STATUSTEXT)
# lockstep: how long the vehicle polls for the stack's answer before it blocks (link.wait_any)
LOCKSTEP_SPIN_S = 0.002
TIMESYNC_MAX_RTT_MS = 10.0  # Timesync.cpp: answers with a longer round trip are not used
# lockstep: with no answer for this long (wall clock), the last sample is sent again; half the
# stack's default odometry timeout (0.2 s), so that one lost sample does not stop the stack
LOCKSTEP_RESEND_S = 0.1
# real time: a late wake-up up to this long is caught up (the physics advances every period that
# passed, so the vehicle's clock, like PX4's, keeps the wall clock's pace); a longer stall (the
# process suspended) skips the time, and the clock steps back, which the stack's TIMESYNC sees
MAX_CATCH_UP_S = 0.5


class SimulatedVehicle:
    """State machine and physics of the vehicle process (I/O through its links)."""

    def __init__(self, config: VehicleConfig, vehicle: VehicleModel | None = None) -> None:
        if config.engine == "compiled":
            from dynamics.kernels import warm_up_said
            from mavlink_bridge.px4.kernels import warm_up

            # before any link opens: a flight never waits for the compiler (a compile is said)
            warm_up_said(warm_up, lambda event: print(json.dumps(event), flush=True))
        self.cfg = config
        self.vehicle = vehicle or load_vehicle(config.urdf or default_urdf_path())
        try:
            failures = tuple(
                parse_rotor_failure(t, self.vehicle.n_rotors) for t in config.rotor_failures
            )
        except ValueError as exc:
            raise ValueError(f"--rotor-failure: {exc}") from None
        sim_cfg = SimulatorConfig(
            rotor_failures=failures,
            dt_s=1.0 / config.physics_hz,
            motors=MotorConfig(lag=True, saturate=True),
            ground=True,
            aero=config.aero,
            wind=WindConfig(config.wind_m_s, config.turbulence),
            engine=config.engine,
        )
        self.sim = Simulator(self.vehicle, sim_cfg, rng=np.random.default_rng([config.seed, 2]))
        self.sub = int(round(config.physics_hz / config.rate_hz))
        start = State.at_rest(
            np.array(config.start_m, dtype=float),
            quat_from_euler_zyx(np.array([0.0, 0.0, math.radians(config.start_yaw_deg)])),
        )
        self.sim.reset(start)
        self.rng = np.random.default_rng(config.seed)
        self.noise = (
            MeasurementNoise(NoiseConfig(), np.random.default_rng(config.seed + 1))
            if config.noise
            else None
        )
        self.mav_type = mav_type(self.vehicle.n_rotors)
        self.airframe = airframe_values(self.vehicle)
        self.params = vehicle_params(
            self.airframe,
            inner=tuned_gains(self.airframe, self.vehicle.inertia_kg_m2),
            hover_thrust=hover_thrust(self.airframe, self.vehicle.mass_kg),
            # the values `px4-params` writes by default (a faster vehicle: its own rate)
            rate_hz=max(config.rate_hz, PX4_PARAMS_RATE_HZ),
            physics_hz=config.physics_hz,
            signing=config.signing_key is not None,
            mocap_latency_ms=config.mocap_latency_ms,
        )
        if config.gps:  # outdoors: EKF2 fuses the GPS, PX4's default (7), unless the file says
            self.params.set("EKF2_GPS_CTRL", PX4_V1_14_DEFAULTS["EKF2_GPS_CTRL"])
        if config.params_file == PX4_DEFAULTS:
            load_px4_defaults(self.params)
        elif config.params_file:
            apply_param_file(self.params, read_param_file(config.params_file), config.params_file)
        if config.command_timeout_s is not None:
            self.params.set("COM_OF_LOSS_T", config.command_timeout_s)
        if config.loss_action is not None:
            self.params.set("COM_OBL_RC_ACT", LOSS_ACTIONS[config.loss_action])
        self.params.on_change = self._param_changed
        # PX4's modules after the estimator (position controller, inner loop, allocator,
        # outputs) and the offboard setpoint topic they read
        self.chain = ControlChain(
            self.params, self.airframe, self.vehicle.max_speed_hz, config.physics_hz, config.rate_hz
        )
        self.osp = OffboardSetpoint(self.vehicle.n_rotors)
        self.answering = False  # setpoints answer our samples one by one (the stack does)
        self._offboard_from_usec = 0
        self._setpoint_wall: deque[float] = deque(maxlen=2)  # the last two setpoint arrivals
        self._gcs_seen = -math.inf  # wall time of a ground station's last HEARTBEAT
        self._reported_fails: list[str] = []  # the failing arming checks last reported
        self._report_again = 0.0
        self.commander = Commander(
            self.params, home_z_m=float(start.p_W[2]), home_alt_amsl_m=config.home[2]
        )
        # the estimator stand-in on the simulated IMU (one sample per control period, as the
        # vehicle ticks), and the motion-capture system beside the vehicle
        self.estimator: Estimator | None = None
        self.estimate: Estimate | None = None
        self._nav_of: Estimate | None = None  # the estimate self._nav was converted from
        self._nav: State | None = None
        self.imu = Imu(ImuNoise(), np.random.default_rng([config.seed, 3]))
        if config.odometry == "estimate":
            self.estimator = Estimator(
                EstimatorParams.from_table(self.params), int(round(1e6 / config.rate_hz))
            )
            self.commander.local_position_valid = False
        self._imu_prev = (q_enu_flu_to_ned_frd(start.q_WB), enu_to_ned(start.v_W))
        self._truth_imu = Imu(None, np.random.default_rng(0))  # HIGHRES_IMU's, on the truth
        self._last_imu: Any = None  # the last period's IMU sample (HIGHRES_IMU)
        self.mocap = (
            MotionCapture(
                MocapConfig(config.mocap_rate_hz, config.mocap_latency_ms),
                np.random.default_rng([config.seed, 4]),
            )
            if config.mocap
            else None
        )
        self.mocap_ep: MavEndpoint | None = None
        self._wire_mav: Any = None
        self._forwarded_us: int | None = None  # --mocap internal: the last pose forwarded
        self.geo = tm.Geodetic(config.home, start.p_W)
        self.uid = zlib.crc32(self.vehicle.source.encode()) if self.vehicle.source else 1
        self.encoder = tm.Encoder(self.vehicle, self.geo, uid=self.uid)
        self.battery = tm.Battery()
        self.injector = esc.FailureInjector(self.vehicle.n_rotors)
        self._esc_counter = 0
        self._next_failure_check_s = 0.0
        self._c_tau = np.array([r.torque_coeff_nm_per_hz2 for r in self.vehicle.rotors])
        self.u_applied = np.zeros(self.vehicle.n_rotors)
        # called after every control period with (t_s, state, u applied): a live view's hook
        self.observer: Callable[[float, State, np.ndarray], None] | None = None
        self.last_command_wall: float | None = None
        self.got_command = False
        self.load = 0.0
        self.stats: dict[str, Any] = {
            "missed_cycles": 0,  # the stack had at least half a period and did not answer
            "longest_miss_run": 0,
            "short_cycles": 0,  # the vehicle itself was late: the stack had < half a period
            "late_ticks": 0,  # ticks that started more than half a period after their time
            "overrun_periods": 0,  # control periods the vehicle advanced in a catch-up tick
            "rotor_failures": [],  # injected (MAV_CMD_INJECT_FAILURE): when, what
            "motors_removed": [],  # from the allocation (CA_FAILURE_MODE 1): when, which
            "clock_resyncs": 0,  # stalls longer than the catch-up limit: vehicle time skipped
            "slowed_ticks": 0,  # lockstep, before OFFBOARD: late ticks that slowed vehicle time
            "clock_skipped_s": 0.0,
            "rejected_commands": 0,  # HIL_ACTUATOR_CONTROLS refused (non-finite, range, time)
            "rejected_command_long": 0,  # commands denied for their parameters or state
            "commands_not_for_us": 0,  # addressed to another system or component
            "commands_refused": 0,  # from a system outside allow_systems
            "unsupported_commands": 0,
            "param_sets": 0,
            "param_refused": 0,
            "handler_errors": 0,  # a message whose handling raised (a bug; reported on stderr)
            "odometry_sent": 0,
            "odometry_lost": 0,
            "lockstep_resends": 0,
            "vision_received": 0,  # external vision forwarded by the companion
            "vision_refused": 0,  # a frame PX4 does not take, or non-finite
            "mocap_sent": 0,
            "repeated_answers": 0,
            "commands": 0,
            "setpoints_before_offboard": 0,  # the stream a client sends before OFFBOARD
            "stale_setpoints": 0,  # answers to pre-OFFBOARD samples arriving after it began
            "missed_at_s": [],
        }
        # PX4's TIMESYNC requests and the companion's answers (Timesync::update's judgement)
        # rtt_ms_max over every answer; flight_rtt_ms_max over those of the flight (OFFBOARD
        # and armed: in lockstep the stack's answer comes before the next tick), not the
        # landing after it, which a lockstep vehicle flies on its own clock
        self.timesync = {
            "requests": 0, "answered": 0, "used": 0, "rtt_ms_max": 0.0,
            "flight_answered": 0, "flight_rtt_ms_max": 0.0,
        }  # fmt: skip
        self.stats["timesync"] = self.timesync
        self._miss_run = 0
        self._last_command_usec = 0
        self.events = px4_events.EventReporter()  # PX4's events interface (.px4.events)
        self._beats = 0
        self._topic_k = -1  # the estimator's last publication (EKF2 update periods)
        self._ekf2_hz_now = self._ekf2_hz()
        self._max_step_ticks = max(1, int(round(config.rate_hz)))
        self._ticked_usec = -1  # the sample whose answer made the last lockstep tick
        self._last_odometry_usec = 0
        self._outbox: deque[tuple[float, Any]] = deque()
        self._odometry_sent_at: float | None = None
        # (vehicle time [s], wall clock [s]) at the last tick: the clock ODOMETRY is stamped with
        # and TIMESYNC answers from, as PX4's boot clock is both (_clock_ns)
        self._clock_anchor = (0.0, time.monotonic())
        self._taken_at: dict[int, float] = {}  # time_usec of a sample -> wall time it was taken
        # lockstep latency: a line of samples in vehicle time, the oldest one sent
        self._lockstep_line: deque[tuple[int, Any, float]] = deque(
            maxlen=int(round(config.latency_ms * 1e-3 * config.rate_hz)) + 1
        )
        self.round_trip_s = array("d")  # 8 bytes a cycle: a 30-minute flight keeps ~1.4 MB
        self._stats_from = 0  # first round trip of the current stats interval
        self._stop = False
        key = load_signing_key(config.signing_key) if config.signing_key else None
        self.links: list[_Link] = []
        first, mocap_link = config.link, config.mocap
        if config.link_port_from_stdin:
            first, mocap_link = _ports_from_stdin(config.link, config.mocap)
        for i, link in enumerate((first, *config.extra_links)):
            tlog = config.tlog
            if tlog and i > 0:
                tlog = str(Path(tlog).with_suffix(f".{i}{Path(tlog).suffix or '.tlog'}"))
            ep = MavEndpoint(
                link,
                codec.VEHICLE_SYSTEM,
                codec.VEHICLE_COMPONENT,
                peer_systems=None,  # PX4 listens to every system; commands are checked below
                tlog=tlog,
                signing_key=key,
                signing_link_id=i,
                baud=config.baud if i == 0 else None,
            )
            self.links.append(_Link(ep, self._stream_set(i, ep)))
        self.ep = self.links[0].ep
        if self.mocap is not None and mocap_link and mocap_link != MOCAP_INTERNAL:
            self.mocap_ep = MavEndpoint(mocap_link, MOCAP_SYSTEM, MOCAP_COMPONENT, peer_systems=())
        self._reply_to: _Link = self.links[0]
        self.silent_because = self._companion_link_problem()
        self.links[0].enabled = self.silent_because is None

    # --- state seen from outside ----------------------------------------------------------

    @staticmethod
    def event(name: str, **data: Any) -> None:
        print(json.dumps({"event": name, **data}), flush=True)

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def offboard(self) -> bool:
        return self.commander.offboard

    @property
    def descending(self) -> bool:
        """True while an armed vehicle flies itself (land, hold, take-off, failsafe)."""
        return self.armed and not self.offboard

    def _param_changed(self, name: str, value: float) -> None:
        if name.startswith("EKF2_") and self.estimator is not None:
            self.estimator.set_params(EstimatorParams.from_table(self.params))
        if name in ("IMU_INTEG_RATE", "EKF2_PREDICT_US"):  # EKF2's rate, and ODOMETRY's ceiling
            self._ekf2_hz_now = self._ekf2_hz()
            for link in self.links:
                link.streams.topic_hz = min(self.cfg.rate_hz, self._ekf2_hz_now)
        refused = self.chain.param_changed(name)
        if refused is not None:
            self.event("param_refused", param=name, reason=refused)
            return
        self.event("param", param=name, value=value)

    def _snapshot(self) -> tm.Snapshot:
        c, osp, chain, ground = self.commander, self.osp, self.chain, self.sim.on_ground
        attitude_sp = position_sp = None
        if chain.drives_inner(c, osp, ground) and chain.inner.sp[0] == 0.0:
            attitude_sp = (chain.inner.sp[1:5].copy(), chain.inner.sp[9:12].copy())
        sp = chain.position_setpoint(c, osp, ground)
        if sp is not None:
            nan3 = np.full(3, np.nan)
            p = enu_to_ned(sp.p_W) if sp.hold_position else nan3
            v = enu_to_ned(sp.v_W) if sp.v_W is not None else nan3
            position_sp = (p, v, math.pi / 2 - sp.yaw_rad)  # ENU yaw -> NED
        w_max = self.vehicle.max_speed_hz
        outputs = np.sqrt(np.maximum(self.u_applied, 0.0)) / w_max
        est = self.estimate
        return tm.Snapshot(
            self.sim.t_s,
            self.sim.state,
            self.armed,
            c.landed_state(ground),
            self.battery,
            self.load,
            prearm_ok=self.armed or not c.arming_checks(),
            imu=self._last_imu,
            outputs=outputs,
            attitude_sp=attitude_sp,
            position_sp=position_sp,
            xy_valid=True if est is None else bool(est.xy_valid),
            z_valid=True if est is None else bool(est.z_valid),
            gps=self._global_position_valid(),
            time_unix_s=time.time(),
        )

    def _drain_commander_events(self) -> None:
        for name, data in self.commander.events:
            self.event(name, **data)
            if name == "disarmed":
                self.osp.stop()
                self.osp.u = np.zeros(self.vehicle.n_rotors)
                if self.cfg.exit_when_landed and data.get("reason") == "landed":
                    self._stop = True
            if name in ("mode", "disarmed") and data.get("mode") != FlightMode.OFFBOARD.px4_name:
                self.osp.stop()
        self.commander.events.clear()

    # --- message handling -----------------------------------------------------------------

    def _send(self, msg: Any) -> bool:
        return self._reply_to.ep.send(msg)

    def _allowed(self, msg: Any) -> bool:
        allow = self.cfg.allow_systems
        return allow is None or msg.get_srcSystem() in allow

    def handle(self, msg: Any, now: float, link: _Link | None = None) -> bool:
        """Process one message; True when it was an actuator command (a lockstep tick)."""
        self._reply_to = link or self.links[0]
        kind = msg.get_type()
        if kind not in RECEIVED_MESSAGES:
            return False
        if kind == "HIL_ACTUATOR_CONTROLS":
            return self._actuators(msg, now)
        if kind == "HEARTBEAT":
            if msg.type == m2.MAV_TYPE_GCS:
                self._gcs_seen = time.monotonic()
            return False
        if kind == "SET_ATTITUDE_TARGET":
            return self._attitude_target(msg, now)
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(msg)
            return False
        if kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
            self._vision(msg)
            return False
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg)
        elif kind == "PARAM_REQUEST_LIST":
            if rx.for_us(msg.target_system, msg.target_component):
                self._reply_to.param_queue.extend(self.params.names)
        elif kind == "PARAM_REQUEST_READ":
            self._answer(rx.param_read(self.params, msg))
        elif kind == "PARAM_SET":
            name = rx.param_name(msg.param_id)
            self._answer(rx.param_set(self.params, msg, self._allowed(msg)), param=name)
        elif kind in ("MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL"):
            self._answer(rx.mission(msg))
        elif kind == "PING":
            self._answer(rx.ping(msg))
        elif kind == "REQUEST_EVENT":  # mavlink_events.cpp handle_request_event
            for m in self.events.request(
                msg.first_sequence, msg.last_sequence, msg.get_srcSystem(), msg.get_srcComponent()
            ):
                self._send(m)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self._answer(rx.ftp(msg))
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            self._timesync_answer(msg)
        elif kind == "TIMESYNC":
            # in lockstep vehicle time is no clock to synchronise with: none is offered
            self._answer(rx.timesync(msg, None if self.cfg.lockstep else self._clock_ns(now)))
        return False

    def _answer(self, answer: rx.Answer, **about: Any) -> None:
        """Send what the receiver answers to the sender's link; count it."""
        for reply in answer.replies:
            self._send(reply)
        if answer.telemetry is not None:
            self._send_telemetry(self._reply_to, answer.telemetry)
        if answer.count is not None:
            self.stats[answer.count] += 1
        if answer.refused is not None:
            self.event("param_refused", reason=answer.refused, **about)

    def _actuators(self, msg: Any, now: float) -> bool:
        if msg.get_srcSystem() != codec.STACK_SYSTEM or not self._allowed(msg):
            self._reply_to.ep.stats.foreign += 1  # motor commands come from our offboard computer
            return False
        try:
            u = codec.decode_actuators(msg, self.vehicle.max_speed_hz)
        except codec.CodecError:
            self.stats["rejected_commands"] += 1
            return False
        # A command answers a sample we sent: never from the future, never older than the
        # command before it or than a second of vehicle time.
        oldest = max(self._last_command_usec, self._last_odometry_usec - 1_000_000)
        if self.offboard:
            oldest = max(oldest, self._offboard_from_usec)
        if not (oldest <= msg.time_usec <= self._last_odometry_usec):
            self.stats["rejected_commands"] += 1
            return False
        self._last_command_usec = msg.time_usec
        if self.offboard and self.armed:  # the flight's commands (not the stream before it)
            self.stats["commands"] += 1
        else:
            self.stats["setpoints_before_offboard"] += 1
        taken = self._taken_at.pop(msg.time_usec, None)
        if taken is not None:  # the round trip of the very sample this command answers
            self.round_trip_s.append(now - taken)
        self.last_command_wall = now
        self._setpoint_arrived(time.monotonic())
        self.got_command = True
        self.answering = True
        self.osp.kind = "motors"
        if self.armed and self.offboard and codec.actuators_armed(msg):
            self.osp.u = u
            self.osp.active = True
        return self.osp.active and self.offboard

    def _vision(self, msg: Any) -> None:
        """External vision (``mavlink_receiver.cpp``, ``handle_message_odometry`` and
        ``handle_message_vision_position_estimate`` of v1.14: ODOMETRY with a LOCAL_FRD or
        LOCAL_NED pose, from any system) for the estimator."""
        if msg.get_srcSystem() == codec.VEHICLE_SYSTEM and msg.get_srcComponent() == 1:
            return  # our own stream, looped back
        try:
            ev = codec.decode_vision(msg)
        except codec.CodecError:
            self.stats["vision_refused"] += 1
            return
        self.stats["vision_received"] += 1
        if self.estimator is not None:
            from mavlink_bridge.px4.estimator import VisionSample

            self.estimator.push_vision(VisionSample(ev.time_usec, ev.p_ned, ev.q_ned_frd, ev.p_var))

    def _wire(self, msg: Any) -> Any:
        """``msg`` packed and parsed again, as it would arrive over a link."""
        if self._wire_mav is None:
            self._wire_mav = m2.MAVLink(None, srcSystem=MOCAP_SYSTEM, srcComponent=MOCAP_COMPONENT)
        return self._wire_mav.parse_buffer(bytes(msg.pack(self._wire_mav)))[0]

    def nav_state(self) -> State:
        """The state PX4's own chain flies on: the estimate (or the truth, ``odometry truth``)."""
        est = self.estimate
        if est is None:
            return self.sim.state
        if self._nav is None or self._nav_of is not est:  # converted once per estimate
            self._nav_of = est
            self._nav = State(
                ned_to_enu(est.p_ned),
                ned_to_enu(est.v_ned),
                q_ned_frd_to_enu_flu(est.q),
                frd_to_flu(est.w_frd),
            )
        return self._nav

    def _restart_sensors(self) -> None:
        """Lockstep, at the start of OFFBOARD: the IMU's and the motion capture's noise start
        again from their seeds and the estimator from the pose it holds, aided, at rest.  Before
        OFFBOARD the vehicle runs on the wall clock for as long as the stack takes to start,
        and a different number of noisy samples would otherwise make each run differ; after
        this, a lockstep flight repeats to the last digit.  (On the ground, with vision, the
        estimator has converged long before: nothing else changes.)"""
        cfg = self.cfg
        self.imu.rng = np.random.default_rng([cfg.seed, 3])
        self._forwarded_us = None
        if self.mocap is not None:
            self.mocap.restart(self.sim.t_s, np.random.default_rng([cfg.seed, 4]))
        if self.estimator is not None and self.estimate is not None:
            s = self.sim.state
            self.estimate = self.estimator.restart(
                int(round(self.sim.t_s * 1e6)), enu_to_ned(s.p_W), q_enu_flu_to_ned_frd(s.q_WB)
            )
            # the samples already in the latency line were taken at rest: taken again
            line = self._lockstep_line
            for i, (t_us, _, taken) in enumerate(line):
                line[i] = (t_us, self._odometry_message(t_us), taken)

    def _imu_tick(self) -> Any:
        """The IMU's sample of the period just flown (noisy for the estimator; without an
        estimator, noise-free, for HIGHRES_IMU alone)."""
        s = self.sim.state
        q1, v1 = q_enu_flu_to_ned_frd(s.q_WB), enu_to_ned(s.v_W)
        q0, v0 = self._imu_prev
        self._imu_prev = (q1, v1)
        t_us = int(round(self.sim.t_s * 1e6))
        imu = self.imu if self.estimator is not None else self._truth_imu
        self._last_imu = imu.sample(t_us, 1.0 / self.cfg.rate_hz, q0, q1, v0, v1)
        return self._last_imu

    def _estimate_tick(self) -> None:
        """The IMU's sample of the period just flown, into the estimator."""
        assert self.estimator is not None
        self.estimate = self.estimator.predict(self._imu_tick())
        self.commander.local_position_valid = self.estimate.xy_valid and self.estimate.z_valid
        self.commander.offboard_needs_position = self.osp.kind == "position"

    def _setpoint_allowed(self, msg: Any) -> bool:
        if not rx.for_us(msg.target_system, msg.target_component):
            self.stats["commands_not_for_us"] += 1
            return False
        if not self._allowed(msg):
            self._reply_to.ep.stats.foreign += 1
            return False
        return True

    def _attitude_target(self, msg: Any, now: float) -> bool:
        """SET_ATTITUDE_TARGET as PX4 takes it; a lockstep tick when it answers the last
        sample sent (its time_boot_ms is that sample's time)."""
        if not self._setpoint_allowed(msg):
            return False
        try:
            target = codec.decode_attitude_target(msg)
        except codec.CodecError:
            self.stats["rejected_commands"] += 1
            return False
        t_us = int(target.time_boot_ms) * 1000
        if self.offboard and t_us < self._offboard_from_usec and t_us in self._taken_at:
            self.stats["stale_setpoints"] += 1  # the stream's answer to a pre-OFFBOARD sample
            return False
        if target.q_ned_frd is not None:
            self.chain.inner.set_attitude(
                target.q_ned_frd, target.thrust_frd, target.yaw_rate_rad_s
            )
        else:
            assert target.rates_frd is not None
            self.chain.inner.set_rates(target.rates_frd, target.thrust_frd)
        self.osp.kind = "attitude"
        self.last_command_wall = now
        self._setpoint_arrived(time.monotonic())
        # an answer names the sample it answers (time_boot_ms = its time): one we sent, not
        # older than the last answer (the same one again only at the start of lockstep)
        answers = (
            self._last_odometry_usec > 0
            and self._last_command_usec <= t_us <= self._last_odometry_usec
            and (t_us in self._taken_at or t_us == self._last_odometry_usec)
        )
        if answers:
            self._last_command_usec = t_us
            if self.offboard and self.armed:
                self.stats["commands"] += 1
            else:
                self.stats["setpoints_before_offboard"] += 1
            taken = self._taken_at.pop(t_us, None)
            if taken is not None:
                self.round_trip_s.append(now - taken)
            self.got_command = True
        self.answering = answers
        if self.armed and self.offboard:
            self.osp.active = True
        return answers and self.osp.active and self.offboard

    def _position_target(self, msg: Any) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: a position and/or velocity for the onboard position
        controller (the stand-in for PX4's), flown while the vehicle is in OFFBOARD."""
        if not self._setpoint_allowed(msg):
            return
        try:
            target = codec.decode_position_target(msg)
        except codec.CodecError:
            self.stats["rejected_commands"] += 1
            return
        state = self.nav_state()
        yaw = target.yaw_enu_rad if target.yaw_enu_rad is not None else yaw_of(state)
        self.osp.position = Setpoint(
            target.p_W if target.p_W is not None else np.array(state.p_W, dtype=float),
            yaw,
            v_W=target.v_W,
            hold_position=target.p_W is not None,
        )
        self.osp.kind = "position"
        self.answering = False
        self.last_command_wall = time.monotonic()
        self._setpoint_arrived(self.last_command_wall)
        if self.armed and self.offboard:
            self.osp.active = True

    def _setpoint_arrived(self, now: float) -> None:
        """A setpoint (the offboard signal) arrived at wall time ``now``."""
        self._setpoint_wall.append(now)

    def _offboard_signal(self, now: float) -> bool:
        """PX4 v1.14's rule (``HealthAndArmingChecks/checks/offboardCheck.cpp``,
        ``OffboardChecks::checkAndReport``): the offboard signal is there while the last
        setpoint is younger than COM_OF_LOSS_T; one recent setpoint is enough, which is what
        MAVSDK's ``offboard.start()`` relies on.  (SPEC §15 says the stream must have run for
        more than a second; v1.14's source has no such wait, and this follows the source.)"""
        w = self._setpoint_wall
        return bool(w) and now - w[-1] < self.params["COM_OF_LOSS_T"]

    def _command(self, msg: Any) -> None:
        if not rx.for_us(msg.target_system, msg.target_component):
            self.stats["commands_not_for_us"] += 1
            return  # PX4 leaves commands for other systems and components alone
        cmd = msg.command
        if not self._allowed(msg) and cmd not in rx.INFO_COMMANDS:
            self.stats["commands_refused"] += 1
            self._send(rx.ack(msg, m2.MAV_RESULT_DENIED))
            return
        p = rx.command_params(msg)
        if cmd == m2.MAV_CMD_INJECT_FAILURE:
            self._inject_failure(msg, p)
            return
        if cmd == m2.MAV_CMD_RUN_PREARM_CHECKS:  # Commander: the checks reported, forced
            self._send(rx.ack(msg, m2.MAV_RESULT_ACCEPTED))
            self.commander.offboard_signal = self._offboard_signal(time.monotonic())
            self.commander.global_position_valid = self._global_position_valid()
            failing = [] if self.armed else self.commander.failing_checks()
            for m in self.events.checks(failing, time.monotonic(), int(self.sim.t_s * 1000), True):
                self._send(m)
            return
        if cmd in COMMANDER_COMMANDS:
            # the flight starts when the vehicle is both in OFFBOARD and armed, whichever
            # command makes it so (indoors the lab arms in OFFBOARD: Hold needs a global position)
            was_offboard = self.offboard and self.armed
            self.commander.offboard_signal = self._offboard_signal(time.monotonic())
            self.commander.global_position_valid = self._global_position_valid()
            self.commander.gcs_connected = time.monotonic() - self._gcs_seen < GCS_TIMEOUT_S
            result = self.commander.command(
                cmd, p, self.nav_state(), self.sim.on_ground, self.sim.t_s
            )
            if result != m2.MAV_RESULT_ACCEPTED:
                self.stats["rejected_command_long"] += 1
                # PX4 says why: a mode check through its events only (reported when the
                # checks change), the others (a mode switch refused, a legacy check) also as
                # STATUSTEXT
                for text in self.commander.refusals:
                    if text.removeprefix("Preflight Fail: ") in px4_events.EVENTS_ONLY:
                        continue
                    for chunk in codec.statustext(text, m2.MAV_SEVERITY_CRITICAL):
                        self._send(chunk)
                self.commander.refusals = []
                self._report_checks(time.monotonic())
            flying = self.offboard and self.armed
            if result == m2.MAV_RESULT_ACCEPTED and flying and not was_offboard:
                self.last_command_wall = time.monotonic()  # the setpoint timeout runs from here
                # answers to samples sent before OFFBOARD (the client's stream) that arrive
                # now must not fly nor tick: the flight starts with this sample
                self._offboard_from_usec = self._last_odometry_usec
            self._send(rx.ack(msg, result))
            self._drain_commander_events()
            if result == m2.MAV_RESULT_ACCEPTED and flying and not was_offboard:
                # the flight begins (OFFBOARD and armed, in either order; the "mode" event
                # says when OFFBOARD alone was entered)
                self.event("offboard", t_s=self.sim.t_s)
            if flying and not was_offboard and self.cfg.lockstep:
                self._restart_sensors()
                self._send_odometry(time.monotonic())  # lockstep: the first sample to answer
                self.links[0].streams.mark_sent(tm.ODOMETRY, self.sim.t_s)
            return
        self._answer(rx.information_command(msg, self._reply_to.streams))

    def _inject_failure(self, msg: Any, p: list[float]) -> None:
        """MAV_CMD_INJECT_FAILURE (:mod:`.px4.esc`): the plant's rotor stops, sticks or works
        again; the ESC telemetry follows."""
        enabled = int(self.params["SYS_FAILURE_EN"]) == 1
        inj = self.injector.command(enabled, int(p[0] + 0.5), int(p[1] + 0.5), int(p[2] + 0.5))
        t = self.sim.t_s
        for i in inj.stop:
            self.sim.inject(RotorFailure(i, t, "off"))
        for i in inj.stick:
            self.sim.inject(RotorFailure(i, t, "stuck"))
        for i in inj.clear:
            self.sim.clear_failures(i)
        if inj.result == m2.MAV_RESULT_ACCEPTED:
            self.stats["rotor_failures"].append({"t_s": round(t, 4), "what": inj.text})
            self.event("rotor_failure", t_s=round(t, 4), what=inj.text)
        else:
            self.stats["rejected_command_long"] += 1
            self.event("injection_refused", reason=inj.text)
        self._send(rx.ack(msg, inj.result))

    # --- telemetry ------------------------------------------------------------------------

    def _esc_reports(self) -> esc.EscReports:
        """The ESCs' reports now, as the failure injector leaves them."""
        reports = esc.esc_reports(
            self.sim.rotor_speed_hz(), self._c_tau, self.battery.voltage_v, self.battery.efficiency
        )
        return self.injector.manipulate(reports)

    def _motor_failures(self) -> None:
        """PX4's motor-failure detector on the ESC reports, and CA_FAILURE_MODE's answer
        (:mod:`.px4.failure_detector`): a motor removed from the allocation is an event."""
        r = self._esc_reports()
        c, on_ground = self.commander, self.sim.on_ground
        new = self.chain.motor_failures(self.sim.t_s, c, self.osp, on_ground, r.online, r.current_a)
        if new is None:
            return
        motors = [i + 1 for i in range(self.vehicle.n_rotors) if new & (1 << i)]
        self.stats["motors_removed"].append({"t_s": round(self.sim.t_s, 4), "motors": motors})
        self.event("allocation", t_s=round(self.sim.t_s, 4), removed=motors)

    def _send_telemetry(self, link: _Link, msg_id: int) -> None:
        if msg_id == m2.MAVLINK_MSG_ID_TIMESYNC:  # PX4's request: tc1 0, ts1 its clock [ns]
            ts1 = self._px4_clock_ns()
            self.timesync["requests"] += 1
            link.ep.send(m2.MAVLink_timesync_message(0, ts1))
            return
        if msg_id == tm.ODOMETRY:
            t_us = int(round(self.sim.t_s * 1e6))
            link.ep.send(self._odometry_message(t_us))
            return
        if msg_id in (tm.ESC_INFO, tm.ESC_STATUS):
            if not self.cfg.esc_telemetry:
                return  # no esc_status topic: PX4's stream has nothing to send
            t_us = int(round(self.sim.t_s * 1e6))
            r = self._esc_reports()
            if msg_id == tm.ESC_STATUS:
                msgs = esc.esc_status_messages(r, t_us)
            else:
                self._esc_counter += 1
                msgs = esc.esc_info_messages(r, t_us, self._esc_counter)
            for m in msgs:
                link.ep.send(m)
            return
        if msg_id == m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and not self.commander.global_position_valid:
            return  # no vehicle_global_position published: PX4's stream has nothing to send
        msg = self.encoder.message(msg_id, self._snapshot())
        if msg is not None:
            link.ep.send(msg)

    def _heartbeat(self) -> None:
        c = self.commander
        hb = m2.MAVLink_heartbeat_message(
            self.mav_type, m2.MAV_AUTOPILOT_PX4, c.base_mode, c.custom_mode, c.system_status, 3
        )
        for link in self.links:
            if link.enabled:
                link.ep.send(hb)
        now = time.monotonic()
        self._report_checks(now)
        self._beats += 1
        if self._beats % int(px4_events.CURRENT_SEQUENCE_S) == 0:  # every 3 s
            seq = self.events.current_sequence()
            for link in self.links:
                if link.enabled and link.ep.has_peer:
                    link.ep.send(seq)

    def _report_checks(self, now: float) -> None:
        """PX4's health and arming report (HealthAndArmingChecks::update): every failing
        check as an event when the result changed (at most every 2 s), on every link; the
        mode checks send no STATUSTEXT in v1.14, the ground-station one (a legacy check) does,
        again every ARMING_REPORT_S while it fails."""
        self.commander.offboard_signal = self._offboard_signal(now)
        self.commander.global_position_valid = self._global_position_valid()
        failing = [] if self.armed else self.commander.failing_checks()
        msgs = self.events.checks(failing, now, t_ms=int(self.sim.t_s * 1000))
        legacy = [f"Preflight Fail: {t}" for t, _ in failing if t in px4_events.STATUSTEXT_TOO]
        if legacy != self._reported_fails or (legacy and now >= self._report_again):
            self._reported_fails = legacy
            self._report_again = now + ARMING_REPORT_S
            for text in legacy:
                msgs += codec.statustext(text, m2.MAV_SEVERITY_CRITICAL)
        for msg in msgs:
            for link in self.links:
                if link.enabled and link.ep.has_peer:
                    link.ep.send(msg)

    def _stream_set(self, i: int, ep: MavEndpoint) -> px4_streams.StreamSet:
        """Link ``i``'s streams: the companion's link (the first) is PX4's MAVLink instance 1
        (TELEM2: MAV_1_MODE, MAV_1_RATE), the others instance 0 (a ground station's)."""
        inst = 1 if i == 0 else 0
        baud = self.cfg.baud if i == 0 else None
        if baud is None and ep.spec.kind == "serial":
            baud = ep.spec.baud
        return px4_streams.StreamSet(
            int(self.params[f"MAV_{inst}_MODE"]),
            topic_hz=min(self.cfg.rate_hz, self._ekf2_hz()),
            datarate_b_s=px4_streams.default_datarate(baud, self.params[f"MAV_{inst}_RATE"]),
            minimal=self.cfg.telemetry == "minimal",
        )

    def _global_position_valid(self) -> bool:
        """EKF2's global position: a GPS fused (EKF2_GPS_CTRL bit 0) beside a valid local
        position (``Ekf::global_position_is_valid``: the origin set and the local position
        valid).  The GPS only validates here; the position itself still comes from vision
        or the truth, where EKF2 would fuse the GPS's too."""
        gps_fused = self.cfg.gps and int(self.params["EKF2_GPS_CTRL"]) & 1
        return bool(gps_fused) and self.commander.local_position_valid

    def _ekf2_hz(self) -> float:
        """The rate EKF2 updates and publishes vehicle_odometry: IMU_INTEG_RATE's samples
        summed per EKF2_PREDICT_US (:func:`~.px4.estimator.ekf2_update_hz`)."""
        predict = self.params["EKF2_PREDICT_US"] if "EKF2_PREDICT_US" in self.params else 10_000
        return ekf2_update_hz(self.params["IMU_INTEG_RATE"], predict)

    def _estimator_published(self) -> bool:
        """Whether the estimator published a sample since the last pass: once per EKF2 update
        (:meth:`_ekf2_hz`), on the vehicle's ticks."""
        k = math.floor(self.sim.t_s * self._ekf2_hz_now + 1e-6)
        new = k > self._topic_k
        self._topic_k = max(self._topic_k, k)
        return new

    def _streams(self) -> bool:
        """Telemetry due at this vehicle time, and paced parameter answers, on every link;
        True when the companion's link sent an ODOMETRY sample (a lockstep step's end).

        In lockstep a ground station's link is paced by the wall clock instead: the flight may
        run several times faster than real time, and a ground station expects PX4's rates in
        its own time (MAVProxy drops what arrives faster than it reads)."""
        t = self.sim.t_s
        wall = time.monotonic()
        if self.mocap is not None:  # the motion capture's own channel, before PX4's streams
            for msg in self.mocap.released(t):
                if self.mocap_ep is not None and self.mocap_ep.send(msg):
                    self.stats["mocap_sent"] += 1
                elif self.cfg.mocap == MOCAP_INTERNAL:
                    # forwarded as the stack forwards it (codec.VISION_HZ of them, stamped on
                    # arrival), each hop through the wire's float32: the same numbers
                    odo = codec.decode_odometry(self._wire(msg))
                    if codec.vision_due(odo.time_usec, self._forwarded_us):
                        self._forwarded_us = odo.time_usec
                        lag_us = int(round(self.cfg.mocap_latency_ms * 1000))
                        stamp = odo.time_usec + lag_us  # its arrival, as a stack stamps it
                        self._vision(self._wire(codec.encode_vision(odo.state, stamp)))
        new = self._estimator_published()
        sampled = False
        for i, link in enumerate(self.links):
            if (i > 0 and not link.ep.has_peer) or not link.enabled:
                continue
            now = wall if (self.cfg.lockstep and i > 0) else t
            for msg_id in link.streams.due(now, new):
                if msg_id == tm.ODOMETRY and i == 0:
                    self._send_odometry(wall)
                    sampled = True
                else:
                    self._send_telemetry(link, msg_id)
            for _ in range(min(PARAMS_PER_TICK, len(link.param_queue))):
                link.ep.send(self.params.value_message(link.param_queue.popleft()))
        return sampled

    # --- physics and odometry ---------------------------------------------------------------

    def _companion_link_problem(self) -> str | None:
        """Why PX4 would not talk on the companion's link (TELEM 2), or None."""
        if int(self.params["MAV_1_CONFIG"]) != 102:
            return (
                f"MAV_1_CONFIG is {int(self.params['MAV_1_CONFIG'])}, not 102 (TELEM 2): PX4 runs "
                "no MAVLink instance on the companion's port, which stays silent"
            )
        spec = self.ep.spec
        baud = self.cfg.baud or (spec.baud if spec.kind == "serial" else None)
        want = int(self.params["SER_TEL2_BAUD"])
        if baud is not None and baud != want:
            return (
                f"SER_TEL2_BAUD is {want} but the line runs at {baud} baud: neither side "
                "understands a byte of the other"
            )
        return None

    def tick(self) -> None:
        """Advance one control period."""
        t0 = time.perf_counter()
        c, osp, chain, on_ground = self.commander, self.osp, self.chain, self.sim.on_ground
        # mc_pos_control once per period, as it runs on each estimate
        chain.update(c, osp, self.nav_state(), on_ground)
        held = chain.held(c, osp, on_ground)
        one_kernel = self.sim.kernel_args and not self.sim.failures.any
        if held or (one_kernel and chain.one_kernel(c, osp, on_ground)):
            # one kernel call for the whole period
            before = self.sim.touchdown_t_s
            if held:
                u = chain.rotor_command(c, osp, self.sim.state, on_ground)
                self.sim.step_many(u, self.sub)
            else:
                u = chain.fly_kernel(self.sim, self.sub)
            self.u_applied = u
            if self.sim.touchdown_t_s is not None and self.sim.touchdown_t_s != before:
                self.event(
                    "touchdown", speed_m_s=self.sim.touchdown_speed_m_s, t_s=self.sim.touchdown_t_s
                )
        else:
            for _ in range(self.sub):
                u = chain.rotor_command(c, osp, self.sim.state, self.sim.on_ground)
                was_flying = not self.sim.on_ground
                self.sim.step(u)
                self.u_applied = u
                if was_flying and self.sim.on_ground:
                    self.event(
                        "touchdown", speed_m_s=self.sim.touchdown_speed_m_s, t_s=self.sim.t_s
                    )
        period = 1.0 / self.cfg.rate_hz
        if self.estimator is not None:
            self._estimate_tick()
        else:
            self._imu_tick()
        if self.mocap is not None:
            stop = self.cfg.mocap_stop_s
            if stop is not None and self.sim.t_s >= stop and not self.mocap.paused:
                self.mocap.paused = True
                self.event("mocap_stopped", t_s=round(self.sim.t_s, 4))
            self.mocap.capture(self.sim.t_s, self.sim.state)
        self.battery.update(period, self.vehicle, self.u_applied)
        # PX4's commander runs its failure detector every 10 ms (COMMANDER_MONITORING_INTERVAL):
        # at most at 100 Hz here too, whatever the control rate
        if self.cfg.esc_telemetry and self.sim.t_s >= self._next_failure_check_s - 1e-9:
            self._next_failure_check_s = self.sim.t_s + FAILURE_CHECK_S - 1e-9
            self._motor_failures()
        self.commander.global_position_valid = self._global_position_valid()
        self.commander.update(self.sim.t_s, self.nav_state(), self.sim.on_ground, None)
        self._drain_commander_events()
        if self.observer is not None:
            self.observer(self.sim.t_s, self.sim.state, self.u_applied)
        self.load = 0.9 * self.load + 0.1 * min(1.0, (time.perf_counter() - t0) / period)

    def _send_odometry(self, now: float, fresh: bool = True) -> None:
        """The companion's ODOMETRY sample (``fresh``: a new one, not a lockstep resend)."""
        if fresh and not self.cfg.lockstep:
            self._judge_answer(now)
        time_usec = int(round(self.sim.t_s * 1e6))
        line = self._lockstep_line
        if self.cfg.lockstep:
            # latency in vehicle time: the sample sent is the one taken latency_ms ago; a resend
            # at the same instant (the set-mode answer) repeats the last one sent
            if not line or line[-1][0] < time_usec:
                line.append((time_usec, self._odometry_message(time_usec), time.monotonic()))
            time_usec, msg, taken = line[0]
            if self.cfg.loss > 0 and self.rng.random() < self.cfg.loss:
                self.stats["odometry_lost"] += 1  # sent again after LOCKSTEP_RESEND_S
                for link in self.links:
                    link.ep.skip_sequence()
            else:
                self._outbox.append((now, msg))
        else:
            msg = self._odometry_message(time_usec)
            if self.cfg.loss > 0 and self.rng.random() < self.cfg.loss:
                self.stats["odometry_lost"] += 1
                for link in self.links:  # lost on the way: its sequence number is used up
                    link.ep.skip_sequence()
                return
            self._outbox.append((now + self.cfg.latency_ms / 1000.0, msg))
            taken = time.monotonic()  # the sample is taken now, after this tick's physics
        self._last_odometry_usec = time_usec
        # the stack's time to answer runs from when the sample reaches it: over an emulated
        # UART that is when its last byte is out, not when it was queued
        self._odometry_sent_at = max(time.monotonic(), self.ep.last_delivery)
        self._taken_at[time_usec] = taken
        if len(self._taken_at) > 4 * (line.maxlen or 1) + 64:  # answered or lost long ago
            for old in [t for t in self._taken_at if t < time_usec - 2_000_000]:
                del self._taken_at[old]
        self._flush(now)

    def _fill_lockstep_line(self) -> None:
        """Lockstep latency of k periods: the first k samples are taken at rest on the ground
        before anything is sent, so the line is full and every sample sent is k periods old."""
        line = self._lockstep_line
        now = time.monotonic()
        while self.cfg.lockstep and len(line) < (line.maxlen or 1) - 1:
            time_usec = int(round(self.sim.t_s * 1e6))
            line.append((time_usec, self._odometry_message(time_usec), now))
            self.tick()

    def _odometry_message(self, time_usec: int) -> Any:
        """ODOMETRY as v1.14's stream sends its estimator's ``vehicle_odometry`` (the pose
        variances on pose_covariance's diagonal, the reset counter); ground truth with
        ``odometry truth``."""
        est = self.estimate
        if est is None:
            state = self.sim.state
            if self.noise is not None:
                state = self.noise.apply(state)
            return codec.encode_odometry(state, time_usec, 0, self.cfg.velocity_frame)
        var = np.concatenate((est.p_var, np.full(3, est.att_var)))
        return codec.encode_odometry(
            self.nav_state(),
            time_usec,
            est.reset_counter,
            self.cfg.velocity_frame,
            pose_var=var,
            estimator_type=m2.MAV_ESTIMATOR_TYPE_AUTOPILOT,
        )

    def _flush(self, now: float) -> None:
        """The companion's samples whose (emulated) latency has passed go out."""
        while self._outbox and self._outbox[0][0] <= now:
            _, msg = self._outbox.popleft()
            if self.links[0].enabled and self.links[0].ep.send(msg):
                self.stats["odometry_sent"] += 1

    # --- main loop ------------------------------------------------------------------------

    def run(self) -> int:
        signal.signal(signal.SIGTERM, lambda *_: setattr(self, "_stop", True))
        opened: list[MavEndpoint] = []
        try:
            for link in self.links:
                opened.append(link.ep.open())
            if self.mocap_ep is not None:
                opened.append(self.mocap_ep.open())
        except LinkError as exc:
            for ep in opened:
                ep.close()
            print(f"flightstack vehicle: error: {exc}", file=sys.stderr)
            return 2
        # Real-time loop: move the start-up heap out of the collector's way (gc.freeze) so that a
        # full collection cannot stall a 4 ms control period.
        self._fill_lockstep_line()
        gc.collect()
        gc.freeze()
        gc_watch = GcWatch()
        self.event(
            "started",
            link=str(self.ep.spec),
            local_port=self.ep.local_port,
            links=[{"link": str(k.ep.spec), "local_port": k.ep.local_port} for k in self.links],
            lockstep=self.cfg.lockstep,
            rate_hz=self.cfg.rate_hz,
            mode=self.commander.mode.px4_name,
            signing=self.cfg.signing_key is not None,
            odometry=self.cfg.odometry,
            mocap=None if self.mocap_ep is None else str(self.mocap_ep.spec),
            streams=[
                {
                    "mode": px4_streams.MODE_NAMES[k.streams.mode],
                    "rate_mult": round(k.streams.rate_mult, 3),
                    "odometry_hz": round(k.streams.effective_hz(tm.ODOMETRY), 2),
                }
                for k in self.links
            ],  # fmt: skip
        )
        if self.silent_because is not None:
            self.event("link_silent", link=str(self.ep.spec), reason=self.silent_because)
            print(f"flightstack vehicle: warning: {self.silent_because}", file=sys.stderr)
        try:
            self._loop()
        except KeyboardInterrupt:
            pass
        finally:
            rt = (
                np.frombuffer(self.round_trip_s, dtype=float)[5:] * 1e3
                if len(self.round_trip_s) > 10
                else np.zeros(1)
            )
            self.stats["gc"] = gc_watch.stop()
            self.stats["round_trip_ms"] = {
                "median": float(np.median(rt)),
                "p99": float(np.percentile(rt, 99)),
                "p99_9": float(np.percentile(rt, 99.9)),
                "max": float(rt.max()),
                "n": int(rt.size),
            }
            link_stats = [k.ep.stats.as_dict() for k in self.links]
            self.event(
                "exit",
                t_s=self.sim.t_s,
                stats=self.stats,
                link=link_stats[0],
                links=link_stats,
                armed=self.armed,
                mode=self.commander.mode.px4_name,
                z_m=float(self.sim.state.p_W[2]),
            )
            for link in self.links:
                link.ep.close()
            if self.mocap_ep is not None:
                self.mocap_ep.close()
        return 0

    def _interval_stats(self) -> None:
        """A "stats" event: the counters so far, the round trip and memory of this interval."""
        rt = np.frombuffer(self.round_trip_s, dtype=float)[self._stats_from :] * 1e3
        self._stats_from = len(self.round_trip_s)
        keys = ("missed_cycles", "longest_miss_run", "late_ticks", "overrun_periods", "commands")
        self.event(
            "stats",
            t_s=round(self.sim.t_s, 3),
            **{k: self.stats[k] for k in keys},
            round_trip_ms={
                "median": float(np.median(rt)) if rt.size else None,
                "p99": float(np.percentile(rt, 99)) if rt.size else None,
                "max": float(rt.max()) if rt.size else None,
                "n": int(rt.size),
            },
            max_rss_kb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        )

    def _loop(self) -> None:
        period = 1.0 / self.cfg.rate_hz
        next_tick = time.monotonic()
        next_heartbeat = next_tick
        interval = self.cfg.stats_interval_s
        next_stats = next_tick + interval
        eps = [k.ep for k in self.links]
        while not self._stop:
            now = time.monotonic()
            if now >= next_heartbeat:
                self._heartbeat()
                next_heartbeat = now + 1.0
            if interval > 0 and now >= next_stats:
                self._interval_stats()
                next_stats = now + interval
            self._check_command_timeout(now)
            lock = self.cfg.lockstep and self.offboard and self.armed
            timeout = min(next_heartbeat, next_tick if not lock else now + 0.05) - now
            # lockstep, landing on its own and told to exit when landed: nobody to wait for,
            # run fast (a vehicle that stays up for a ground station lands in real time)
            free_run = (
                self.cfg.lockstep
                and self.cfg.exit_when_landed
                and self.descending
                and self.commander.mode is FlightMode.LAND
            )
            if free_run:
                timeout = 0.0
            if self._outbox:
                timeout = min(timeout, self._outbox[0][0] - now)
            for ep in eps:
                due = ep.next_due()
                if due is not None:
                    timeout = min(timeout, due - now)
            ticked = False
            for ep in eps:  # in lockstep the two processes take turns: poll, then block
                ep.spin_s = LOCKSTEP_SPIN_S if lock else 0.0
            msgs = _poll_all(self.links, eps, max(0.0, timeout))
            for link, msg in msgs:
                if not link.enabled:
                    continue  # no MAVLink instance there: what arrives is not read
                try:
                    command = self.handle(msg, time.monotonic(), link)
                except Exception as exc:  # noqa: BLE001 - no message may stop the vehicle
                    self.stats["handler_errors"] += 1
                    print(
                        f"flightstack vehicle: {msg.get_type()} not handled: {exc!r}",
                        file=sys.stderr,
                    )
                    continue
                if command and lock:
                    if self._last_command_usec == self._ticked_usec:
                        # a second answer to a sample resent while its first answer was late
                        self.stats["repeated_answers"] += 1
                        continue
                    self._ticked_usec = self._last_command_usec
                    # a lockstep step: vehicle time runs to the next ODOMETRY sample the
                    # companion's link sends (its requested rate), at most a second
                    for _ in range(self._max_step_ticks):
                        self.tick()
                        if self._streams():
                            break
                    ticked = True
            now = time.monotonic()
            self._flush(now)
            for ep in eps:
                ep.service(now)
            # a message just handled may have started lockstep (OFFBOARD): no wall tick then,
            # or a second sample would be in flight and the run would depend on timing
            lock = self.cfg.lockstep and self.offboard and self.armed
            if free_run:
                next_tick = min(next_tick, now)
            if not lock and not ticked and now >= next_tick:
                late = now - next_tick
                if self.cfg.lockstep and late >= period:
                    # A lockstep vehicle's clock never jumps, before OFFBOARD either: PX4 SITL's
                    # time advances only with its simulator's samples, so a host that is slow
                    # slows the vehicle's time (its real-time factor), and the ODOMETRY the stack
                    # measures its rate on keeps its period (a period missed: one, resynced)
                    self.stats["slowed_ticks"] += 1
                    next_tick, late = now, 0.0
                if late > MAX_CATCH_UP_S:  # suspended: resynchronise (time skipped)
                    self.stats["clock_resyncs"] += 1
                    self.stats["clock_skipped_s"] = round(self.stats["clock_skipped_s"] + late, 4)
                    next_tick, late = now, 0.0
                # A late wake-up (the host did not run us on time) advances the physics by every
                # period that passed, in one tick with one odometry sample: back-to-back catch-up
                # ticks would give the stack no time to answer and count its misses falsely.
                due = 1 + int(late // period)
                self._wall_tick(now, due, late > 0.5 * period)
                next_tick += due * period
            elif (
                lock
                and not ticked
                and self._odometry_sent_at is not None
                and now - self._odometry_sent_at > LOCKSTEP_RESEND_S
            ):
                # a sample or its answer lost on the way (UDP under load) would stall lockstep
                # for good: send the same sample again (the stack answers a repeat again)
                self.stats["lockstep_resends"] += 1
                self._send_odometry(now, fresh=False)
            elif lock and not ticked and any(k.param_queue for k in self.links):
                self._streams()  # parameter answers while lockstep waits for the stack
            if self.cfg.max_sim_s is not None and self.sim.t_s >= self.cfg.max_sim_s:
                self._stop = True

    def _wall_tick(self, now: float, periods: int = 1, late: bool = False) -> None:
        """One real-time cycle: advance ``periods``, then send what is due (the companion's
        ODOMETRY when its stream is, :meth:`_judge_answer` first)."""
        if late:
            self.stats["late_ticks"] += 1
        self.stats["overrun_periods"] += periods - 1
        for _ in range(periods):
            self.tick()
        self._clock_anchor = (self.sim.t_s, now)
        self._streams()

    def _judge_answer(self, now: float) -> None:
        """Before a new real-time sample: was the last one answered?  An unanswered sample is
        the stack's miss only when the stack had at least half a sample interval for it;
        otherwise the vehicle was late itself (``short_cycles``)."""
        hz = self.links[0].streams.effective_hz(tm.ODOMETRY)
        interval = 1.0 / hz if hz > 0 else 1.0 / self.cfg.rate_hz
        if self.osp.active and self.offboard and self.answering and not self.got_command:
            sent = self._odometry_sent_at
            if sent is not None and now - sent < 0.5 * interval:
                self.stats["short_cycles"] += 1
            else:
                self.stats["missed_cycles"] += 1
                self._miss_run += 1
                self.stats["longest_miss_run"] = max(self.stats["longest_miss_run"], self._miss_run)
                if len(self.stats["missed_at_s"]) < 20:
                    self.stats["missed_at_s"].append(round(self.sim.t_s, 3))
        elif self.got_command:
            self._miss_run = 0
        self.got_command = False

    def _px4_clock_ns(self) -> int:
        """PX4's boot clock [ns] (hrt_absolute_time): vehicle time, running with the wall clock
        between ticks in real time."""
        if self.cfg.lockstep:
            return int(round(self.sim.t_s * 1e9))
        return self._clock_ns(time.monotonic())

    def _timesync_answer(self, msg: Any) -> None:
        """An answer to one of PX4's TIMESYNC requests (v1.14's ``Timesync::update``): its
        round trip, the clock now less the request's ts1; used below 10 ms (MAX_RTT_SAMPLE)."""
        rtt_ms = (self._px4_clock_ns() - int(msg.ts1)) / 1e6
        if not (0.0 <= rtt_ms < 1e4):
            return  # not an answer to one of ours
        ts = self.timesync
        ts["answered"] += 1
        ts["used"] += rtt_ms < TIMESYNC_MAX_RTT_MS
        ts["rtt_ms_max"] = round(max(ts["rtt_ms_max"], rtt_ms), 3)
        if self.offboard and self.armed:
            ts["flight_answered"] += 1
            ts["flight_rtt_ms_max"] = round(max(ts["flight_rtt_ms_max"], rtt_ms), 3)

    def _clock_ns(self, now: float) -> int:
        """The vehicle's clock [ns] at wall time ``now`` (a real-time vehicle's): vehicle time,
        which runs with the wall clock between ticks."""
        t_s, wall = self._clock_anchor
        return int(round((t_s + max(0.0, now - wall)) * 1e9))

    def _check_command_timeout(self, now: float) -> None:
        """The offboard-loss failsafe: COM_OF_LOSS_T without a setpoint (wall clock, so that a
        stalled stack trips it in lockstep too, where vehicle time stands still)."""
        if self.armed and self.offboard and self.last_command_wall is not None:
            age = now - self.last_command_wall
            if age > self.params["COM_OF_LOSS_T"]:
                self.commander.update(self.sim.t_s, self.nav_state(), self.sim.on_ground, age)
                self._drain_commander_events()


def _poll_all(
    links: list[_Link], eps: list[MavEndpoint], timeout_s: float
) -> list[tuple[_Link, Any]]:
    """Messages from every link that arrived within ``timeout_s`` (one select over all)."""
    if len(links) == 1:
        return [(links[0], m) for m in eps[0].poll(timeout_s)]
    if timeout_s > 0:
        wait_any(eps, timeout_s, eps[0].spin_s)
    out: list[tuple[_Link, Any]] = []
    for link, ep in zip(links, eps):
        out.extend((link, m) for m in ep.poll(0.0))
    return out


def _with_port(link: str, port: str) -> str:
    spec = parse_link(link)
    if spec.kind not in ("udpin", "udpout", "tcp"):
        raise ValueError(f"--link-port-from-stdin needs a UDP or TCP link, got {link!r}")
    if not port.isdigit() or not 0 < int(port) <= 65535:
        raise ValueError(f"--link-port-from-stdin: expected a port on stdin, got {port!r}")
    out = f"{link.partition(':')[0]}:{spec.host}:{int(port)}"
    parse_link(out)
    return out


def _ports_from_stdin(link: str, mocap: str | None) -> tuple[str, str | None]:
    """``link`` (and ``mocap``) with their ports replaced by the numbers on the first line of
    stdin: ``PORT`` or ``PORT MOCAP_PORT``."""
    line = sys.stdin.readline().strip()
    words = line.split()
    if not words or not all(w.isdigit() for w in words):
        raise ValueError(f"--link-port-from-stdin: expected a port on stdin, got {line!r}")
    first = _with_port(link, words[0])
    if mocap and mocap != MOCAP_INTERNAL and len(words) > 1:
        mocap = _with_port(mocap, words[1])
    return first, mocap


def run_vehicle(config: VehicleConfig) -> int:
    return SimulatedVehicle(config).run()


def write_json(path: str | Path, obj: Any) -> None:
    Path(path).write_text(json.dumps(obj, indent=2))
