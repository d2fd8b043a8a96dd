"""The simulated vehicle: a process that owns the physics and speaks MAVLink like PX4 SITL.

It streams HEARTBEAT (1 Hz) and ODOMETRY (``rate_hz``) from the moment it starts, obeys
arm/disarm, set-mode (OFFBOARD) and land commands with COMMAND_ACK, applies
HIL_ACTUATOR_CONTROLS while armed (motor output is zero while disarmed), and when actuator
commands stop for longer than ``command_timeout_s`` descends on its own and disarms on the
ground.  In ``lockstep`` mode, once OFFBOARD is active, vehicle time advances by one control
period per received command (deterministic, faster than real time); otherwise it runs on the
wall clock.  Events go to stdout as JSON lines so that supervisors and tests can follow.
"""

from __future__ import annotations

import gc
import json
import math
import resource
import signal
import sys
import time
from array import array
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.allocation import Allocation
from dynamics.frames import cross, quat_from_euler_zyx, quat_to_rot, rot_from_euler_zyx, vee
from dynamics.motors import MotorConfig
from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle
from dynamics.wind import WindConfig
from mavlink_bridge import codec
from mavlink_bridge.clock import GcWatch
from mavlink_bridge.link import LinkError, MavEndpoint

DESCENT_SPEED_M_S = 0.5


@dataclass(frozen=True)
class VehicleConfig:
    """Options of the simulated vehicle (units in names)."""

    link: str = "udpout:127.0.0.1:14550"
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
    command_timeout_s: float = 0.5
    velocity_frame: str = "body_frd"
    max_sim_s: float | None = None
    stats_interval_s: float = 0.0  # > 0: a "stats" event this often (wall clock)
    aero: bool = True  # the motor model's rotor aerodynamics (physics mode)
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    exit_when_landed: bool = False
    tlog: str | None = None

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
        if self.lockstep and self.loss > 0:
            raise ValueError(
                "--loss needs real-time mode: in lockstep a lost ODOMETRY stalls vehicle time"
            )
        if self.command_timeout_s <= 0:
            raise ValueError("command_timeout_s must be positive")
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


def descent_command(
    state: State, alloc: Allocation, mass_kg: float, J: np.ndarray, g: float
) -> np.ndarray:
    """Rotor command of the safe descent: level, yaw held, 0.5 m/s down, no drift."""
    v_des = np.array([0.0, 0.0, -DESCENT_SPEED_M_S])
    f_W = mass_kg * (np.array([0.0, 0.0, g]) + 2.0 * (v_des - state.v_W))
    R = quat_to_rot(state.q_WB)
    yaw = math.atan2(R[1, 0], R[0, 0])
    R_des = rot_from_euler_zyx(np.array([0.0, 0.0, yaw]))
    e_R = 0.5 * vee(R_des.T @ R - R.T @ R_des)
    w = state.w_B
    tau = J @ (-25.0 * e_R - 10.0 * w) + cross(w, J @ w)
    return np.maximum(alloc.wrench_to_u(R.T @ f_W, tau), 0.0)


