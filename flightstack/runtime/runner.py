"""In-process closed loop: plant + controller + noise, disturbances and mismatch.

The plant steps at ``physics_hz`` and the controller runs at ``control_hz`` (an integer
divisor), holding its rotor command in between.  The default is the thesis' numerical
validation: 1 kHz both, ideal actuators, no ground.  KPIs are computed on the true state at
the control instants.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation
from dynamics.disturbances import ConstantWrench, PlantMismatch
from dynamics.failures import RotorFailure, parse_rotor_failure
from dynamics.motors import MotorConfig
from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle
from dynamics.wind import WindConfig
from flightstack.control import CONTROLLERS, make_controller
from flightstack.control.gains import fit_for_lag, lag_time_constant_s, load_gains
from flightstack.kpi import Kpis, compute_kpis
from flightstack.tasks import (
    ReferenceSampler,
    Task,
    TaskError,
    check_reference_options,
    make_task,
    reference_row,
    shift_steps,
)

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


class RunError(ValueError):
    """A run configuration that cannot be flown."""


@dataclass(frozen=True)
class RunConfig:
    """One closed-loop run.  Every field has the thesis' numerical-validation default."""

    controller: str = "hc"
    task: str = "nt01"
    gains: str = "numerical"
    noise: bool = False
    seed: int = 0
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    force_n: float = 0.0
    torque_nm: float = 0.0
    saturate: bool = False
    motor_lag: bool = False
    reference_derivatives: str = "exact"
    smooth_wn_rad_s: float = 10.0
    # numeric policy: the corner of a first-order filter on each difference [Hz] (0: raw)
    derivative_filter_hz: float = 0.0
    # every attitude step of the task moved by this much [s] (the thesis gives no step times)
    step_shift_s: float = 0.0
    control_hz: float = 1000.0
    physics_hz: float = 1000.0
    duration_s: float | None = None
    from_s: float = 0.0
    integrator: str = "rk4"
    nt02_attitude: str = "x0"
    w_d_dot: str = "filtered"
    fc_schedule: bool = False
    ground: bool | None = None
    divergence_bound_m: float = 10.0
    urdf: str | None = None
    aero: bool = False
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    delay_ms: float = 0.0
    command_delay_ms: float = 0.0
    # "motors": the controller commands the rotors; "attitude": through PX4's inner loop
    # (attitude and rate control, allocator, thrust model; SPEC §13) at inner_hz
    setpoint: str = "motors"
    inner_hz: float = 500.0
    # actuator protection (SPEC section 14: bounded allocation, anti-windup, lag-fit gains);
    # None: on whenever the rotors saturate or lag or PX4's inner loop flies (see protected)
    actuator_protection: bool | None = None
    # the engine: "compiled" (the plant's equations and integrator as Numba kernels,
    # dynamics.kernels, and the whole loop compiled where the options allow: fused) or
    # "pinocchio" (pin.aba, pin.integrate and the loop in Python; the reference)
    engine: str = "compiled"
    # a member of a last-bits ensemble: 0 flies the task's initial state, k > 0 moves its
    # position by NUDGE_M along a horizontal direction drawn from k (see nudged_state)
    nudge: int = 0
    # rotors that fail in flight, each "N@T[:KIND]" (dynamics.failures); the controller is not
    # told. With any, the loop flies in Python one physics step at a time
    rotor_failures: tuple[str, ...] = ()
    # what the stack does about a lost rotor: "none"; "detect": flightstack.fault's residual
    # detector runs on what the controller sees and says which rotor, and when; "fly-on": then
    # flightstack.control.rotor_loss's cascade takes over on the rotors left, holds where the
    # loss was found (control.rotor_loss.LandingPlan: brake, hold 3 s, land at 0.5 m/s)
    rotor_loss: str = "none"

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise RunError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        for name in ("control_hz", "physics_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 1.0 <= v <= 20000.0):
                raise RunError(f"{name} must be in [1, 20000] Hz, got {v!r}")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise RunError(
                f"physics_hz ({self.physics_hz}) must be an integer multiple of control_hz ({self.control_hz})"
            )
        if self.duration_s is not None and not (
            self.duration_s > 0 and math.isfinite(self.duration_s)
        ):
            raise RunError(f"duration_s must be positive, got {self.duration_s!r}")
        try:
            check_reference_options(
                self.reference_derivatives, self.smooth_wn_rad_s, self.derivative_filter_hz
            )
        except TaskError as exc:
            raise RunError(str(exc)) from exc
        if not math.isfinite(self.step_shift_s):
            raise RunError(f"step_shift_s must be finite, got {self.step_shift_s!r}")
        if not self.divergence_bound_m > 0:
            raise RunError("divergence_bound_m must be positive")
        try:
            wind = WindConfig(self.wind_m_s, self.turbulence)
        except ValueError as exc:
            raise RunError(str(exc)) from exc
        object.__setattr__(self, "wind_m_s", wind.mean_W_m_s)
        if wind.active and not self.aero:
            raise RunError("wind and turbulence act through the rotor aerodynamics: add --aero on")
        for name in ("delay_ms", "command_delay_ms"):
            self.delay_periods(name)
        if isinstance(self.nudge, bool) or not isinstance(self.nudge, int) or self.nudge < 0:
            raise RunError(f"nudge must be an integer >= 0, got {self.nudge!r}")
        if self.engine not in ("pinocchio", "compiled"):
            raise RunError(f"engine must be pinocchio or compiled, got {self.engine!r}")
        object.__setattr__(self, "rotor_failures", tuple(self.rotor_failures))
        self.failures()
        if self.rotor_loss not in ROTOR_LOSS:
            raise RunError(f"rotor_loss must be one of {ROTOR_LOSS}, got {self.rotor_loss!r}")
        if self.setpoint not in ("motors", "attitude"):
            raise RunError(f"setpoint must be motors or attitude, got {self.setpoint!r}")
        if self.setpoint == "attitude":
            ratio = self.physics_hz / self.inner_hz
            if self.inner_hz > self.physics_hz or abs(ratio - round(ratio)) > 1e-9:
                raise RunError(
                    f"inner_hz ({self.inner_hz:g}) must divide physics_hz ({self.physics_hz:g})"
                )

    def failures(self, n_rotors: int | None = None) -> tuple[RotorFailure, ...]:
        """:attr:`rotor_failures` parsed (checked against ``n_rotors`` when given)."""
        try:
            return tuple(parse_rotor_failure(t, n_rotors) for t in self.rotor_failures)
        except ValueError as exc:
            raise RunError(str(exc)) from exc

    @property
    def protected(self) -> bool:
        """Whether actuator protection is on: as asked, else on exactly when real actuators fly
        (speed saturation, motor lag or PX4's inner loop) and off for the ideal actuators of
        the thesis' numerical tables."""
        if self.actuator_protection is not None:
            return self.actuator_protection
        return self.saturate or self.motor_lag or self.setpoint == "attitude"

    def delay_periods(self, name: str = "delay_ms") -> int:
        """A delay as a whole number of control periods (refused when it is not one)."""
        ms = getattr(self, name)
        periods = ms * 1e-3 * self.control_hz
        if not (math.isfinite(ms) and ms >= 0 and abs(periods - round(periods)) < 1e-6):
            raise RunError(
                f"{name} must be >= 0 and a whole number of control periods "
                f"({1e3 / self.control_hz:g} ms at {self.control_hz:g} Hz), got {ms!r}"
            )
        return int(round(periods))

    def label(self) -> str:
        return f"{self.controller}/{self.task}"


@dataclass
class RunResult:
    """Time series (row per control instant) and KPIs of one run."""

    config: RunConfig
    t_s: Vec
    p_W: Vec
    v_W: Vec
    q_WB: Vec
    w_B: Vec
    p_r: Vec
    q_r: Vec
    u_hz2: Vec
    u_max_hz2: Vec
    kpi: Kpis | None
    diverged: str | None
    wall_s: float
    # with rotor_loss detect/fly-on: the detection (which rotor, when, the delay), and for
    # fly-on what the flight did after it (the hold's error, the touchdown)
    rotor_loss: dict[str, Any] | None = None

    @property
    def saturated_share(self) -> float:
        """Share of control instants at which some rotor command reaches or leaves the box
        ``[0, u_max]`` (a bounded command sits on it; an unbounded one is clipped by the rotors
        when they saturate)."""
        if not len(self.t_s):
            return 0.0
        u, eps = self.u_hz2, 1e-9 * self.u_max_hz2  # a bound met to round-off counts
        return float(np.mean(np.any((u <= eps) | (u >= self.u_max_hz2 - eps), axis=1)))

    @property
    def sim_s(self) -> float:
        return float(self.t_s[-1] + 1.0 / self.config.control_hz) if len(self.t_s) else 0.0

    def rotor_failed(self) -> Vec | None:
        """``(N, n)`` bool: whether each rotor has failed at each control instant (a planned
        failure of any kind, from its time on); None when no failure was planned."""
        n = self.u_hz2.shape[1]
        failures = self.config.failures(n)
        if not failures:
            return None
        out = np.zeros((len(self.t_s), n), dtype=bool)
        for f in failures:
            out[:, f.rotor] |= self.t_s >= f.t_s - 1e-9
        return out

    def write_csv(self, path: str | Path) -> None:
        """All time series as CSV with unit-bearing column names; with a planned rotor
        failure, also ``rotor<i>_failed`` (0 or 1) per rotor, which the replay marks."""
        cols = {"t_s": self.t_s[:, None]}
        names = []
        for prefix, arr, labels in (
            ("p", self.p_W, ("x_m", "y_m", "z_m")),
            ("v", self.v_W, ("x_m_s", "y_m_s", "z_m_s")),
            ("q", self.q_WB, ("w", "x", "y", "z")),
            ("w", self.w_B, ("x_rad_s", "y_rad_s", "z_rad_s")),
            ("p_ref", self.p_r, ("x_m", "y_m", "z_m")),
            ("q_ref", self.q_r, ("w", "x", "y", "z")),
        ):
            names += [f"{prefix}_{lab}" for lab in labels]
            cols[prefix] = arr
        names += [f"u{i + 1}_hz2" for i in range(self.u_hz2.shape[1])]
        blocks = [cols["t_s"], *(cols[k] for k in ("p", "v", "q", "w", "p_ref", "q_ref"))]
        blocks.append(self.u_hz2)
        failed = self.rotor_failed()
        if failed is not None:
            names += [f"rotor{i + 1}_failed" for i in range(failed.shape[1])]
            blocks.append(failed.astype(float))
        data = np.hstack(blocks)
        np.savetxt(
            path, data, delimiter=",", header="t_s," + ",".join(names), comments="", fmt="%.9g"
        )


def build_plant(
    cfg: RunConfig, vehicle: VehicleModel, task: Task, allocation: Allocation | None = None
) -> Simulator:
    ground = task.ground_start if cfg.ground is None else cfg.ground
    sim_cfg = SimulatorConfig(
        dt_s=1.0 / cfg.physics_hz,
        integrator=cfg.integrator,
        motors=MotorConfig(lag=cfg.motor_lag, saturate=cfg.saturate),
        mismatch=PlantMismatch(cfg.mass_scale, cfg.inertia_scale),
        disturbance=ConstantWrench.thesis(cfg.force_n, cfg.torque_nm),
        ground=ground,
        aero=cfg.aero,
        wind=WindConfig(cfg.wind_m_s, cfg.turbulence, altitude_m=2.0),
        engine=cfg.engine,
        rotor_failures=cfg.failures(vehicle.n_rotors),
    )
    # the turbulence draws from its own stream, apart from the measurement noise's
    rng = np.random.default_rng([cfg.seed, 2])
    return Simulator(vehicle, sim_cfg, allocation, rng)


def build_controller(cfg: RunConfig, vehicle: VehicleModel, allocation: Allocation | None = None):
    """The controller of ``cfg``, sharing ``allocation`` with the plant when given."""
    gains = load_gains(cfg.gains)
    if cfg.protected:  # gains fit for the URDF's motor lag, whether or not this run models it
        gains = fit_for_lag(gains, lag_time_constant_s(vehicle, cfg.control_hz), cfg.controller)
    dt = 1.0 / cfg.control_hz
    opts: dict[str, Any] = {"protection": cfg.protected}
    if cfg.controller.startswith("hc"):
        opts["w_d_dot"] = cfg.w_d_dot
    if cfg.controller == "fc":
        opts["schedule"] = cfg.fc_schedule
    return make_controller(cfg.controller, vehicle, gains, dt, allocation, **opts)


def warm_up() -> float:
    """Compile (or load from the cache, beside the sources) every kernel a flight calls: the
    plant's, PX4's inner loop, the laws' and the compiled loop; returns the seconds it took.
    ``make`` runs it once at set-up, so that no timed figure and no test waits for the
    compiler."""
    from flightstack.control.kernels import warm_up as law_kernels
    from mavlink_bridge.px4.kernels import warm_up as px4_kernels

    t0 = time.perf_counter()
    px4_kernels()  # the plant's kernels and PX4's inner loop
    law_kernels()
    run_closed_loop(RunConfig(duration_s=0.01))  # one specialisation serves every controller
    return time.perf_counter() - t0


def fused(cfg: RunConfig) -> bool:
    """Whether ``cfg`` flies the compiled loop (:mod:`flightstack.runtime.kernels`): the
    compiled engine, rotor commands from the controller, and not the HC's ``analytic``
    w_d_dot.  That law is a kernel too (``hc_update``), but called from inside the compiled
    loop its last bits differ from the same kernel called from Python, and the two loops
    must fly the same numbers; it flies the Python loop (on the compiled plant), ~3x slower.
    PX4's inner loop (``setpoint="attitude"``) flies the Python loop as well, the physics
    steps of a control period and the inner loop between them one kernel call
    (:meth:`mavlink_bridge.px4.inner_loop.InnerLoop.fly`)."""
    return (
        cfg.engine == "compiled"
        and cfg.setpoint == "motors"
        and not (cfg.controller.startswith("hc") and cfg.w_d_dot == "analytic")
        and not cfg.rotor_failures
    )


def run_closed_loop(
    cfg: RunConfig,
    vehicle: VehicleModel | None = None,
    progress: Callable[[float], None] | None = None,
    loop: str = "auto",
    controller: Any = None,
) -> RunResult:
    """Fly ``cfg``; a diverging run stops early and is returned with ``diverged`` set.

    ``loop``: ``"auto"`` flies the compiled loop when :func:`fused` allows it, ``"python"``
    the Python loop always (on the compiled plant with the compiled engine), which is what
    tests hold the compiled loop to.  ``controller``: a law of one's own (anything with the
    :class:`~flightstack.control.base.Controller` protocol's ``reset`` and ``update``) flown
    instead of ``cfg.controller``, always in the Python loop."""
    if loop not in ("auto", "python"):
        raise RunError(f"loop must be auto or python, got {loop!r}")
    vehicle = vehicle or load_vehicle(cfg.urdf or default_urdf_path())
    try:
        task, table = _reference(
            cfg.task, cfg.duration_s, cfg.nt02_attitude, cfg.step_shift_s,
            cfg.reference_derivatives, cfg.control_hz, cfg.smooth_wn_rad_s,
            cfg.derivative_filter_hz,
        )  # fmt: skip
    except TaskError as exc:
        raise RunError(str(exc)) from exc
    dt = 1.0 / cfg.control_hz
    n = int(round(task.duration_s * cfg.control_hz))
    t_grid = np.arange(n) * dt
    sim = build_plant(cfg, vehicle, task)
    own = controller is not None
    if controller is None:
        controller = build_controller(cfg, vehicle, sim.allocation)  # one allocation per run
    noise = MeasurementNoise(NoiseConfig(), np.random.default_rng(cfg.seed)) if cfg.noise else None
    sim.reset(
        nudged_state(task.initial_state, cfg.nudge),
        u_hz2=None
        if task.ground_start
        else sim.allocation.hover_u(vehicle.mass_kg, sim.config.g_m_s2),
    )
    log = {
        k: np.zeros((n, m))
        for k, m in (("p", 3), ("v", 3), ("q", 4), ("w", 3), ("u", vehicle.n_rotors))
    }
    wall0 = time.perf_counter()
    state = sim.state
    controller.reset(0.0, noise.apply(state) if noise else state, reference_row(table, 0))
    fly = _fly_compiled if loop == "auto" and fused(cfg) and not own else _fly_python
    watch = _LossWatch(cfg, vehicle, sim) if cfg.rotor_loss != "none" else None
    if watch is not None:
        m, diverged = _fly_python(cfg, sim, controller, table, noise, log, progress, watch)
    else:
        m, diverged = fly(cfg, sim, controller, table, noise, log, progress)
    wall = time.perf_counter() - wall0
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
    kpi = None
    if t_grid[m - 1] >= cfg.from_s:
        kpi = compute_kpis(
            t_grid[:m],
            log["p"][:m],
            log["q"][:m],
            table["p"][:m],
            table["q"][:m],
            log["u"][:m],
            u_max,
            cfg.from_s,
        )
    return RunResult(
        cfg,
        t_grid[:m],
        log["p"][:m],
        log["v"][:m],
        log["q"][:m],
        log["w"][:m],
        table["p"][:m].copy(),  # the result's own: the table is shared and read-only
        table["q"][:m].copy(),
        log["u"][:m],
        u_max,
        kpi,
        diverged,
        wall,
        None if watch is None else watch.summary(log, t_grid[:m]),
    )


# the size of a nudge [m]: four ulps of 1 m, the order of what one CPU's rounding makes of the
# same flight against another's in its first step (a summation order, a fused multiply-add)
NUDGE_M = 4.0 * 2.0**-52


def nudged_state(state: State, nudge: int) -> State:
    """``state`` with its position moved by :data:`NUDGE_M` along a horizontal direction drawn
    from ``nudge`` (0: ``state`` itself).  Horizontal, so that a vehicle on the ground keeps the
    nudge (the plant puts a grounded vehicle at z = 0).  Flying the same run under several
    nudges shows how far its last bits grow: a flight far from any stability margin ends
    within round-off of itself, a chaotic or marginal one does not."""
    if nudge == 0:
        return state
    theta = 2.0 * math.pi * float(np.random.default_rng([nudge, 24]).random())
    p_W = state.p_W + NUDGE_M * np.array([math.cos(theta), math.sin(theta), 0.0])
    return State(p_W, state.v_W, state.q_WB, state.w_B)


Flight = tuple[int, "str | None"]  # periods flown, divergence message


# sampled references kept per process (most recently used first), up to this many bytes
REFERENCE_CACHE_BYTES = 256 * 2**20
_REFERENCES: OrderedDict[tuple, tuple[Any, dict[str, Vec]]] = OrderedDict()


def _reference(
    task_name: str,
    duration_s: float | None,
    nt02_attitude: str,
    step_shift_s: float,
    policy: str,
    control_hz: float,
    smooth_wn_rad_s: float,
    derivative_filter_hz: float,
) -> tuple[Any, dict[str, Vec]]:
    """The task and its reference sampled on the control grid, kept for the next runs of this
    process that fly the same reference (a campaign flies each under several controllers,
    gains and plants, and sampling costs about a sixth of a 60-s flight at 1 kHz).  The
    arrays are read-only: they are shared."""
    source = Path(task_name)
    content = (  # a waypoint file is keyed by what it holds: it may change between runs
        hashlib.sha256(source.read_bytes()).hexdigest()
        if source.suffix.lower() in (".csv", ".toml") and source.is_file()
        else ""
    )
    key = (task_name, content, duration_s, nt02_attitude, step_shift_s, policy, control_hz,
           smooth_wn_rad_s, derivative_filter_hz)  # fmt: skip
    hit = _REFERENCES.get(key)
    if hit is not None:
        _REFERENCES.move_to_end(key, last=False)
        return hit
    task = shift_steps(make_task(task_name, duration_s, nt02_attitude), step_shift_s)
    dt = 1.0 / control_hz
    n = int(round(task.duration_s * control_hz))
    sampler = ReferenceSampler(task, policy, dt, smooth_wn_rad_s, derivative_filter_hz)
    table = sampler.sample(np.arange(n) * dt)
    for arr in table.values():
        arr.flags.writeable = False
    _REFERENCES[key] = (task, table)
    _REFERENCES.move_to_end(key, last=False)
    size = lambda entry: sum(a.nbytes for a in entry[1].values())  # noqa: E731
    while (
        len(_REFERENCES) > 1 and sum(size(e) for e in _REFERENCES.values()) > REFERENCE_CACHE_BYTES
    ):
        _REFERENCES.popitem(last=True)
    return task, table


def _loop_shape(cfg: RunConfig, log: dict[str, Vec]) -> tuple[int, float, int, int, int]:
    """(periods, control period, physics steps per period, measurement delay, command delay):
    the delays in whole control periods; the controller sees the sample taken ``d_meas``
    periods ago, the rotors get the command given ``d_cmd`` periods ago."""
    sub = int(round(cfg.physics_hz / cfg.control_hz))
    d_meas, d_cmd = cfg.delay_periods("delay_ms"), cfg.delay_periods("command_delay_ms")
    return len(log["p"]), 1.0 / cfg.control_hz, sub, d_meas, d_cmd


def _fly_python(
    cfg: RunConfig,
    sim: Simulator,
    controller: Any,
    table: dict[str, Vec],
    noise: MeasurementNoise | None,
    log: dict[str, Vec],
    progress: Callable[[float], None] | None,
    watch: _LossWatch | None = None,
) -> Flight:
    """The loop in Python: the reference (the Pinocchio engine), and every option."""
    n, dt, sub, d_meas, d_cmd = _loop_shape(cfg, log)
    samples: deque[State] = deque(maxlen=d_meas + 1)
    commands: deque[Vec] = deque([sim.motors_command0()] * d_cmd, maxlen=d_cmd + 1)
    px4 = _Px4Path(cfg, sim.vehicle, sim) if cfg.setpoint == "attitude" else None
    if watch is not None:
        watch.px4 = px4  # on the attitude path the stack judges PX4's ESC telemetry
    diverged: str | None = None
    k = 0
    for k in range(n):
        t = k * dt
        state = sim.state
        log["p"][k], log["v"][k], log["q"][k], log["w"][k] = (
            state.p_W,
            state.v_W,
            state.q_WB,
            state.w_B,
        )
        samples.append(noise.apply(state) if noise else state)
        ref_k = reference_row(table, k)
        flying = controller
        if watch is not None:
            ref_k, flying = watch.step(k, t, samples[0], controller, ref_k)
        u = flying.update(t, samples[0], ref_k)
        log["u"][k] = u
        commands.append(px4.setpoint(flying, u, ref_k) if px4 is not None else u)
        # NaN in the state reaches u through every controller, so u is checked every cycle and
        # the full state and the error bound every tenth.
        if not math.isfinite(float(u.sum())) or k % 10 == 0:
            diverged = _divergence(state, u, ref_k.p_W, cfg.divergence_bound_m, t)
            if diverged:
                break
        if px4 is not None:
            px4.fly(commands[0], sub)
        else:
            u_rotors = commands[0]
            if watch is not None:
                watch.acted(k, u_rotors, dt)
            for _ in range(sub):
                sim.step(u_rotors)
        if progress is not None and k % 1000 == 0:
            progress(t)
    return k + 1, diverged


ROTOR_LOSS = ("none", "detect", "fly-on")


class _LossWatch:
    """The stack's side of a rotor loss in the Python loop: the residual detector
    (:class:`~flightstack.fault.ResidualDetector`) on what the controller sees, with its
    measurement delay, and the commands the rotors were getting; on the attitude path, where
    PX4's allocator chooses the commands, the ESC detector on the ESC reports PX4 streams to a
    companion (10 Hz); with ``fly-on``, after the detection,
    :class:`~flightstack.control.rotor_loss.RotorLossController` on the rotors left and the
    reference that holds, then lands (on the attitude path through PX4's attitude interface,
    PX4 having removed the motor itself: CA_FAILURE_MODE 1)."""

    def __init__(self, cfg: RunConfig, vehicle: VehicleModel, sim: Simulator) -> None:
        from flightstack.fault import (
            ESC_STATUS_ATTITUDE_HZ,
            EscDetector,
            ResidualDetector,
            hover_share_u,
        )

        u_max = np.array([r.max_u_hz2 for r in vehicle.rotors]) if cfg.saturate else None
        self.cfg, self.vehicle, self.sim = cfg, vehicle, sim
        self.g = sim.config.g_m_s2
        self.touch: tuple[float, float] | None = None  # the first touchdown after detection
        self.det = ResidualDetector(vehicle, self.g, lag=cfg.motor_lag, u_max=u_max)
        self.esc = EscDetector(vehicle.n_rotors, hover_share_u(vehicle, self.g))
        self.px4: Any = None  # the attitude path's _Px4Path (set by the loop)
        self.esc_every = max(1, int(round(cfg.control_hz / ESC_STATUS_ATTITUDE_HZ)))
        self.d_meas = cfg.delay_periods()
        self.acted_u: deque[tuple[int, Vec]] = deque(maxlen=self.d_meas + 3)
        self.failed_at = min((f.t_s for f in cfg.failures()), default=None)
        self.known_at: float | None = None  # when the stack knew (the sample's delay later)
        self.flyer: Any = None
        self.plan: Any = None  # flightstack.control.rotor_loss.LandingPlan
        self.refused: str | None = None

    def acted(self, k: int, u_cmd: Vec, dt: float) -> None:
        """The command the rotors get over period ``k`` (through the modelled lag)."""
        self.acted_u.append((k, self.det.applied(u_cmd, dt)))

    def step(self, k: int, t: float, seen: State, controller: Any, ref: Any) -> tuple[Any, Any]:
        """Judge the sample seen at ``k`` (taken at ``k - d_meas``) against the command that
        acted over the period before it was taken; the reference and the controller to fly."""
        taken = k - self.d_meas
        u_prev = next((u for j, u in self.acted_u if j == taken - 1), None)
        d = None
        if self.px4 is not None:
            if k % self.esc_every == 0 and self.esc.detection is None:
                r = self.px4.esc_reports()
                d = self.esc.report(t, r.rpm, r.online, None)
        elif u_prev is not None and self.det.detection is None:
            t_taken = t - self.d_meas / self.cfg.control_hz
            d = self.det.update(t_taken, seen.p_W, seen.v_W, seen.q_WB, seen.w_B, u_prev)
        if d is not None and self.known_at is None:
            self.known_at = t
            if self.cfg.rotor_loss == "fly-on":
                self._take_over(d.rotor, t, seen)
        if self.flyer is None:
            return ref, controller
        td = self.sim.touchdown_t_s
        if (
            self.touch is None
            and td is not None
            and self.known_at is not None
            and td > self.known_at
        ):
            self.touch = (float(td), float(self.sim.touchdown_speed_m_s or 0.0))
        return self.plan.reference(t), self.flyer

    def _take_over(self, rotor: int, t: float, seen: State) -> None:
        from flightstack.control.rotor_loss import LandingPlan, RotorLossController

        try:
            self.flyer = RotorLossController(self.vehicle, (rotor,), 1.0 / self.cfg.control_hz,
                                             self.g)  # fmt: skip
        except ValueError as exc:  # the others cannot hover: the controller flies on as it was
            self.refused = str(exc)
            return
        self.plan = LandingPlan(t, seen.p_W, seen.v_W)
        self.flyer.reset(t, seen, self.plan.reference(t))

    def summary(self, log: dict[str, Vec], t: Vec) -> dict[str, Any]:
        d = self.det.detection if self.px4 is None else self.esc.detection
        out: dict[str, Any] = {
            "mode": self.cfg.rotor_loss,
            "failed_at_s": self.failed_at,
            "detected": None if d is None else {"rotor": d.rotor + 1, "t_s": round(d.t_s, 4),
                                                 "share": round(d.share, 3)},
            # from the failure to when the stack knew it (with the measurement delay)
            "delay_s": None if self.known_at is None or self.failed_at is None
            else round(self.known_at - self.failed_at, 4),
            "peak_isolation": round(self.det.peak_isolation, 3),
        }  # fmt: skip
        if self.flyer is not None and self.plan is not None:
            plan = self.plan
            # the error from the reference flown, braking and holding
            hold = (t >= plan.t0_s) & (t < plan.descent_at_s)
            refs = np.array([plan.reference(float(x)).p_W for x in t[hold]]).reshape(-1, 3)
            dev = np.linalg.norm(log["p"][: len(t)][hold] - refs, axis=1)
            td = self.touch
            out.update({
                "speed_at_detection_m_s": round(float(np.linalg.norm(plan.v0)), 3),
                "hold_error_max_m": round(float(dev.max()), 4) if dev.size else None,
                "hold_error_end_m": round(float(dev[-1]), 4) if dev.size else None,
                "hover_tilt_deg": round(self.flyer.tilt_deg, 2),
                # the first touchdown after the detection: the landing, or a fall before it
                "touchdown_t_s": round(td[0], 3) if td else None,
                "touchdown_speed_m_s": round(td[1], 3) if td else None,
                "fell": bool(td and td[0] < plan.descent_at_s),
            })  # fmt: skip
        if self.px4 is not None:  # what PX4 did: the motors it removed from its allocation
            out["px4_removed"] = [
                {"t_s": t_s, "motors": [i + 1 for i in range(self.vehicle.n_rotors) if m >> i & 1]}
                for t_s, m in self.px4.removed
            ]
        if self.refused:
            out["refused"] = self.refused
        return out


CHUNK = 1000  # control periods per call of the compiled loop (progress, Ctrl-C between)


def _fly_compiled(
    cfg: RunConfig,
    sim: Simulator,
    controller: Any,
    table: dict[str, Vec],
    noise: MeasurementNoise | None,
    log: dict[str, Vec],
    progress: Callable[[float], None] | None,
) -> Flight:
    """The same loop as one compiled kernel (:func:`flightstack.runtime.kernels.fly_chunk`),
    on the controller's own state arrays; the controller object is left where the flight
    left its states."""
    from flightstack.runtime import kernels as lk

    n, dt, sub, d_meas, d_cmd = _loop_shape(cfg, log)
    draws = np.zeros((1, 1))
    if noise is not None:  # the draws the Python loop takes, in its order: row k + 1 for k
        draws = np.vstack([np.zeros((1, 12)), noise.rng.standard_normal((n, 12)) * noise.std])
    wind = np.zeros((1, 3))
    if sim.wind is not None:  # the wind does not depend on the state: drawn ahead, in order
        wind = sim.wind.steps(n * sub)
    pk = sim.kernel_args  # the compiled engine's own arrays (flags[5] kept in place)
    pk["flags"][5] = sim.on_ground
    plant = tuple(pk[key] for key in ("motors", "A", "aero", "torque_B", "body", "J", "J_inv"))
    plant = (*plant, pk["g_W"], pk["flags"])
    ref = tuple(
        np.ascontiguousarray(table[key]) for key in ("p", "v", "a", "j", "q", "w", "w_dot", "s")
    )
    kind, hc, hc_state, gc, fc = _controller_pack(controller, table, n)
    c = controller
    bounded = getattr(c, "bounded", None)
    common = (
        float(c.m), float(c.g), np.ascontiguousarray(c.J, dtype=float), c._A_f, c._A_tau,
        bounded is not None, c._u_max, float(dt),
    )  # fmt: skip
    M = np.zeros((n, 13))
    logs = (log["p"], log["v"], log["q"], log["w"], log["u"], M)
    x = np.concatenate([sim.q, sim.v])
    speed = np.array(sim.motors.speed_hz, dtype=float)
    cmd0 = np.array(sim.motors_command0(), dtype=float)
    status = np.zeros(2, dtype=np.int64)
    counts = np.zeros(3)
    k = 0
    while k < n:
        k = lk.fly_chunk(
            k, min(n, k + CHUNK), sub, kind, x, speed, plant, wind, ref, draws, d_meas, d_cmd,
            cmd0, hc, hc_state, gc, fc, common, logs, float(cfg.divergence_bound_m), status,
            counts,
        )  # fmt: skip
        if status[0] != lk.OK:
            break
        if progress is not None:
            progress((k - 1) * dt)
    sim.q, sim.v = x[:7].copy(), x[7:].copy()
    sim.on_ground = bool(pk["flags"][5])
    sim.motors.speed_hz = speed
    if kind == lk.HC:
        c.f_c = float(hc_state[0])
        c._has_filt = bool(hc_state[1])
        if counts[1] and not c.floor_hits:
            from flightstack.control.hc import log as hc_log

            hc_log.warning(
                "%s: f_c floor %.3g N active (f_c would be %.3g N)", c.name, c.f_c_floor_n,
                counts[2],
            )  # fmt: skip
        c.floor_hits += int(counts[1])
    diverged = None
    if status[0] != lk.OK:
        kd = int(status[1])
        state = State(log["p"][kd], log["v"][kd], log["q"][kd], log["w"][kd])
        diverged = _divergence(state, log["u"][kd], table["p"][kd], cfg.divergence_bound_m, kd * dt)
        return kd + 1, diverged
    return k, None


def _controller_pack(controller: Any, table: dict[str, Vec], n: int) -> tuple:
    """The compiled loop's view of a controller: (kind, hc, hc_state, gc, fc) with the
    controller's own state arrays (advanced in place) and dummies for the other kinds."""
    from flightstack.control.fc import FlatnessController
    from flightstack.control.gc import GeometricController
    from flightstack.control.hc import HierarchicalController
    from flightstack.control.kernels import W_D_DOT_CODES, fc_attitude_error
    from flightstack.runtime import kernels as lk

    z3, one = np.zeros(3), np.zeros(1)
    hc = (
        one, one, z3, one, z3, one, np.zeros((1, 6)), np.zeros((3, 1)), 0, 1.0, 1.0, 0.0, False,
    )  # fmt: skip
    hc_state = np.zeros(2)
    gc = (np.zeros((6, 3)), z3.copy(), z3.copy())
    fc = (np.zeros((1, 6, 12)), np.zeros(1, dtype=np.int64))
    c = controller
    if isinstance(c, HierarchicalController):
        hc = (
            c._prm, c._qd_arr, c._xi_arr, c._out, c._filt, c._J, c._B, c._F,
            W_D_DOT_CODES[c.options.w_d_dot], float(c.options.w_d_dot_tau_s), float(c._alpha),
            float(c.f_c_floor_n), bool(c.use_integral),
        )  # fmt: skip
        hc_state[:] = (c.f_c, c._has_filt)
        return lk.HC, hc, hc_state, gc, fc
    if isinstance(c, GeometricController):
        return lk.GC, hc, hc_state, (c._k, c.int_e_p, c.int_e_a), fc
    if isinstance(c, FlatnessController):
        if not c.schedule:
            return lk.FC, hc, hc_state, gc, (c.K[None].copy(), np.zeros(n, dtype=np.int64))
        # the scheduled gain depends on the reference attitude alone: chosen ahead, row by
        # row, by the controller's own rule
        gains, index, last = [], np.zeros(n, dtype=np.int64), None
        for k in range(n):
            K = c._gain(fc_attitude_error(table["q"][k], table["q"][k])[1])
            if K is not last:
                gains.append(K)
                last = K
            index[k] = len(gains) - 1
        return lk.FC, hc, hc_state, gc, (np.ascontiguousarray(np.array(gains)), index)
    raise RunError(f"no compiled loop for {type(c).__name__}")


def _divergence(state: State, u: Vec, p_r: Vec, bound_m: float, t: float) -> str | None:
    if not state.is_finite():
        return f"non-finite vehicle state at t = {t:.3f} s"
    if not math.isfinite(float(u.sum())):
        return f"non-finite rotor command at t = {t:.3f} s"
    e = state.p_W - p_r
    err = math.sqrt(float(e @ e))
    if err > bound_m:
        return (
            f"position error {err:.2f} m exceeds the divergence bound {bound_m} m at t = {t:.3f} s"
        )
    return None


class _Px4Path:
    """The controller flies through PX4's offboard interface: its output becomes an attitude
    setpoint (:mod:`flightstack.runtime.setpoints`) that PX4's inner loop
    (:mod:`mavlink_bridge.px4.inner_loop`, HR01-tuned gains) turns into rotor commands at
    ``inner_hz`` between the physics steps, as the simulated vehicle does."""

    def __init__(self, cfg: RunConfig, vehicle: VehicleModel, sim: Simulator) -> None:
        from flightstack.runtime.setpoints import AttitudePath
        from mavlink_bridge.px4.airframe import airframe_values
        from mavlink_bridge.px4.inner_loop import InnerLoop, tuned_gains

        values = airframe_values(vehicle)
        att, rate = tuned_gains(values, vehicle.inertia_kg_m2)
        self.loop = InnerLoop(values, vehicle.max_speed_hz, att, rate)
        self.path = AttitudePath(vehicle, sim.allocation)
        self.sim = sim
        self.every = int(round(cfg.physics_hz / cfg.inner_hz))
        self.dt = 1.0 / cfg.inner_hz
        self._i = 0
        # PX4's motor-failure detector on the ESCs' currents and CA_FAILURE_MODE 1, as
        # px4-params writes it (mavlink_bridge.px4.failure_detector): a rotor that stops is
        # removed from the allocation, as the simulated vehicle's PX4 does
        from mavlink_bridge.px4.failure_detector import MotorFailureDetector
        from mavlink_bridge.px4.telemetry import Battery

        self.detector = MotorFailureDetector(vehicle.n_rotors)
        self._battery = Battery()
        self._c_tau = np.array([r.torque_coeff_nm_per_hz2 for r in vehicle.rotors])
        self.removed: list[tuple[float, int]] = []  # (t_s, mask) each time the allocation changed

    def setpoint(self, controller: Any, u: Vec, ref: Any) -> Any:
        return self.path.setpoint(controller, u, ref)

    def fly(self, sp: Any, sub: int) -> None:
        from dynamics.frames import flu_to_frd, q_enu_flu_to_ned_frd

        if not isinstance(sp, np.ndarray):  # the start-up command of a delay line is a u
            self.loop.set_attitude(sp.q_ned_frd, sp.thrust_body, sp.yaw_rate_ned or 0.0)
        if self.sim.kernel_args and not self.sim.failures.any:  # the period in one kernel call
            self.loop.fly(self.sim, sub, self._i, self.every, self.dt)
            self._i += sub
            return
        for _ in range(sub):
            if self._i % self.every == 0:
                s = self.sim.state
                self.loop.update(
                    q_enu_flu_to_ned_frd(s.q_WB), flu_to_frd(s.w_B), self.dt, self.sim.on_ground
                )
            self._i += 1
            self.sim.step(self.loop.u_hold)
        self._motor_failures()

    def esc_reports(self) -> Any:
        """What the ESCs report now (mavlink_bridge.px4.esc's model, a full battery)."""
        from mavlink_bridge.px4.esc import esc_reports

        b = self._battery
        return esc_reports(self.sim.rotor_speed_hz(), self._c_tau, b.voltage_v, b.efficiency)

    def _motor_failures(self) -> None:
        from mavlink_bridge.px4.failure_detector import handle_failures

        r = self.esc_reports()
        new = handle_failures(
            self.detector, self.loop.alloc, 1, self.sim.t_s, True, r.online, r.current_a,
            self.loop.last_x,
        )  # fmt: skip
        if new is not None:
            self.removed.append((round(self.sim.t_s, 4), new))


def physics_nt03(controller: str = "hc", rate_hz: float = 100.0, aero: bool = True) -> RunConfig:
    """NT03 as the simulated vehicle flies it (thesis section 4.4): ``physics`` gains, control at
    ``rate_hz``, 1 kHz physics, motor lag and speed saturation, the rotor aerodynamics (ground
    contact comes with NT03)."""
    return RunConfig(
        aero=aero,
        controller=controller,
        task="nt03",
        gains="physics",
        control_hz=rate_hz,
        physics_hz=1000.0,
        saturate=True,
        motor_lag=True,
    )
