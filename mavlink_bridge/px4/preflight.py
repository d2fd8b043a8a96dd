"""The checklist of ``flightstack preflight``: would this PX4 accept a no-RC, motion-capture
offboard flight of this URDF at this control rate?  Pure functions of what was read from the
vehicle (its parameters, the ODOMETRY rate it streamed, its SYS_STATUS); each failed line names
the parameter and the value that fixes it.  The reasons are PX4 v1.14's (SPEC §15; see
:mod:`.params` ``lab_params`` for the values and :mod:`.streams` for the rates and budget).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlink_bridge.px4 import streams as px4_streams
from mavlink_bridge.px4.estimator import ekf2_samples_per_update, ekf2_update_hz
from mavlink_bridge.px4.params import (
    EKF2_PREDICT_US_DEFAULT,
    PWM_MOTOR_1,
    TELEM2,
    ekf2_predict_us_for,
    imu_integ_rate_for,
)

NAV_STATE_OFFBOARD = 14  # vehicle_status.msg: the mode the stack arms in
GEOMETRY_REL = 1e-4  # float32 on the wire, 6 significant digits in a QGroundControl file
# the largest horizontal position uncertainty (ODOMETRY's pose covariance, PX4's eph) the stack
# flies on with --state px4 (flightstack.runtime.offboard): PX4's own limit (COM_POS_FS_EPH,
# 5 m) is for outdoor flight; a lab flight that needs centimetres stops well before it
MAX_EPH_M = 1.0


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool | None  # None: not applicable to this vehicle
    text: str
    fix: str = ""

    def line(self) -> str:
        mark = {True: "ok  ", False: "FAIL", None: "n/a "}[self.ok]
        fix = f"  -> {self.fix}" if self.fix and self.ok is False else ""
        return f"[{mark}] {self.name}: {self.text}{fix}"


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= GEOMETRY_REL * max(1.0, abs(b))


def _mismatch(values: dict[str, float], want: dict[str, float]) -> list[str]:
    return [n for n, v in want.items() if n not in values or not _close(values[n], v)]


def link_budget_b_s(values: dict[str, float], baud: int | None) -> float | None:
    """TELEM2's budget [B/s] (MAV_1_RATE, or SER_TEL2_BAUD / 20 when 0); None: unknown."""
    rate = values.get("MAV_1_RATE")
    if rate is None:
        return None
    line = baud or values.get("SER_TEL2_BAUD")
    return float(rate) if rate > 0 else (None if line is None else float(line) / 20.0)


def demand_b_s(rate_hz: float, imu_hz: float) -> float:
    """What the companion's link carries: Onboard's default streams and ODOMETRY at the
    control rate (no faster than the estimator publishes)."""
    s = px4_streams.StreamSet(px4_streams.MODE_ONBOARD, topic_hz=imu_hz)
    s.set_interval(px4_streams.ODOMETRY, 1e6 / rate_hz)
    return s.demand_b_s()