class SimulatedVehicle:
    """State machine and physics of the vehicle process (I/O through one :class:`MavEndpoint`)."""

    def __init__(self, config: VehicleConfig, vehicle: VehicleModel | None = None) -> None:
        self.cfg = config
        self.vehicle = vehicle or load_vehicle(config.urdf or default_urdf_path())
        sim_cfg = SimulatorConfig(
            dt_s=1.0 / config.physics_hz,
            motors=MotorConfig(lag=True, saturate=True),
            ground=True,
            aero=config.aero,
            wind=WindConfig(config.wind_m_s, config.turbulence),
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
        self.J = np.array(self.vehicle.inertia_kg_m2)
        self.armed = False
        self.custom_mode = 0
        self.descending = False
        self.u_cmd = np.zeros(self.vehicle.n_rotors)
        self.last_command_wall: float | None = None
        self.got_command = False
        self.commanding = False
        self.stats: dict[str, Any] = {
            "missed_cycles": 0,  # the stack had at least half a period and did not answer
            "longest_miss_run": 0,
            "short_cycles": 0,  # the vehicle itself was late: the stack had < half a period
            "late_ticks": 0,  # ticks that started more than half a period after their time
            "overrun_periods": 0,  # control periods the vehicle advanced in a catch-up tick
            "rejected_commands": 0,  # HIL_ACTUATOR_CONTROLS refused (non-finite, range, time)
            "rejected_command_long": 0,  # COMMAND_LONG with parameters it cannot take
            "odometry_sent": 0,
            "odometry_lost": 0,
            "commands": 0,
            "missed_at_s": [],
        }
        self._miss_run = 0
        self._last_command_usec = 0
        self._last_odometry_usec = 0
        self._outbox: deque[tuple[float, Any]] = deque()
        self._odometry_sent_at: float | None = None
        self._taken_at: dict[int, float] = {}  # time_usec of a sample -> wall time it was taken
        # lockstep latency: a line of samples in vehicle time, the oldest one sent
        self._lockstep_line: deque[tuple[int, Any, float]] = deque(
            maxlen=int(round(config.latency_ms * 1e-3 * config.rate_hz)) + 1
        )
        self.round_trip_s = array("d")  # 8 bytes a cycle: a 30-minute flight keeps ~1.4 MB
        self._stats_from = 0  # first round trip of the current stats interval
        self._stop = False
        self.ep = MavEndpoint(
            config.link,
            codec.VEHICLE_SYSTEM,
            codec.VEHICLE_COMPONENT,
            peer_system=codec.STACK_SYSTEM,
            tlog=config.tlog,
        )

    # --- events ---------------------------------------------------------------------------

    @staticmethod
    def event(name: str, **data: Any) -> None:
        print(json.dumps({"event": name, **data}), flush=True)

    @property
    def offboard(self) -> bool:
        return self.custom_mode == codec.PX4_CUSTOM_MODE_OFFBOARD

    # --- message handling -----------------------------------------------------------------

    def handle(self, msg: Any, now: float) -> bool:
        """Process one message; True when it was an actuator command (a lockstep tick)."""
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            try:
                u = codec.decode_actuators(msg, self.vehicle.max_speed_hz)
            except codec.CodecError:
                self.stats["rejected_commands"] += 1
                return False
            # A command answers a sample we sent: never from the future, never older than the
            # command before it or than a second of vehicle time.
            oldest = max(self._last_command_usec, self._last_odometry_usec - 1_000_000)
            if not (oldest <= msg.time_usec <= self._last_odometry_usec):
                self.stats["rejected_commands"] += 1
                return False
            self._last_command_usec = msg.time_usec
            self.stats["commands"] += 1
            taken = self._taken_at.pop(msg.time_usec, None)
            if taken is not None:  # the round trip of the very sample this command answers
                self.round_trip_s.append(now - taken)
            self.last_command_wall = now
            self.got_command = True
            if self.armed and not self.descending and codec.actuators_armed(msg):
                self.u_cmd = u
                self.commanding = True
            return self.commanding and not self.descending
        if kind == "COMMAND_LONG":
            self._command(msg)
        return False

    def _command(self, msg: Any) -> None:
        cmd = msg.command
        result = mavlink2.MAV_RESULT_ACCEPTED
        problem = codec.command_problem(msg)
        if problem is not None:
            self.stats["rejected_command_long"] += 1
            result = mavlink2.MAV_RESULT_DENIED
        elif cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = round(msg.param1) == 1
            if arm and not self.armed:
                self.armed, self.descending = True, False
                self.event("armed", t_s=self.sim.t_s)
            elif not arm and self.armed:
                self._disarm("commanded")
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            if int(msg.param2) == codec.PX4_MAIN_MODE_OFFBOARD:
                self.custom_mode = codec.PX4_CUSTOM_MODE_OFFBOARD
                self.last_command_wall = time.monotonic()  # the command timeout runs from here
                self.event("offboard", t_s=self.sim.t_s)
            else:
                result = mavlink2.MAV_RESULT_UNSUPPORTED
        elif cmd == mavlink2.MAV_CMD_NAV_LAND:
            self._start_descent("land commanded")
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self.ep.send(codec.command_ack(cmd, result))
        if cmd == mavlink2.MAV_CMD_DO_SET_MODE and self.cfg.lockstep:
            self._send_odometry(time.monotonic())  # lockstep: the first sample the stack answers

    def _disarm(self, why: str) -> None:
        self.armed, self.commanding, self.descending = False, False, False
        self.custom_mode = 0
        self.u_cmd = np.zeros(self.vehicle.n_rotors)
        self.event("disarmed", reason=why, t_s=self.sim.t_s)
        if self.cfg.exit_when_landed:
            self._stop = True

    def _start_descent(self, why: str) -> None:
        if self.armed and not self.descending:
            self.descending, self.commanding = True, False
            self.event("descent", reason=why, t_s=self.sim.t_s, z_m=float(self.sim.state.p_W[2]))

    # --- physics and odometry ---------------------------------------------------------------

    def tick(self) -> None:
        """Advance one control period."""
        if self.descending and self.sim.on_ground:
            self._disarm("landed")
        for _ in range(self.sub):
            if self.descending:
                u = descent_command(
                    self.sim.state,
                    self.sim.allocation,
                    self.vehicle.mass_kg,
                    self.J,
                    self.sim.config.g_m_s2,
                )
            else:
                u = self.u_cmd if self.armed else np.zeros(self.vehicle.n_rotors)
            was_flying = not self.sim.on_ground
            self.sim.step(u)
            if was_flying and self.sim.on_ground:
                self.event("touchdown", speed_m_s=self.sim.touchdown_speed_m_s, t_s=self.sim.t_s)
                if self.descending:
                    self._disarm("landed")
                    break

    def _send_odometry(self, now: float) -> None:
        time_usec = int(round(self.sim.t_s * 1e6))
        line = self._lockstep_line
        if self.cfg.lockstep:
            # latency in vehicle time: the sample sent is the one taken latency_ms ago; a resend
            # at the same instant (the set-mode answer) repeats the last one sent
            if not line or line[-1][0] < time_usec:
                line.append((time_usec, self._odometry_message(time_usec), time.monotonic()))
            time_usec, msg, taken = line[0]
            self._outbox.append((now, msg))
        else:
            msg = self._odometry_message(time_usec)
            if self.cfg.loss > 0 and self.rng.random() < self.cfg.loss:
                self.stats["odometry_lost"] += 1
                return
            self._outbox.append((now + self.cfg.latency_ms / 1000.0, msg))
            taken = time.monotonic()  # the sample is taken now, after this tick's physics
        self._last_odometry_usec = time_usec
        self._odometry_sent_at = time.monotonic()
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
        state = self.sim.state
        if self.noise is not None:
            state = self.noise.apply(state)
        return codec.encode_odometry(state, time_usec, 0, self.cfg.velocity_frame)

    def _flush(self, now: float) -> None:
        while self._outbox and self._outbox[0][0] <= now:
            _, msg = self._outbox.popleft()
            if self.ep.send(msg):
                self.stats["odometry_sent"] += 1

    # --- main loop ------------------------------------------------------------------------

    def run(self) -> int:
        signal.signal(signal.SIGTERM, lambda *_: setattr(self, "_stop", True))
        try:
            self.ep.open()
        except LinkError as exc:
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
            lockstep=self.cfg.lockstep,
            rate_hz=self.cfg.rate_hz,
        )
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
            self.event(
                "exit",
                t_s=self.sim.t_s,
                stats=self.stats,
                link=self.ep.stats.as_dict(),
                armed=self.armed,
                z_m=float(self.sim.state.p_W[2]),
            )
            self.ep.close()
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
        while not self._stop:
            now = time.monotonic()
            if now >= next_heartbeat:
                self.ep.send(codec.vehicle_heartbeat(self.armed, self.custom_mode))
                next_heartbeat = now + 1.0
            if interval > 0 and now >= next_stats:
                self._interval_stats()
                next_stats = now + interval
            self._check_command_timeout(now)
            lock = self.cfg.lockstep and self.offboard and self.armed and not self.descending
            timeout = min(next_heartbeat, next_tick if not lock else now + 0.05) - now
            if self.cfg.lockstep and self.descending:
                timeout = 0.0
            if self._outbox:
                timeout = min(timeout, self._outbox[0][0] - now)
            ticked = False
            for msg in self.ep.poll(max(0.0, timeout)):
                if self.handle(msg, time.monotonic()) and lock:
                    self.tick()
                    self._send_odometry(time.monotonic())
                    ticked = True
            now = time.monotonic()
            self._flush(now)
            free_run = self.cfg.lockstep and self.descending  # nobody to wait for: run fast
            if free_run:
                next_tick = min(next_tick, now)
            if not lock and not ticked and now >= next_tick:
                late = now - next_tick
                if late > 10 * period:  # fell far behind (suspended): resynchronise
                    next_tick, late = now, 0.0
                # A late wake-up (the host did not run us on time) advances the physics by every
                # period that passed, in one tick with one odometry sample: back-to-back catch-up
                # ticks would give the stack no time to answer and count its misses falsely.
                due = 1 + int(late // period)
                self._wall_tick(now, due, late > 0.5 * period)
                next_tick += due * period
            if self.cfg.max_sim_s is not None and self.sim.t_s >= self.cfg.max_sim_s:
                self._stop = True

    def _wall_tick(self, now: float, periods: int = 1, late: bool = False) -> None:
        """One real-time cycle: judge the stack's answer, advance ``periods``, send odometry.

        A cycle without a command is the stack's miss only when the stack had at least half a
        period since the odometry it should have answered; otherwise the vehicle was late
        itself (``short_cycles``).
        """
        period = 1.0 / self.cfg.rate_hz
        if self.commanding and not self.descending and not self.got_command:
            sent = self._odometry_sent_at
            if sent is not None and now - sent < 0.5 * period:
                self.stats["short_cycles"] += 1
            else:
                self.stats["missed_cycles"] += 1
                self._miss_run += 1
                self.stats["longest_miss_run"] = max(self.stats["longest_miss_run"], self._miss_run)
                if len(self.stats["missed_at_s"]) < 20:
                    self.stats["missed_at_s"].append(round(self.sim.t_s, 3))
        elif self.got_command:
            self._miss_run = 0
        if late:
            self.stats["late_ticks"] += 1
        self.stats["overrun_periods"] += periods - 1
        self.got_command = False
        for _ in range(periods):
            self.tick()
        self._send_odometry(now)

    def _check_command_timeout(self, now: float) -> None:
        if (
            self.armed
            and self.offboard
            and not self.descending
            and self.last_command_wall is not None
        ):
            if now - self.last_command_wall > self.cfg.command_timeout_s:
                self._start_descent(f"no actuator command for {self.cfg.command_timeout_s} s")


def run_vehicle(config: VehicleConfig) -> int:
    return SimulatedVehicle(config).run()


def write_json(path: str | Path, obj: Any) -> None:
    Path(path).write_text(json.dumps(obj, indent=2))
