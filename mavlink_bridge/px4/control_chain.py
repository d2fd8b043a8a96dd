"""PX4's controller chain on the vehicle: what drives the rotors in each mode.

Pure (no sockets, no clock): the vehicle writes the topics this reads (the commander's status
and setpoint, the offboard setpoint :class:`OffboardSetpoint`, the estimate) and steps the
physics with what it returns.  The chain is PX4 v1.14's:

* OFFBOARD with rotor commands (HIL_ACTUATOR_CONTROLS): the commands, through the outputs;
* OFFBOARD with attitude setpoints (SET_ATTITUDE_TARGET): ``mc_att_control`` ->
  ``mc_rate_control`` -> ``control_allocator`` (:mod:`.inner_loop`) at IMU_GYRO_RATEMAX;
* OFFBOARD with position/velocity setpoints, and Hold, take-off, land and the failsafes:
  ``mc_pos_control`` (:mod:`.mc_pos_control`, once per control period on the estimate) -> the
  same inner loop;
* then the output functions PWM_MAIN_FUNCn (output n drives Motor n, or another).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frames import enu_to_ned, flu_to_frd, q_enu_flu_to_ned_frd
from dynamics.state import State
from mavlink_bridge.px4.commander import Commander
from mavlink_bridge.px4.failure_detector import (
    DetectorParams,
    MotorFailureDetector,
    handle_failures,
)
from mavlink_bridge.px4.inner_loop import InnerLoop
from mavlink_bridge.px4.mc_pos_control import PositionControl, Setpoint
from mavlink_bridge.px4.modes import FlightMode
from mavlink_bridge.px4.params import PWM_MOTOR_1, ParamTable, inner_loop_gains, position_gains

Vec = NDArray[Any]
SETPOINT_KINDS = ("motors", "attitude", "position")


@dataclass
class OffboardSetpoint:
    """The offboard topic (PX4's ``offboard_control_mode`` with its setpoint): what the last
    setpoint of the offboard computer asks, and whether it is flown (``active``: one arrived
    while armed in OFFBOARD)."""

    n_rotors: int
    kind: str = "motors"
    active: bool = False
    u: Vec = field(default_factory=lambda: np.zeros(0))
    position: Setpoint | None = None

    def __post_init__(self) -> None:
        if self.u.size != self.n_rotors:
            self.u = np.zeros(self.n_rotors)

    def stop(self) -> None:
        """Not flown any more (disarmed, or another mode)."""
        self.active = False


class ControlChain:
    """The modules after the estimator, as PX4 schedules them (module docstring)."""

    def __init__(
        self,
        params: ParamTable,
        airframe: dict[str, float],
        max_speed_hz: Vec,
        physics_hz: float,
        rate_hz: float,
    ) -> None:
        self.params = params
        self.airframe = airframe
        self.max_speed_hz = np.asarray(max_speed_hz, dtype=float)
        self.n = int(self.max_speed_hz.size)
        self.physics_hz = physics_hz
        self.period_s = 1.0 / rate_hz
        self.pos_ctrl = self._position_control()
        self.inner = self._inner_loop()
        self.outputs = self._output_map()
        self.detector = MotorFailureDetector(self.n, self._detector_params())
        self.inner_i = 0  # physics steps since the start (the inner loop runs every k-th)
        self._v_prev_ned = np.zeros(3)  # for the measured acceleration (the D term)
        self._pos_idle = True  # mc_pos_control's integrals start from zero when it takes over

    # --- built from the parameters ------------------------------------------------------------

    def _position_control(self) -> PositionControl:
        return PositionControl(position_gains(self.params))

    def _inner_loop(self) -> InnerLoop:
        if self.physics_hz % self.params["IMU_GYRO_RATEMAX"]:
            raise ValueError(
                f"IMU_GYRO_RATEMAX ({self.params['IMU_GYRO_RATEMAX']:g} Hz) must divide the "
                f"physics rate ({self.physics_hz:g} Hz)"
            )
        att, rate = inner_loop_gains(self.params)
        return InnerLoop(self.airframe, self.max_speed_hz, att, rate)

    def _detector_params(self) -> DetectorParams:
        p = self.params

        def get(name: str, default: float) -> float:
            return float(p[name]) if name in p else default

        return DetectorParams(
            enabled=get("FD_ACT_EN", 1) == 1,
            throttle_threshold=get("FD_ACT_MOT_THR", 0.2),
            current_per_throttle_a=get("FD_ACT_MOT_C2T", 2.0),
            time_threshold_s=get("FD_ACT_MOT_TOUT", 100) / 1000.0,
        )

    def _output_map(self) -> Vec | None:
        """PWM_MAIN_FUNCn: which motor (allocation index) drives rotor n, -1 none; None when
        output n drives Motor n for every rotor (the command passes as it is)."""
        out = np.full(self.n, -1)
        for i in range(self.n):
            name = f"PWM_MAIN_FUNC{i + 1}"
            f = int(self.params[name]) if name in self.params else PWM_MOTOR_1 + i
            if PWM_MOTOR_1 <= f < PWM_MOTOR_1 + self.n:
                out[i] = f - PWM_MOTOR_1
        return None if np.array_equal(out, np.arange(self.n)) else out

    def param_changed(self, name: str) -> str | None:
        """A parameter changed: rebuild what reads it; the reason when it cannot be taken."""
        if name.startswith("MPC_"):
            integral = self.pos_ctrl.vel_int
            self.pos_ctrl = self._position_control()
            self.pos_ctrl.vel_int = integral
        if name.startswith(("MC_", "IMU_")):
            old = self.inner
            try:
                self.inner = self._inner_loop()
            except ValueError as exc:
                return str(exc)
            self.inner.sp[:] = old.sp  # the setpoint carries over
            self.inner.u_hold[:] = old.u_hold
            if old.alloc.failed:
                self.inner.alloc.remove_motors(old.alloc.failed)
        if name.startswith("FD_ACT_"):
            self.detector.params = self._detector_params()
        return None

    # --- a stopped motor -----------------------------------------------------------------------

    def motor_failures(
        self,
        t_s: float,
        c: Commander,
        osp: OffboardSetpoint,
        on_ground: bool,
        online: int,
        current_a: Vec,
    ) -> int | None:
        """Once per control period: the failure detector on the ESC reports (``online`` bit i
        when ESC i reported, its current) against the allocator's throttles, then
        CA_FAILURE_MODE's answer; the motors removed from the allocation when that changed."""
        inner = self.drives_inner(c, osp, on_ground)
        throttle = self.inner.last_x if inner else np.zeros(self.n)
        mode = int(self.params["CA_FAILURE_MODE"]) if "CA_FAILURE_MODE" in self.params else 0
        return handle_failures(
            self.detector, self.inner.alloc, mode, t_s, c.armed, online, current_a, throttle
        )

    # --- which module drives the rotors ---------------------------------------------------------

    def position_setpoint(
        self, c: Commander, osp: OffboardSetpoint, on_ground: bool
    ) -> Setpoint | None:
        """The setpoint PX4's position controller flies now: OFFBOARD's position/velocity
        setpoint, or the auto mode's (Hold, take-off, land, failsafe); None when it is idle."""
        if not c.armed:
            return None
        if c.offboard:
            return osp.position if osp.active and osp.kind == "position" else None
        return c.setpoint if c.auto_flying(on_ground) else None

    def drives_inner(self, c: Commander, osp: OffboardSetpoint, on_ground: bool) -> bool:
        """Whether the inner loop (attitude, rates, allocator) drives the rotors."""
        if not c.armed:
            return False
        if c.offboard:
            return osp.active and osp.kind in ("attitude", "position")
        return self.position_setpoint(c, osp, on_ground) is not None

    def held(self, c: Commander, osp: OffboardSetpoint, on_ground: bool) -> bool:
        """Whether the rotors get one value over the whole control period (the offboard rotor
        commands, or none), not the inner loop's."""
        return not self.drives_inner(c, osp, on_ground)

    def one_kernel(self, c: Commander, osp: OffboardSetpoint, on_ground: bool) -> bool:
        """Whether the whole period is the inner loop through the identity outputs, which one
        compiled kernel call flies with the physics."""
        return self.outputs is None and self.drives_inner(c, osp, on_ground)

    # --- once per control period ---------------------------------------------------------------

    def update(self, c: Commander, osp: OffboardSetpoint, nav: State, on_ground: bool) -> None:
        """``mc_pos_control`` on the estimate ``nav`` when a position setpoint is flown."""
        sp = self.position_setpoint(c, osp, on_ground)
        if sp is None:
            self._pos_idle = True
            self._v_prev_ned = enu_to_ned(nav.v_W)
            return
        self._fly_position(sp, nav, c.mode)

    def _fly_position(self, sp: Setpoint, nav: State, mode: FlightMode) -> None:
        """One period of v1.14's mc_pos_control: the setpoint (ENU) in NED, the estimate's
        position, velocity and measured acceleration, -> the attitude and collective thrust the
        inner loop then flies (``PositionControl::getAttitudeSetpoint``)."""
        period = self.period_s
        pos, vel = enu_to_ned(nav.p_W), enu_to_ned(nav.v_W)
        acc = (vel - self._v_prev_ned) / period
        self._v_prev_ned = vel
        nan3 = np.full(3, np.nan)
        pos_sp = enu_to_ned(sp.p_W) if sp.hold_position else nan3.copy()
        vel_sp = enu_to_ned(sp.v_W) if sp.v_W is not None else nan3.copy()
        down = None
        if sp.descend:  # landing: the descent speed, the horizontal position held (if any)
            pos_sp[2] = np.nan
            vel_sp = np.array([np.nan, np.nan, self.params["MPC_LAND_SPEED"]])
            down = self.params["MPC_LAND_SPEED"]
        up = self.params["MPC_TKO_SPEED"] if mode is FlightMode.TAKEOFF else None
        if self._pos_idle:
            self.pos_ctrl.reset()
            self._pos_idle = False
        self.pos_ctrl.update(pos, vel, acc, pos_sp, vel_sp, period, speed_up=up, speed_down=down)
        q_sp, thrust = self.pos_ctrl.attitude_setpoint(math.pi / 2 - sp.yaw_rad)
        self.inner.set_attitude(q_sp, thrust)

    # --- every physics step ----------------------------------------------------------------------

    @property
    def inner_every(self) -> int:
        """Physics steps per inner-loop update (IMU_GYRO_RATEMAX)."""
        return int(round(self.physics_hz / self.params["IMU_GYRO_RATEMAX"]))

    def motor_command(
        self, c: Commander, osp: OffboardSetpoint, state: State, on_ground: bool
    ) -> Vec:
        """The allocation's motor commands for one physics step (``state``: the true attitude
        and rates, the gyro's)."""
        if self.drives_inner(c, osp, on_ground):
            every = self.inner_every
            if self.inner_i % every == 0:
                self.inner.update(
                    q_enu_flu_to_ned_frd(state.q_WB),
                    flu_to_frd(state.w_B),
                    every / self.physics_hz,
                    landed=on_ground,
                )
            self.inner_i += 1
            return self.inner.u_hold
        if c.armed and c.offboard and osp.active and osp.kind == "motors":
            return osp.u
        return np.zeros(self.n)

    def rotor_command(
        self, c: Commander, osp: OffboardSetpoint, state: State, on_ground: bool
    ) -> Vec:
        """What each rotor gets: the motor commands through the output functions."""
        u = self.motor_command(c, osp, state, on_ground)
        if self.outputs is None:
            return u
        mapped = np.zeros_like(u)
        ok = self.outputs >= 0
        mapped[ok] = u[self.outputs[ok]]
        return mapped

    def fly_kernel(self, sim: Any, steps: int) -> Vec:
        """``steps`` physics steps of the inner loop and the plant in one compiled call; the
        last command."""
        every = self.inner_every
        self.inner.fly(sim, steps, self.inner_i, every, every / self.physics_hz)
        self.inner_i += steps
        return self.inner.u_hold.copy()