def checklist(
    values: dict[str, float],
    airframe: dict[str, float],
    rate_hz: float,
    *,
    odometry_hz: float | None,
    prearm_ok: bool | None,
    statustext: list[str] = (),  # type: ignore[assignment]
    px4_checks: dict[str, int] | None = None,
    file_values: dict[str, float] | None = None,
    baud: int | None = None,
    signing_asked: bool = False,
    signed: bool | None = None,
    eph_m: float | None = None,
) -> list[Check]:
    """Every line of the checklist (see the module docstring)."""
    out: list[Check] = []
    bad = _mismatch(values, airframe)
    out.append(Check(
        "geometry", not bad,
        "CA_* equal the URDF's" if not bad else f"{len(bad)} differ from the URDF's: {', '.join(bad[:4])}",
        "load the file of `flightstack px4-params URDF` (CA_ROTOR* in the URDF's order)",
    ))  # fmt: skip
    if file_values is not None:
        bad = _mismatch(values, file_values)
        out.append(Check(
            "parameter file", not bad,
            "every value is the file's" if not bad else f"{len(bad)} differ: " + ", ".join(
                f"{n}={values.get(n, 'missing')} (file {file_values[n]:g})" for n in bad[:4]),
            "load the file again (QGroundControl: Parameters > Tools > Load from file), reboot",
        ))  # fmt: skip

    def param_check(name: str, title: str, good, want: str, why: str) -> None:
        if name not in values:
            out.append(Check(title, False, f"{name} is not reported", f"{name} = {want}"))
            return
        v = values[name]
        out.append(Check(title, bool(good(v)), f"{name} = {v:g} ({why})", f"{name} = {want}"))

    param_check(
        "COM_RC_IN_MODE",
        "manual control",
        lambda v: v == 4,
        "4",
        "4: stick input disabled; 0-3 arm without RC too, but a transmitter or joystick that "
        "appears (QGroundControl's virtual one) can take the sticks, and losing it then starts "
        "NAV_RCL_ACT's failsafe",
    )
    param_check(
        "COM_RCL_EXCEPT",
        "RC loss in OFFBOARD",
        lambda v: int(v) & 4,
        "4",
        "bit 2 keeps OFFBOARD when RC is lost",
    )
    param_check(
        "NAV_DLL_ACT",
        "ground-station link",
        lambda v: v == 0,
        "0",
        "0: no ground station needed to arm or to stay up",
    )
    param_check(
        "COM_OBL_RC_ACT",
        "offboard loss action",
        lambda v: v in (4, 5),
        "4 (Land)",
        "4 Land or 5 Hold; Position, Altitude and Manual need sticks, Return a GPS",
    )
    param_check(
        "MAV_1_CONFIG",
        "companion port",
        lambda v: v == TELEM2,
        str(TELEM2),
        "102: MAVLink instance 1 on TELEM 2",
    )
    param_check(
        "MAV_1_MODE",
        "companion streams",
        lambda v: v == px4_streams.MODE_ONBOARD,
        "2",
        "2: Onboard",
    )
    if baud is not None:
        param_check(
            "SER_TEL2_BAUD",
            "TELEM 2 baud",
            lambda v: v == baud,
            str(baud),
            f"the line runs at {baud}",
        )
    imu = values.get("IMU_INTEG_RATE", 200.0)
    predict = values.get("EKF2_PREDICT_US", EKF2_PREDICT_US_DEFAULT)
    ekf_hz = ekf2_update_hz(imu, predict)
    if "IMU_INTEG_RATE" not in values:
        out.append(Check("estimator rate", False, "IMU_INTEG_RATE is not reported",
                         f"IMU_INTEG_RATE = {imu_integ_rate_for(rate_hz)}"))  # fmt: skip
    else:
        n = ekf2_samples_per_update(imu, predict)
        out.append(Check(
            "estimator rate", ekf_hz >= rate_hz - 1e-9,
            f"EKF2 updates at {ekf_hz:g} Hz: IMU_INTEG_RATE = {imu:g}, EKF2_PREDICT_US = "
            f"{predict:g} ({n} IMU sample{'s' if n > 1 else ''} per update); ODOMETRY comes no "
            f"faster, the control rate is {rate_hz:g} Hz",
            f"IMU_INTEG_RATE = {imu_integ_rate_for(rate_hz)}, "
            f"EKF2_PREDICT_US = {ekf2_predict_us_for(rate_hz)}",
        ))  # fmt: skip
    budget = link_budget_b_s(values, baud)
    need = demand_b_s(rate_hz, min(ekf_hz, rate_hz))
    if budget is None:
        out.append(Check("link budget", None, "MAV_1_RATE not reported"))
    else:
        line = baud or values.get("SER_TEL2_BAUD") or 921600
        out.append(Check(
            "link budget", need <= budget,
            f"the streams ask {need / 1e3:.1f} kB/s of {budget / 1e3:.1f} kB/s (MAV_1_RATE "
            f"{values['MAV_1_RATE']:g}); beyond it PX4 slows every stream",
            f"MAV_1_RATE = {int(line) // 10} (the whole {int(line)}-baud UART)",
        ))  # fmt: skip
    if odometry_hz is None:
        out.append(Check("ODOMETRY rate", False, "no ODOMETRY arrived", "see the lines above"))
    else:
        out.append(Check(
            "ODOMETRY rate", odometry_hz >= 0.95 * rate_hz,
            f"{odometry_hz:.1f} Hz measured on this link, {rate_hz:g} Hz asked",
            "IMU_INTEG_RATE and EKF2_PREDICT_US (estimator rate), MAV_1_RATE (link budget) above",
        ))  # fmt: skip
    n = int(values.get("CA_ROTOR_COUNT", 0))
    funcs = [f"PWM_MAIN_FUNC{i}" for i in range(1, n + 1)]
    if n and all(f in values for f in funcs):
        wrong = [f for i, f in enumerate(funcs) if values[f] != PWM_MOTOR_1 + i]
        out.append(Check(
            "motor outputs", not wrong,
            "main outputs 1-n drive Motors 1-n" if not wrong
            else "not Motor n on output n: " + ", ".join(f"{f}={values[f]:g}" for f in wrong),
            ", ".join(f"{f} = {PWM_MOTOR_1 + funcs.index(f)}" for f in wrong),
        ))  # fmt: skip
    else:
        out.append(Check("motor outputs", None, "no PWM_MAIN_FUNCn reported (another board?)"))
    if "EKF2_EV_CTRL" in values:
        ev = int(values["EKF2_EV_CTRL"])
        ok = (ev & 0b1011) == 0b1011 and values.get("EKF2_HGT_REF") == 3
        out.append(Check(
            "external vision", ok,
            f"EKF2_EV_CTRL = {ev}, EKF2_HGT_REF = {values.get('EKF2_HGT_REF', math.nan):g}",
            "EKF2_EV_CTRL = 11 (horizontal, vertical position and yaw), EKF2_HGT_REF = 3 (Vision)",
        ))  # fmt: skip
    else:
        out.append(Check("external vision", None, "no EKF2_* parameters reported"))
    if "EKF2_BARO_CTRL" in values and "EKF2_MAG_TYPE" in values:
        baro, mag = int(values["EKF2_BARO_CTRL"]), int(values["EKF2_MAG_TYPE"])
        out.append(Check(
            "indoor sensors", baro == 0 and mag == 5,
            f"EKF2_BARO_CTRL = {baro}, EKF2_MAG_TYPE = {mag} (indoors the barometer drifts by "
            "decimetres and the magnetometer is bent by steel and motor currents; PX4 fuses "
            "both by default beside vision)",
            "EKF2_BARO_CTRL = 0, EKF2_MAG_TYPE = 5 (None)",
        ))  # fmt: skip
    # eph_m: the horizontal uncertainty ODOMETRY's covariance gave; None: none given (no
    # ODOMETRY, which the rate line reports, or a truth-fed simulation's without covariance)
    if eph_m is None:
        out.append(Check("local position", None, "no ODOMETRY covariance (ground truth?)"))
    else:
        out.append(Check(
            "local position", eph_m <= MAX_EPH_M,
            f"the estimator's horizontal uncertainty is {eph_m:.3f} m (ODOMETRY covariance)",
            "forward motion capture (`flightstack offboard --mocap LINK`) and let EKF2 fuse it: "
            "EKF2_EV_CTRL = 11, EKF2_HGT_REF = 3, EKF2_EV_DELAY = the capture-to-companion lag",
        ))  # fmt: skip
    # PX4 judges arming in the current mode (canArm(nav_state)); its events name each failing
    # check with the modes it blocks: the stack arms in OFFBOARD, with its stream running
    checks = px4_checks or {}
    legacy = [t.removeprefix("Preflight Fail: ") for t in statustext[-3:] if "Preflight Fail" in t]
    blocking = [t for t, m in checks.items() if m >> NAV_STATE_OFFBOARD & 1
                and t != "No offboard signal"] + [t for t in legacy if t not in checks]  # fmt: skip
    if prearm_ok is None:
        out.append(Check("arming", False, "no SYS_STATUS arrived", "see the lines above"))
    elif not prearm_ok and px4_checks is not None and not blocking:
        hold = "No valid global position estimate" in checks
        out.append(Check(
            "arming", True,
            ("refused in Hold (no global position: indoors, as on PX4 v1.14); " if hold
             else "refused in the current mode; ")
            + "the stack arms in OFFBOARD, which none of PX4's failing checks blocks",
        ))  # fmt: skip
    else:
        said = "; ".join(blocking or [*legacy, *checks])
        out.append(Check(
            "arming", prearm_ok,
            "the vehicle's arming checks pass (SYS_STATUS)" if prearm_ok
            else "the vehicle's arming checks fail" + (f": {said}" if said else ""),
            "the parameters above",
        ))  # fmt: skip
    if signing_asked:
        out.append(Check("signing", bool(signed), "every message of the vehicle was signed"
                         if signed else "the vehicle's messages are not signed with the key",
                         "the same key on both ends (MAV_SIGN_CFG on PX4)"))  # fmt: skip
    return out
