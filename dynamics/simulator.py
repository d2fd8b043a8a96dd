"""The plant: rigid body + actuators + disturbances + ground, stepped at a fixed ``dt``.

Ground contact (when enabled) is a unilateral constraint on the body origin at ``z = 0``:
while the vehicle rests there it stays at rest until the rotors' world-vertical force
exceeds its weight, and on touchdown its velocity is zeroed (an inelastic landing whose
impact speed is recorded in :attr:`Simulator.touchdown_speed_m_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from dynamics.aero import RotorAero
from dynamics.allocation import Allocation, shared_allocation
from dynamics.disturbances import ConstantWrench, PlantMismatch
from dynamics.failures import RotorFailure, RotorFailures
from dynamics.frames import quat_to_rot, wxyz_to_xyzw
from dynamics.integrate import INTEGRATORS, stepper
from dynamics.motors import MotorConfig, Motors
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2, RigidBody
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from dynamics.wind import Wind, WindConfig

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

ENGINES = ("pinocchio", "compiled")


@dataclass(frozen=True)
class SimulatorConfig:
    """Plant options.

    Attributes
    ----------
    dt_s : float
        Physics step [s] (default 1 ms).
    integrator : str
        ``"rk4"`` (Runge-Kutta-Munthe-Kaas, default) or ``"semi_implicit"``.
    g_m_s2 : float
        Gravity [m/s^2].
    motors : MotorConfig
        Motor lag and saturation switches (both off: the thesis' ideal actuators).
    mismatch : PlantMismatch
        Mass and inertia scale factors of the plant.
    disturbance : ConstantWrench
        Constant world force and body torque.
    ground : bool
        Ground contact at ``z = 0``.
    aero : bool
        The motor model's rotor aerodynamics (:mod:`dynamics.aero`): thrust loss with axial
        airspeed, rotor drag, rolling moment.  Off: the ideal allocation ``A u``.
    wind : WindConfig
        Mean wind and Dryden turbulence (:mod:`dynamics.wind`); it acts through ``aero``.
    engine : str
        ``"pinocchio"`` (default, the reference: ``pin.aba`` and ``pin.integrate``) or
        ``"compiled"`` (the same equations and integrator in :mod:`dynamics.kernels`).
    rotor_failures : tuple of RotorFailure
        Rotors that fail during the run (:mod:`dynamics.failures`); with any, the plant steps
        one physics step at a time, so that each failure begins at its step.
    """

    dt_s: float = 1e-3
    integrator: str = "rk4"
    g_m_s2: float = STANDARD_GRAVITY_M_S2
    motors: MotorConfig = field(default_factory=MotorConfig)
    mismatch: PlantMismatch = field(default_factory=PlantMismatch)
    disturbance: ConstantWrench = field(default_factory=ConstantWrench)
    ground: bool = False
    aero: bool = False
    wind: WindConfig = field(default_factory=WindConfig)
    engine: str = "pinocchio"
    rotor_failures: tuple[RotorFailure, ...] = ()

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.wind.active and not self.aero:
            raise ValueError(
                "wind acts on the vehicle only through the rotor aerodynamics: turn aero on"
            )
        if not (math.isfinite(self.dt_s) and 0.0 < self.dt_s <= 0.1):
            raise ValueError(f"dt_s must be in (0, 0.1] s, got {self.dt_s!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not (math.isfinite(self.g_m_s2) and self.g_m_s2 >= 0.0):
            raise ValueError(f"g_m_s2 must be a non-negative number, got {self.g_m_s2!r}")


class Simulator:
    """Fixed-step plant of one vehicle.

    Examples
    --------
    >>> from dynamics.vehicle import load_vehicle, default_urdf_path
    >>> sim = Simulator(load_vehicle(default_urdf_path()))
    >>> sim.reset(State.at_rest([0.0, 0.0, 1.0]))
    >>> u = sim.allocation.hover_u(sim.vehicle.mass_kg, 9.81)
    >>> for _ in range(1000):
    ...     sim.step(u)
    >>> abs(sim.state.p_W[2] - 1.0) < 1e-9
    True
    """

    def __init__(
        self,
        vehicle: VehicleModel,
        config: SimulatorConfig | None = None,
        allocation: Allocation | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.config = config or SimulatorConfig()
        self.vehicle = vehicle
        self.allocation = shared_allocation(vehicle, allocation)
        mm = self.config.mismatch
        self.plant_vehicle = vehicle.scaled(mm.mass_scale, mm.inertia_scale)
        dist = self.config.disturbance
        self._force_W = np.array(dist.force_W_n)
        self._torque_B = np.array(dist.torque_B_nm)
        self._has_torque = bool(np.any(self._torque_B))
        self.body = RigidBody(self.plant_vehicle, self.config.g_m_s2, self._force_W)
        self.motors = Motors(vehicle, self.config.motors, self.config.dt_s)
        self._step = stepper(self.config.integrator)
        self._A = self.allocation.A
        self._wrench = np.zeros(6)
        self._model, self._data = self.body.model, self.body.data
        self.aero = RotorAero(vehicle) if self.config.aero else None
        self._kernel: Any = None
        self.kernel_args: dict[str, Vec] = {}
        if self.config.engine == "compiled":
            from dynamics.kernels import plant_step

            self._kernel = plant_step
            # the packed arrays of plant_step, built once (the compiled loop uses them too)
            self.kernel_args = self.kernel_arrays()
        self.wind = (
            Wind(self.config.wind, self.config.dt_s, rng or np.random.default_rng(0))
            if self.config.wind.active
            else None
        )
        self.wind_W = np.zeros(3)
        self.t_s = 0.0
        self.q = pin.neutral(self._model)
        self.v = np.zeros(6)
        self.on_ground = False
        self.touchdown_speed_m_s: float | None = None
        self.touchdown_t_s: float | None = None
        self.u_applied_hz2 = np.zeros(vehicle.n_rotors)
        self._stepped = False
        self.failures = RotorFailures(vehicle.n_rotors, tuple(self.config.rotor_failures))
        self._aero0 = (
            None
            if self.aero is None
            else (self.aero._c_f, self.aero._c_tau, self.aero.c_drag, self.aero.c_roll)  # noqa: SLF001
        )
        self._kernel_aero0 = self.kernel_args["aero"].copy() if self.kernel_args else None

    # --- rotor failures ---------------------------------------------------------------------

    def inject(self, failure: RotorFailure) -> None:
        """``failure`` happens now (its ``t_s`` is not looked at): MAVLink's
        MAV_CMD_INJECT_FAILURE, or a planned one at its time."""
        if failure.rotor >= self.vehicle.n_rotors:
            raise ValueError(
                f"no rotor {failure.rotor + 1}: the vehicle has rotors 1 to {self.vehicle.n_rotors}"
            )
        i = failure.rotor
        self.failures.begin(failure, self.t_s, float(self.rotor_speed_hz()[i]))
        self._rescale()

    def rotor_speed_hz(self) -> Vec:
        """Each rotor's speed [rev/s] (signed as ``u = |w| w``): the motor model's, or with ideal
        motors that of the command last applied (the reset speed before the first step)."""
        m = self.config.motors
        if m.lag or m.saturate or not self._stepped:
            return np.array(self.motors.speed_hz, dtype=float)
        u = np.asarray(self.u_applied_hz2, dtype=float)
        return np.sign(u) * np.sqrt(np.abs(u))

    def clear_failures(self, rotor: int | None = None) -> None:
        """The rotor (every rotor with ``None``) works again."""
        self.failures.clear(rotor)
        self._rescale()

    def _rescale(self) -> None:
        """The effectiveness of the rotors with the thrust share each has left."""
        eff = self.failures.efficiency()
        self._A = self.allocation.A * eff  # a new array: the allocation is shared
        if self.aero is not None and self._aero0 is not None:
            a = self.aero
            a._c_f, a._c_tau, a.c_drag, a.c_roll = (c * eff for c in self._aero0)  # noqa: SLF001
        if self.kernel_args:
            self.kernel_args["A"] = np.ascontiguousarray(self._A)
            if self._kernel_aero0 is not None:
                aero = self._kernel_aero0.copy()
                aero[:, 6:10] *= eff[:, None]  # c_f, c_tau, c_drag, c_roll
                self.kernel_args["aero"] = aero

    def _failed_command(self, u_cmd_hz2: Vec) -> Vec:
        """Begin the failures that are due, then what reaches the motors of ``u_cmd_hz2``."""
        for f in self.failures.due(self.t_s):
            self.inject(f)
        return self.failures.command(u_cmd_hz2)

    # --- state in and out -----------------------------------------------------------------

    def reset(self, state: State, t_s: float = 0.0, u_hz2: Vec | None = None) -> None:
        """Place the vehicle at ``state`` at time ``t_s``; rotors spin at ``u_hz2`` (default 0)."""
        if not state.is_finite():
            raise ValueError("initial state has non-finite values")
        q_WB = np.asarray(state.q_WB, dtype=float)
        q_WB = q_WB / np.linalg.norm(q_WB)
        R = quat_to_rot(q_WB)
        self.q = np.concatenate([state.p_W, wxyz_to_xyzw(q_WB)])
        self.v = np.concatenate([R.T @ state.v_W, state.w_B])
        self.t_s = float(t_s)
        self.on_ground = self.config.ground and state.p_W[2] <= 1e-9
        if self.on_ground:
            self.q[2] = 0.0
            self.v[:] = 0.0
        self.touchdown_speed_m_s = None
        self.touchdown_t_s = None
        n = self.vehicle.n_rotors
        self.motors.reset(np.zeros(n) if u_hz2 is None else np.asarray(u_hz2, dtype=float))
        self.u_applied_hz2 = np.zeros(n)
        self._stepped = False

    @property
    def state(self) -> State:
        """The true state in the controller's conventions."""
        q = self.q
        q_WB = np.array([q[6], q[3], q[4], q[5]])
        R = quat_to_rot(q_WB)
        return State(q[:3].copy(), R @ self.v[:3], q_WB, self.v[3:].copy())

    def kernel_arrays(self) -> dict[str, Vec]:
        """The packed arrays :func:`dynamics.kernels.plant_step` takes for this plant (its
        ``flags`` entry 5, "on the ground", is the caller's to keep current)."""
        from dynamics.aero import ZERO_THRUST_AIRSPEED_M_S
        from dynamics.kernels import INTEGRATOR_CODES

        pv, cfg, mot = self.plant_vehicle, self.config, self.motors
        J = np.array(pv.inertia_kg_m2, dtype=float)
        n = self.vehicle.n_rotors
        aero = np.zeros((n, 10))
        if self.aero is not None:
            a = self.aero
            aero = np.column_stack(
                [a.P, a.Z, a._c_f, a._c_tau, a.c_drag, a.c_roll]  # noqa: SLF001 - its own arrays
            )
        return {
            "motors": np.array([mot.max_speed_hz, mot._alpha_up, mot._alpha_down], dtype=float),
            "A": np.ascontiguousarray(self._A, dtype=float),
            "aero": np.ascontiguousarray(aero),
            "torque_B": np.array(self._torque_B, dtype=float),
            "body": np.array(
                [
                    cfg.dt_s,
                    float(pv.mass_kg),
                    float(pv.mass_kg) * cfg.g_m_s2,
                    float(self._force_W[2]),
                    ZERO_THRUST_AIRSPEED_M_S,
                ]
            ),
            "J": J,
            "J_inv": np.linalg.inv(J),
            "g_W": np.array(self._model.gravity.linear, dtype=float),
            "flags": np.array(
                [
                    cfg.motors.saturate,
                    cfg.motors.lag,
                    self.aero is not None,
                    self._has_torque,
                    cfg.ground,
                    False,
                    INTEGRATOR_CODES[cfg.integrator],
                ],
                dtype=float,
            ),
        }

    def motors_command0(self) -> Vec:
        """The command the rotors were left at by :meth:`reset` (what a delayed line holds)."""
        w = self.motors.speed_hz
        return np.abs(w) * w

    # --- stepping -------------------------------------------------------------------------

    def _accel(self, q: Vec, v: Vec) -> Vec:
        return pin.aba(self._model, self._data, q, v, self._wrench)

    def step(self, u_cmd_hz2: Vec) -> None:
        """Advance one ``dt_s`` with rotor commands ``u_cmd_hz2`` [Hz^2] held over the step."""
        if self.failures.any:
            u_cmd_hz2 = self._failed_command(u_cmd_hz2)
        self._stepped = True
        if self._kernel is not None:
            self._kernel_step(u_cmd_hz2)
            return
        u = self.motors.step(u_cmd_hz2)
        self.u_applied_hz2 = u
        if self.aero is None:
            wrench = self._A @ u
        else:  # held over the step, from the state at its start (as Gazebo applies it)
            if self.wind is not None:
                self.wind_W = self.wind.step()
            q = self.q
            R = quat_to_rot(np.array([q[6], q[3], q[4], q[5]]))
            wrench = self.aero.wrench(u, self.v[:3], self.v[3:], R.T @ self.wind_W)
        if self._has_torque:
            wrench[3:] += self._torque_B
        self._wrench = wrench
        dt = self.config.dt_s
        self.t_s += dt
        if self.on_ground and not self._lifts_off(wrench):
            return
        self.on_ground = False
        self.q, self.v = self._step(self.q, self.v, dt, self._accel, self.body.integrate)
        if self.config.ground and self.q[2] < 0.0:
            self._touch_down()

    def step_many(self, u_cmd_hz2: Vec, n: int) -> None:
        """``n`` :meth:`step` under one held command; with the compiled engine one kernel call
        (:func:`dynamics.kernels.plant_steps`), the same numbers as ``n`` steps."""
        if self._kernel is None or self.failures.any:
            for _ in range(n):
                self.step(u_cmd_hz2)
            return
        from dynamics.kernels import plant_steps

        k = self.kernel_args
        winds = self.winds(n)
        k["flags"][5] = self.on_ground
        speed = self.motors.speed_hz = np.array(self.motors.speed_hz, dtype=float)
        q, v, u, touch, at = plant_steps(
            n, self.q, self.v, np.asarray(u_cmd_hz2, dtype=float), speed, k["motors"], k["A"],
            k["aero"], winds, k["torque_B"], k["body"], k["J"], k["J_inv"], k["g_W"], k["flags"],
        )  # fmt: skip
        self.after_steps(q, v, u, touch, at, n)

    def winds(self, n: int) -> Vec:
        """The wind of the next ``n`` steps, one row each (one zero row without wind), for a
        kernel that runs them; the wind model advances."""
        if self.wind is None:
            return np.zeros((1, 3))
        winds = self.wind.steps(n)
        self.wind_W = winds[-1]
        return winds

    def after_steps(self, q: Vec, v: Vec, u: Vec, touch: float, at: int, n: int) -> None:
        """Take the result of a kernel that ran ``n`` compiled steps from this plant's
        ``kernel_args`` (``flags[5]`` kept current): the state, the last applied command, a
        touchdown (its speed, or -1, and the step it happened in) and the clock."""
        self.q, self.v, self.u_applied_hz2 = q, v, u
        self._stepped = True
        self.on_ground = bool(self.kernel_args["flags"][5])
        dt = self.config.dt_s
        if touch >= 0.0:
            self.touchdown_speed_m_s = touch
            self.touchdown_t_s = self.t_s + (at + 1) * dt
        for _ in range(n):  # the same sum as n steps
            self.t_s += dt

    def _kernel_step(self, u_cmd_hz2: Vec) -> None:
        """The compiled engine's step: everything of :meth:`step` in one kernel."""
        k = self.kernel_args
        if self.wind is not None:
            self.wind_W = self.wind.step()
        k["flags"][5] = self.on_ground
        u = np.empty(self.vehicle.n_rotors)
        speed = self.motors.speed_hz = np.array(self.motors.speed_hz, dtype=float)
        self.q, self.v, self.on_ground, touch = self._kernel(
            self.q, self.v, np.asarray(u_cmd_hz2, dtype=float), speed, u,
            k["motors"], k["A"], k["aero"], np.asarray(self.wind_W, dtype=float), k["torque_B"],
            k["body"], k["J"], k["J_inv"], k["g_W"], k["flags"],
        )  # fmt: skip
        self.u_applied_hz2 = u
        self.t_s += self.config.dt_s
        if touch >= 0.0:
            self.touchdown_speed_m_s = touch
            self.touchdown_t_s = self.t_s

    def _lifts_off(self, wrench: Vec) -> bool:
        q = self.q
        R = quat_to_rot(np.array([q[6], q[3], q[4], q[5]]))
        up_force = float(R[2] @ wrench[:3]) + self._force_W[2]
        return up_force > self.plant_vehicle.mass_kg * self.config.g_m_s2

    def _touch_down(self) -> None:
        q = self.q
        R = quat_to_rot(np.array([q[6], q[3], q[4], q[5]]))
        self.touchdown_speed_m_s = float(np.linalg.norm(R @ self.v[:3]))
        self.touchdown_t_s = self.t_s
        self.q[2] = 0.0
        self.v = np.zeros(6)
        self.on_ground = True
