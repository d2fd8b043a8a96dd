"""Arming, flight modes and failsafes of the simulated vehicle, as PX4's commander shows them.

Pure state (no sockets, no clock of its own): the vehicle calls :meth:`Commander.command` for
each COMMAND_LONG/COMMAND_INT addressed to it and :meth:`Commander.update` once per control
period with the vehicle time, the state, whether it is on the ground and how long ago the last
offboard setpoint arrived.  What it decides is readable as ``armed``, ``mode``, ``setpoint``
(the onboard position controller's target in the auto modes), ``landed_state`` and
``system_status``; what happened is queued in ``events`` for the vehicle to print.

Rules (PX4's where PX4 has one):

* arm only in a mode that could run now (:meth:`Commander.arming_checks`, PX4 v1.14's
  ``canArm(nav_state)``: the mode's requirements of ``mode_requirements.cpp``, and a ground
  station's heartbeat when NAV_DLL_ACT asks for one); a refusal is TEMPORARILY_REJECTED with
  PX4's words in ``refusals`` ("Preflight Fail: No valid global position estimate"), which the
  vehicle reports as PX4 does (:mod:`.events`; STATUSTEXT for the legacy checks only), and
  :meth:`Commander.failing_checks` lists every failing check with the modes it blocks;
  disarm on the ground, or anywhere with param2 = 21196 (PX4's force magic); a disarm in the
  air without it is denied;
* OFFBOARD is refused (TEMPORARILY_REJECTED) unless setpoints already stream (the vehicle
  sets ``offboard_signal``: a setpoint younger than COM_OF_LOSS_T, v1.14's offboardCheck.cpp),
  as PX4's commander refuses it without an offboard signal;
* DO_SET_MODE to OFFBOARD, AUTO.TAKEOFF, AUTO.LOITER (Hold) or AUTO.LAND; other PX4 modes are
  unsupported here (this vehicle has no pilot sticks); MAV_CMD_NAV_TAKEOFF climbs to param7
  (AMSL, as PX4 reads it; NaN or lower: MIS_TAKEOFF_ALT above home), then holds;
  MAV_CMD_NAV_LAND lands; MAV_CMD_NAV_LOITER_UNLIM holds (what pymavlink's ``set_mode_loiter()`` sends);
* offboard loss: armed in OFFBOARD with no setpoint for COM_OF_LOSS_T, the action
  COM_OBL_RC_ACT names (4 Land, 5 Hold, 6/7 motors off; the others, which need sticks or a
  GPS, Land);
* local position: the modes that fly on it (Hold, take-off, land, and OFFBOARD with position
  setpoints) need it valid (the vehicle sets ``local_position_valid`` from its estimator);
  arming in one of them without it is refused with v1.14's "No valid local position
  estimate" (``modeCheck.cpp``), and losing it in flight in one of them is the failsafe
  Descend: AUTO.LAND with no position held, level, at MPC_LAND_SPEED on the estimated
  velocity (PX4's fallback when no mode that needs a position can run);
* after landing (on the ground for COM_DISARM_LAND in a flight that left the ground, or in
  AUTO.LAND) the vehicle disarms itself.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.state import State
from mavlink_bridge.px4.mc_pos_control import Setpoint, yaw_of
from mavlink_bridge.px4.modes import (
    GLOBAL_POSITION,
    LOCAL_POSITION,
    MODE_REQUIREMENTS,
    OFFBOARD_SIGNAL,
    FlightMode,
)
from mavlink_bridge.px4.params import ParamTable

FORCE_DISARM_MAGIC = 21196
# nav_state numbers (vehicle_status.msg) and the modes each requirement blocks
# (mode_requirements.cpp): a global position Mission (3), Hold (4) and Return (5); a local
# position those, Take-off (17) and Land (18)
NAV_STATE_OFFBOARD = 14
ALL_NAV_STATES = 0xFFFFFFFF
GLOBAL_POSITION_NAV_STATES = (1 << 3) | (1 << 4) | (1 << 5)
LOCAL_POSITION_NAV_STATES = GLOBAL_POSITION_NAV_STATES | (1 << 17) | (1 << 18)
TAKEOFF_REACHED_M = 0.1

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED

COMMANDER_COMMANDS = frozenset(
    {
        mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink2.MAV_CMD_DO_SET_MODE,
        mavlink2.MAV_CMD_NAV_TAKEOFF,
        mavlink2.MAV_CMD_NAV_LAND,
        mavlink2.MAV_CMD_NAV_LOITER_UNLIM,
    }
)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Commander:
    """The vehicle's arming state, mode and failsafe (see the module docstring)."""

    def __init__(self, params: ParamTable, home_z_m: float = 0.0, home_alt_amsl_m: float = 0.0):
        self.params = params
        self.home_z_m = home_z_m  # ENU height of home in the simulation
        self.home_alt_amsl_m = home_alt_amsl_m
        self.armed = False
        self.mode = FlightMode.HOLD
        self.setpoint: Setpoint | None = None
        self.in_failsafe = False
        self.flew = False  # left the ground since arming
        self._ground_since: float | None = None
        self._t = 0.0
        self.events: list[tuple[str, dict[str, Any]]] = []
        # PX4 enters OFFBOARD only while setpoints stream; the vehicle says whether they do
        self.offboard_signal = True
        # what the arming checks look at, kept up to date by the vehicle
        self.manual_control = False  # no RC transmitter or joystick in this simulation
        self.gcs_connected = False  # a ground station's HEARTBEAT in the last few seconds
        self.refusals: list[str] = []  # PX4's words for the last refusal (STATUSTEXT)
        self.local_position_valid = True  # the estimator's xy and z (the vehicle updates it)
        # a global position (EKF2 with a GPS fused; the vehicle updates it): indoors, on
        # motion capture alone, v1.14 has none, even after SET_GPS_GLOBAL_ORIGIN
        # (``Ekf::global_position_is_valid`` wants the origin set by the GPS checks)
        self.global_position_valid = False
        self.offboard_needs_position = False  # OFFBOARD with position setpoints
        self.blind = False  # descending without a position (the failsafe Descend)
        self._armed_at: float | None = None  # vehicle time of the arming (COM_DISARM_PRFLT)
        # a failsafe's action waiting out COM_FAIL_ACT_T in Hold: (the mode, when)
        self._delayed: tuple[FlightMode, float] | None = None

    # --- what the vehicle reads -------------------------------------------------------------

    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def base_mode(self) -> int:
        flags = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode is not FlightMode.OFFBOARD:
            flags |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        flags |= mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            flags |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    @property
    def system_status(self) -> int:
        if self.in_failsafe and self.armed:
            return mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY

    def landed_state(self, on_ground: bool) -> int:
        if not self.armed or (on_ground and self.mode is not FlightMode.TAKEOFF):
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return mavlink2.MAV_LANDED_STATE_TAKEOFF
        if self.mode is FlightMode.LAND:
            return mavlink2.MAV_LANDED_STATE_LANDING
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    @property
    def offboard(self) -> bool:
        return self.mode is FlightMode.OFFBOARD

    def auto_flying(self, on_ground: bool) -> bool:
        """True when the onboard position controller drives the rotors."""
        if not self.armed or self.mode is FlightMode.OFFBOARD or self.setpoint is None:
            return False
        return not (on_ground and self.mode is FlightMode.HOLD and not self.flew)

    # --- changes ---------------------------------------------------------------------------

    def _event(self, name: str, **data: Any) -> None:
        self.events.append((name, {"t_s": round(self._t, 4), **data}))

    def _set_mode(self, mode: FlightMode, state: State, why: str, target_z: float | None = None):
        p = np.array(state.p_W, dtype=float)
        yaw = yaw_of(state)
        if mode is FlightMode.TAKEOFF:
            p[2] = target_z if target_z is not None else p[2]
            self.setpoint = Setpoint(p, yaw)
        elif mode is FlightMode.HOLD:
            self.setpoint = Setpoint(p, yaw)
        elif mode is FlightMode.LAND:
            self.setpoint = Setpoint(p, yaw, descend=True)
        else:
            self.setpoint = None
        changed = mode is not self.mode
        self.mode = mode
        self.blind = False
        if changed:
            self._event("mode", mode=mode.px4_name, reason=why)
        if mode is FlightMode.LAND and self.armed and changed:
            self._event("descent", reason=why, z_m=float(state.p_W[2]))

    def arming_checks(self) -> list[str]:
        """The failed checks, each in PX4's words (``Preflight Fail: ...``); empty: may arm.

        v1.14 arms only where the current mode could run (``ArmStateMachine``: ``canArm
        (nav_state)``), so these are the current mode's requirements (:meth:`mode_problems`)
        and the checks that hold for every mode.  No manual control fails none of this
        vehicle's modes (``modeCheck.cpp`` fails only those that need sticks, whatever
        COM_RC_IN_MODE says: PX4 v1.14 SITL armed in Hold and in OFFBOARD without one)."""
        fails = []
        dll = int(self.params["NAV_DLL_ACT"]) if "NAV_DLL_ACT" in self.params else 0
        if dll != 0 and not self.gcs_connected:
            fails.append("Preflight Fail: No connection to the ground control station")
        # armed in Land, this vehicle holds (PX4 refuses to arm in Land: "Mode not suitable
        # for arming"; here arming there is arming in Hold, judged as Hold)
        mode = FlightMode.HOLD if self.mode is FlightMode.LAND else self.mode
        fails += [f"Preflight Fail: {p}" for p in self.mode_problems(mode)]
        return fails

    def failing_checks(self) -> list[tuple[str, int]]:
        """Every failing check as v1.14 reports it, whatever the current mode: its words and
        the modes it blocks (a bitmask of nav_state bits, navigation_mode_group_t), the
        arguments of its event (:mod:`.events`)."""
        out = []
        dll = int(self.params["NAV_DLL_ACT"]) if "NAV_DLL_ACT" in self.params else 0
        if dll != 0 and not self.gcs_connected:
            out.append(("No connection to the ground control station", ALL_NAV_STATES))
        if not self.local_position_valid:
            out.append(("No valid local position estimate", LOCAL_POSITION_NAV_STATES))
        if not self.global_position_valid:
            out.append(("No valid global position estimate", GLOBAL_POSITION_NAV_STATES))
        if not self.offboard_signal:
            out.append(("No offboard signal", 1 << NAV_STATE_OFFBOARD))
        return out

    def mode_problems(self, mode: FlightMode) -> list[str]:
        """Why ``mode`` cannot run now, in v1.14's words (``modeCheck.cpp``); empty: it can."""
        req = MODE_REQUIREMENTS[mode]
        out = []
        if self._needs_position(mode) and not self.local_position_valid:
            out.append("No valid local position estimate")
        if GLOBAL_POSITION in req and not self.global_position_valid:
            out.append("No valid global position estimate")
        if OFFBOARD_SIGNAL in req and not self.offboard_signal:
            out.append("No offboard signal")
        return out

    def _needs_position(self, mode: FlightMode | None = None) -> bool:
        """Whether ``mode`` (default the current one) flies on the local position (v1.14's
        mode requirements, ``ModeUtil/mode_requirements.cpp``: Hold, take-off and land do;
        OFFBOARD when its setpoints are positions or velocities)."""
        mode = self.mode if mode is None else mode
        if mode is FlightMode.OFFBOARD:
            return self.offboard_needs_position
        return LOCAL_POSITION in MODE_REQUIREMENTS[mode] and not (
            mode is FlightMode.LAND and self.blind
        )

    def _fallback(self, mode: FlightMode) -> FlightMode:
        """The mode PX4 flies when ``mode`` cannot run: Hold without a global position is a
        landing (v1.14's ``Failsafe::checkModeFallback``: Hold, then Land, then Descend)."""
        if mode is FlightMode.HOLD and not self.global_position_valid:
            return FlightMode.LAND
        return mode

    def _disarm(self, why: str) -> None:
        self.armed, self.flew, self.in_failsafe, self.blind = False, False, False, False
        self._ground_since = None
        self._event("disarmed", reason=why)

    def command(
        self, command: int, p: list[float], state: State, on_ground: bool, t_s: float
    ) -> int:
        """Obey one commander command (``p``: param1..param7); returns its MAV_RESULT."""
        self._t = t_s
        if command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if not (_finite(p[0]) and round(p[0]) in (0, 1)):
                return DENIED
            if round(p[0]) == 1:
                fails = [] if self.armed else self.arming_checks()
                if fails:
                    self.refusals = fails
                    self._event("arming_denied", reasons=fails)
                    return TEMPORARILY_REJECTED
                if not self.armed:
                    self.armed, self.flew, self._ground_since = True, not on_ground, None
                    self._armed_at, self._delayed = t_s, None
                    self.in_failsafe = False
                    if self.mode in (FlightMode.HOLD, FlightMode.LAND):
                        self.mode = FlightMode.HOLD
                        self.setpoint = Setpoint(np.array(state.p_W, dtype=float), yaw_of(state))
                    self._event("armed")
                return ACCEPTED
            forced = _finite(p[1]) and round(p[1]) == FORCE_DISARM_MAGIC
            if self.armed and not on_ground and not forced:
                return DENIED  # PX4 refuses a disarm in the air unless forced
            if self.armed:
                self._disarm("forced" if forced and not on_ground else "commanded")
            return ACCEPTED
        if command == mavlink2.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1], p[2]) or not (int(p[0]) & 1):
                return DENIED  # param1 must carry MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if p[1] != int(p[1]) or p[2] != int(p[2]):
                return DENIED
            mode = FlightMode.from_px4(int(p[1]), int(p[2]))
            if mode is None:
                return UNSUPPORTED
            if mode is FlightMode.TAKEOFF:
                return self._takeoff(math.nan, state, on_ground)
            # disarmed, any mode may be chosen (v1.14's UserModeIntention::change: always
            # allowed when disarmed; arming then checks it); armed, only one that can run
            problems = self.mode_problems(mode) if self.armed and mode is not self.mode else []
            if problems:
                self.refusals = [f"Switching to {mode.px4_name} is not possible: {problems[0]}"]
                self._event("mode_refused", mode=mode.px4_name, reason=problems[0])
                return TEMPORARILY_REJECTED
            self._set_mode(mode, state, "commanded")
            self.in_failsafe, self._delayed = False, None
            return ACCEPTED
        if (
            command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
        ):  # Hold where it is (pymavlink's set_mode_loiter)
            problems = self.mode_problems(FlightMode.HOLD) if self.armed else []
            if problems:
                self.refusals = [f"Switching to Hold is not possible: {problems[0]}"]
                self._event("mode_refused", mode=FlightMode.HOLD.px4_name, reason=problems[0])
                return TEMPORARILY_REJECTED
            self._set_mode(FlightMode.HOLD, state, "commanded")
            return ACCEPTED
        if command == mavlink2.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], state, on_ground)
        if command == mavlink2.MAV_CMD_NAV_LAND:
            if not self.armed:
                return DENIED
            self._set_mode(FlightMode.LAND, state, "land commanded")
            return ACCEPTED
        return UNSUPPORTED

    def _takeoff(self, alt_amsl_m: float, state: State, on_ground: bool) -> int:
        if not self.armed:
            return DENIED  # PX4: arm first
        # PX4's navigator (takeoff.cpp): an altitude below home + MIS_TAKEOFF_ALT, or none,
        # becomes home + MIS_TAKEOFF_ALT ("Using minimum takeoff altitude")
        lowest = self.home_z_m + self.params["MIS_TAKEOFF_ALT"]
        target = lowest
        if math.isfinite(alt_amsl_m):
            target = max(lowest, self.home_z_m + (alt_amsl_m - self.home_alt_amsl_m))
        if target <= float(state.p_W[2]) + TAKEOFF_REACHED_M and not on_ground:
            self._set_mode(
                self._fallback(FlightMode.HOLD), state, "already above the take-off altitude"
            )
            return ACCEPTED
        self._set_mode(FlightMode.TAKEOFF, state, "take-off commanded", target_z=target)
        return ACCEPTED

    def update(self, t_s: float, state: State, on_ground: bool, setpoint_age_s: float | None):
        """Once per control period: failsafe, end of take-off, auto-disarm after landing."""
        self._t = t_s
        if not self.armed:
            return
        if not on_ground:
            self.flew = True
            self._ground_since = None
        if (
            self.mode is FlightMode.OFFBOARD
            and setpoint_age_s is not None
            and setpoint_age_s > self.params["COM_OF_LOSS_T"]
        ):
            # 5 Hold; 6 Terminate and 7 Disarm stop the motors; 4 Land, and so do the actions
            # this vehicle cannot take (0-2 Position/Altitude/Manual need sticks, 3 Return a
            # global position), as PX4's failsafe falls back to a descent without them
            action = int(self.params["COM_OBL_RC_ACT"])
            if action in (6, 7):
                self._event("failsafe", reason="offboard lost", action="terminate")
                self._disarm(f"offboard loss action {action} (terminate/disarm)")
                return
            mode = self._fallback(FlightMode.HOLD) if action == 5 else FlightMode.LAND
            why = f"no actuator command for {self.params['COM_OF_LOSS_T']:g} s"
            self.in_failsafe = True
            delay = float(self.params["COM_FAIL_ACT_T"]) if "COM_FAIL_ACT_T" in self.params else 0.0
            if mode is FlightMode.LAND and delay > 0.1 and self.global_position_valid:
                # v1.14's failsafe framework: Hold for COM_FAIL_ACT_T first, where Hold can
                # run (FailsafeBase::clearDelayIfNeeded drops the delay where it cannot)
                self._delayed = (mode, t_s + delay)
                self._event("failsafe", reason=why, action=mode.px4_name, hold_first_s=delay)
                self._set_mode(FlightMode.HOLD, state, why)
            else:
                self._event("failsafe", reason=why, action=mode.px4_name)
                self._set_mode(mode, state, why)
        if self._delayed is not None and t_s >= self._delayed[1]:
            mode, self._delayed = self._delayed[0], None
            self._set_mode(mode, state, "failsafe action after COM_FAIL_ACT_T in Hold")
        prflt = float(self.params["COM_DISARM_PRFLT"]) if "COM_DISARM_PRFLT" in self.params else 0
        if (
            prflt > 0
            and not self.flew
            and self._armed_at is not None
            and t_s - self._armed_at >= prflt
        ):
            # Commander::handleAutoDisarm: armed and no take-off for COM_DISARM_PRFLT
            self._disarm("auto disarm: no take-off")
            return
        if not self.local_position_valid and self._needs_position() and not self.blind:
            self._event("failsafe", reason="no valid local position", action="Descend")
            self._set_mode(FlightMode.LAND, state, "local position lost")
            self.in_failsafe = self.blind = True
            self.setpoint = Setpoint(
                np.array(state.p_W, dtype=float), yaw_of(state), descend=True, hold_position=False
            )
        if self.mode is FlightMode.TAKEOFF and self.setpoint is not None:
            if abs(float(state.p_W[2]) - float(self.setpoint.p_W[2])) < TAKEOFF_REACHED_M:
                # then Hold, which needs a global position; without one PX4 lands
                self._set_mode(self._fallback(FlightMode.HOLD), state, "take-off altitude reached")
        if on_ground and (self.flew or self.mode is FlightMode.LAND):
            if self._ground_since is None:
                self._ground_since = t_s
            if t_s - self._ground_since >= self.params["COM_DISARM_LAND"]:
                self._disarm("landed")
