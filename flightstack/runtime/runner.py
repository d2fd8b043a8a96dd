"""In-process closed loop: plant + controller + noise, disturbances and mismatch.

The plant steps at ``physics_hz`` and the controller runs at ``control_hz`` (an integer
divisor), holding its rotor command in between.  The default is the thesis' numerical
validation: 1 kHz both, ideal actuators, no ground.  KPIs are computed on the true state at
the control instants.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation
from dynamics.disturbances import ConstantWrench, PlantMismatch
from dynamics.motors import MotorConfig
from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.simulator import Simulator, SimulatorConfig
from dynamics.state import State
from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle
from dynamics.wind import WindConfig
from flightstack.control import CONTROLLERS, make_controller
from flightstack.control.gains import fit_for_lag, lag_time_constant_s, load_gains
from flightstack.kpi import Kpis, compute_kpis
from flightstack.tasks import REFERENCE_POLICIES, ReferenceSampler, Task, make_task, reference_row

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
    # the plant's engine: "pinocchio" (pin.aba, pin.integrate; the reference) or "compiled"
    # (the same equations and integrator as Numba kernels, dynamics.kernels)
    engine: str = "pinocchio"

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise RunError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.reference_derivatives not in REFERENCE_POLICIES:
            raise RunError(f"reference_derivatives must be one of {REFERENCE_POLICIES}")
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
        if self.engine not in ("pinocchio", "compiled"):
            raise RunError(f"engine must be pinocchio or compiled, got {self.engine!r}")
        if self.setpoint not in ("motors", "attitude"):
            raise RunError(f"setpoint must be motors or attitude, got {self.setpoint!r}")
        if self.setpoint == "attitude":
            ratio = self.physics_hz / self.inner_hz
            if self.inner_hz > self.physics_hz or abs(ratio - round(ratio)) > 1e-9:
                raise RunError(
                    f"inner_hz ({self.inner_hz:g}) must divide physics_hz ({self.physics_hz:g})"
                )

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

    def write_csv(self, path: str | Path) -> None:
        """All time series as CSV with unit-bearing column names."""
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
        data = np.hstack(
            [cols["t_s"], *(cols[k] for k in ("p", "v", "q", "w", "p_ref", "q_ref")), self.u_hz2]
        )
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
    )
    # the turbulence draws from its own stream, apart from the measurement noise's
    rng = np.random.default_rng([cfg.seed, 2])
    return Simulator(vehicle, sim_cfg, allocation, rng)


def build_controller(cfg: RunConfig, vehicle: VehicleModel, allocation: Allocation | None = None):
    """The controller of ``cfg``, sharing ``allocation`` with the plant when given."""
    gains = load_gains(cfg.gains)
    if cfg.protected:  # gains fit for the URDF's motor lag, whether or not this run models it
        gains = fit_for_lag(gains, lag_time_constant_s(vehicle, cfg.control_hz))
    dt = 1.0 / cfg.control_hz
    opts: dict[str, Any] = {"protection": cfg.protected}
    if cfg.controller.startswith("hc"):
        opts["w_d_dot"] = cfg.w_d_dot
    if cfg.controller == "fc":
        opts["schedule"] = cfg.fc_schedule
    return make_controller(cfg.controller, vehicle, gains, dt, allocation, **opts)


def run_closed_loop(
    cfg: RunConfig,
    vehicle: VehicleModel | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Fly ``cfg``; a diverging run stops early and is returned with ``diverged`` set."""
    vehicle = vehicle or load_vehicle(cfg.urdf or default_urdf_path())
    task = make_task(cfg.task, cfg.duration_s, cfg.nt02_attitude)
    dt = 1.0 / cfg.control_hz
    n = int(round(task.duration_s * cfg.control_hz))
    sampler = ReferenceSampler(task, cfg.reference_derivatives, dt, cfg.smooth_wn_rad_s)
    t_grid = np.arange(n) * dt
    table = sampler.sample(t_grid)
    sim = build_plant(cfg, vehicle, task)
    controller = build_controller(cfg, vehicle, sim.allocation)  # one allocation per run
    noise = MeasurementNoise(NoiseConfig(), np.random.default_rng(cfg.seed)) if cfg.noise else None
    sub = int(round(cfg.physics_hz / cfg.control_hz))
    sim.reset(
        task.initial_state,
        u_hz2=None
        if task.ground_start
        else sim.allocation.hover_u(vehicle.mass_kg, sim.config.g_m_s2),
    )
    log = {
        k: np.zeros((n, m))
        for k, m in (("p", 3), ("v", 3), ("q", 4), ("w", 3), ("u", vehicle.n_rotors))
    }
    diverged: str | None = None
    wall0 = time.perf_counter()
    state = sim.state
    controller.reset(0.0, noise.apply(state) if noise else state, reference_row(table, 0))
    k = 0
    # transport delays in whole control periods: the controller sees the sample taken
    # ``d_meas`` periods ago; the rotors get the command given ``d_cmd`` periods ago
    d_meas, d_cmd = cfg.delay_periods("delay_ms"), cfg.delay_periods("command_delay_ms")
    samples: deque[State] = deque(maxlen=d_meas + 1)
    commands: deque[Vec] = deque([sim.motors_command0()] * d_cmd, maxlen=d_cmd + 1)
    px4 = _Px4Path(cfg, vehicle, sim) if cfg.setpoint == "attitude" else None
    for k in range(n):
        state = sim.state
        log["p"][k], log["v"][k], log["q"][k], log["w"][k] = (
            state.p_W,
            state.v_W,
            state.q_WB,
            state.w_B,
        )
        samples.append(noise.apply(state) if noise else state)
        ref_k = reference_row(table, k)
        u = controller.update(t_grid[k], samples[0], ref_k)
        log["u"][k] = u
        commands.append(px4.setpoint(controller, u, ref_k) if px4 is not None else u)
        # NaN in the state reaches u through every controller, so u is checked every cycle and
        # the full state and the error bound every tenth.
        if not math.isfinite(float(u.sum())) or k % 10 == 0:
            diverged = _divergence(state, u, table["p"][k], cfg.divergence_bound_m, t_grid[k])
            if diverged:
                break
        if px4 is not None:
            px4.fly(commands[0], sub)
        else:
            u_rotors = commands[0]
            for _ in range(sub):
                sim.step(u_rotors)
        if progress is not None and k % 1000 == 0:
            progress(t_grid[k])
    wall = time.perf_counter() - wall0
    m = k + 1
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
        table["p"][:m],
        table["q"][:m],
        log["u"][:m],
        u_max,
        kpi,
        diverged,
        wall,
    )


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
        self._u = np.zeros(vehicle.n_rotors)

    def setpoint(self, controller: Any, u: Vec, ref: Any) -> Any:
        return self.path.setpoint(controller, u, ref)

    def fly(self, sp: Any, sub: int) -> None:
        from dynamics.frames import flu_to_frd, q_enu_flu_to_ned_frd

        if not isinstance(sp, np.ndarray):  # the start-up command of a delay line is a u
            self.loop.set_attitude(sp.q_ned_frd, sp.thrust_body)
        for _ in range(sub):
            if self._i % self.every == 0:
                s = self.sim.state
                self._u = self.loop.update(
                    q_enu_flu_to_ned_frd(s.q_WB), flu_to_frd(s.w_B), self.dt, self.sim.on_ground
                )
            self._i += 1
            self.sim.step(self._u)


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
