"""The simulated vehicle's parameters, and how PX4 puts them on the wire.

Three groups, listed by PARAM_REQUEST_LIST in name order (PX4 lists its table sorted):

* the airframe from the URDF (:mod:`.airframe`): read-only, a PARAM_SET is answered with the
  unchanged value (the geometry is the URDF's, not a setting);
* PX4's offboard, failsafe and auto-mode parameters the vehicle honours: COM_OF_LOSS_T,
  COM_OBL_RC_ACT (4 Land, 5 Hold), COM_DISARM_LAND, MIS_TAKEOFF_ALT, MPC_TKO_SPEED,
  MPC_LAND_SPEED, MPC_XY_VEL_MAX;
* PX4 v1.14's position controller (MPC_*: :mod:`.mc_pos_control`) that flies the auto modes;
* the vehicle's own read-only facts (HRV_*: the physics rate, signing).

Integer parameters travel "bytewise" as PX4 sends them (the int32's bytes in the float
field, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), floats as float32.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32

OBL_ACTIONS = {4: "land", 5: "hold"}  # COM_OBL_RC_ACT values the vehicle can take


class ParamError(ValueError):
    """A parameter value that cannot be taken; the message says what can."""


@dataclass
class Param:
    name: str
    value: float
    kind: int = REAL32
    writable: bool = False
    low: float = -math.inf
    high: float = math.inf
    allowed: tuple[int, ...] | None = None
    doc: str = ""

    def check(self, value: float) -> float:
        if not math.isfinite(value):
            raise ParamError(f"{self.name}: must be finite, got {value}")
        if self.kind == INT32:
            if value != int(value):
                raise ParamError(f"{self.name}: must be an integer, got {value}")
            value = int(value)
        if self.allowed is not None and value not in self.allowed:
            raise ParamError(f"{self.name}: must be one of {list(self.allowed)}, got {value}")
        if not (self.low <= value <= self.high):
            raise ParamError(f"{self.name}: must be in [{self.low:g}, {self.high:g}], got {value}")
        return float(value)


def encode_value(value: float, kind: int) -> float:
    """The float that carries ``value`` in PARAM_VALUE / PARAM_SET (bytewise for int32)."""
    if kind == INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(struct.unpack("<f", struct.pack("<f", value))[0])  # float32 rounding


def decode_value(wire: float, kind: int) -> float:
    """The value a PARAM_SET's float carries (bytewise for int32, as PX4 reads it)."""
    if kind == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamTable:
    """Named parameters with PX4's wire encoding and an optional change callback."""

    def __init__(self, params: Iterable[Param]) -> None:
        self._by_name: dict[str, Param] = {}
        for p in params:
            if len(p.name) > 16:
                raise ValueError(f"parameter name {p.name!r} is longer than MAVLink's 16 chars")
            self._by_name[p.name] = p
        self.names = sorted(self._by_name)
        self.on_change: Callable[[str, float], None] | None = None

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> float:
        return self._by_name[name].value

    def param(self, name: str) -> Param:
        return self._by_name[name]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> float:
        """Set a writable parameter (checked); returns the value now held."""
        p = self._by_name.get(name)
        if p is None:
            raise ParamError(f"no parameter {name!r}")
        if not p.writable:
            raise ParamError(f"{name} is read-only ({p.doc or 'fixed by the vehicle'})")
        p.value = p.check(value)
        if self.on_change is not None:
            self.on_change(name, p.value)
        return p.value

    def set_from_wire(self, name: str, wire: float, kind: int) -> float:
        """PARAM_SET: the value the wire float carries, typed as the sender says."""
        p = self._by_name.get(name)
        if p is None:
            raise ParamError(f"no parameter {name!r}")
        value = decode_value(wire, p.kind if kind not in (REAL32, INT32) else kind)
        return self.set(name, value)

    def value_message(self, name: str) -> mavlink2.MAVLink_param_value_message:
        p = self._by_name[name]
        return mavlink2.MAVLink_param_value_message(
            p.name.encode("ascii"),
            encode_value(p.value, p.kind),
            p.kind,
            len(self.names),
            self.names.index(name),
        )

    def values(self) -> dict[str, float]:
        return {n: self._by_name[n].value for n in self.names}


_AIRFRAME_DOCS = {
    "MAV_TYPE": "MAVLink vehicle type from the URDF's rotor count",
    "CA_AIRFRAME": "0 multirotor: the allocator's effectiveness from the CA_ROTORn_* geometry",
    "CA_METHOD": "0 pseudo-inverse without desaturation, whose normalisation the stack's "
    "thrust conversion repeats",
    "CA_ROTOR_COUNT": "rotors in the URDF",
    "THR_MDL_FAC": "1: output = sqrt(thrust share), so the output is the rotor speed over its "
    "maximum (thrust grows with the speed squared)",
}
_ROTOR_DOCS = {
    "PX": "x of the rotor's centre, FRD [m], from its joint origin",
    "PY": "y of the rotor's centre, FRD [m] (FLU's y negated)",
    "PZ": "z of the rotor's centre, FRD [m] (FLU's z negated)",
    "AX": "x of the unit thrust axis, FRD, from the joint's rpy",
    "AY": "y of the unit thrust axis, FRD",
    "AZ": "z of the unit thrust axis, FRD (negative: thrust points up)",
    "CT": "thrust at full output [N] = motorConstant * maxRotVelocity^2",
    "KM": "moment ratio = momentConstant, signed: positive for a rotor turning "
    "counter-clockwise about its axis",
}


def airframe_doc(name: str) -> str:
    """Why an airframe parameter has its value (the comment ``px4-params`` writes)."""
    if name in _AIRFRAME_DOCS:
        return _AIRFRAME_DOCS[name]
    if name.startswith("CA_ROTOR") and name[-3] == "_" and name[-2:] in _ROTOR_DOCS:
        n = int(name[len("CA_ROTOR") : -3])
        return f"rotor_{n + 1} of the URDF: {_ROTOR_DOCS[name[-2:]]}"
    return "from the URDF"


def vehicle_params(
    airframe: dict[str, float | int],
    *,
    rate_hz: float,
    physics_hz: float,
    offboard_loss_s: float = 0.5,
    loss_action: int = 4,
    signing: bool = False,
    inner: tuple[Any, Any] | None = None,
    hover_thrust: float = 0.5,
    mocap_latency_ms: float = 10.0,
) -> ParamTable:
    """The parameter table of the simulated vehicle (PX4 names where PX4 has the parameter).

    ``inner``: the (AttitudeGains, RateGains) of PX4's inner loop the vehicle runs on the
    attitude path (:func:`~.inner_loop.tuned_gains`); PX4's defaults when None.
    ``hover_thrust``: MPC_THR_HOVER, the normalised collective thrust that holds the vehicle
    up (:func:`~.inner_loop.hover_thrust` of the airframe).
    """
    int_names = {"MAV_TYPE", "CA_AIRFRAME", "CA_METHOD", "CA_ROTOR_COUNT"}
    params = [
        Param(n, float(v), INT32 if n in int_names else REAL32, doc=airframe_doc(n))
        for n, v in airframe.items()
    ]
    params += [
        Param("MAV_SYS_ID", 1, INT32, doc="the simulated vehicle is system 1"),
        Param(
            "COM_OF_LOSS_T",
            offboard_loss_s,
            REAL32,
            True,
            0.05,
            60.0,
            doc="offboard setpoint loss timeout [s]",
        ),
        Param(
            "COM_OBL_RC_ACT",
            loss_action,
            INT32,
            True,
            allowed=tuple(range(8)),
            doc="offboard loss action: 4 Land (5 Hold; 0-2 need sticks and 3 a GPS: Land here)",
        ),
        Param(
            "COM_DISARM_LAND",
            2.0,
            REAL32,
            True,
            0.0,
            20.0,
            doc="disarm this long after landing [s]",
        ),
        Param(
            "COM_DISARM_PRFLT",
            10.0,
            REAL32,
            True,
            -1.0,
            20.0,
            doc="disarm this long after arming without a take-off [s] (0 or less: never)",
        ),
        Param(
            "COM_FAIL_ACT_T",
            5.0,
            REAL32,
            True,
            0.0,
            25.0,
            doc="Hold this long before a failsafe's action [s] (none where Hold cannot run)",
        ),
        Param(
            "MIS_TAKEOFF_ALT", 2.5, REAL32, True, 0.5, 100.0, doc="take-off altitude above home [m]"
        ),
        Param("MPC_TKO_SPEED", 1.5, REAL32, True, 0.2, 5.0, doc="take-off climb speed [m/s]"),
        Param("MPC_LAND_SPEED", 0.7, REAL32, True, 0.2, 2.0, doc="landing descent speed [m/s]"),
        Param(
            "MPC_XY_VEL_MAX",
            2.0,
            REAL32,
            True,
            0.2,
            20.0,
            doc="horizontal speed limit of the auto modes [m/s] (a lab: 2, PX4's 12)",
        ),
        Param("HRV_PHYS_HZ", physics_hz, REAL32, doc="physics rate [Hz], --physics-hz"),
        Param("HRV_SIGNING", 1 if signing else 0, INT32, doc="MAVLink 2 signing, --signing-key"),
        Param(
            "SYS_FAILURE_EN",
            0,
            INT32,
            True,
            allowed=(0, 1),
            doc="1: MAV_CMD_INJECT_FAILURE is obeyed (a simulation's tool; PX4's default 0)",
        ),
    ]
    params += position_params(hover_thrust)
    params += inner_loop_params(*(inner or (None, None)))
    params += lab_params(
        rate_hz, n_rotors=int(airframe.get("CA_ROTOR_COUNT", 0)), mocap_latency_ms=mocap_latency_ms
    )
    return ParamTable(params)


# the control rate a `px4-params` file is made for by default (100 and 250 Hz stacks fly on it)
PX4_PARAMS_RATE_HZ = 250.0
# The integration rates PX4 offers (imu_parameters.c: the values 100, 200, 250, 400 Hz)
IMU_INTEG_RATES = (100, 200, 250, 400)
TELEM2 = 102  # MAV_x_CONFIG: serial port TELEM 2 (Tools/serial/generate_config.py)
TELEM1 = 101
PWM_MOTOR_1 = 101  # an output function: Motor 1 (output_functions.yaml), Motor n = 100 + n


def imu_integ_rate_for(rate_hz: float) -> int:
    """The smallest IMU_INTEG_RATE that publishes a new IMU sample at least every control
    period (EKF2 cannot update, nor ODOMETRY go out, faster than its IMU samples come)."""
    for r in IMU_INTEG_RATES:
        if r >= rate_hz - 1e-9:
            return r
    return IMU_INTEG_RATES[-1]


EKF2_PREDICT_US_DEFAULT = 10_000  # ekf2_params.c: EKF2's filter period, 100 Hz (1000-20000)


def ekf2_predict_us_for(rate_hz: float) -> int:
    """The EKF2_PREDICT_US with which EKF2 updates at least at ``rate_hz`` on
    :func:`imu_integ_rate_for`'s IMU: PX4's 10 ms where 100 Hz is enough, else one IMU
    interval (EKF2 then runs on every IMU sample: 4 ms, 250 Hz, for a 250 Hz stack).  PX4's
    rounding (:func:`~.estimator.ekf2_samples_per_update`) makes 10 ms at IMU_INTEG_RATE 250
    an update every 2 samples, 125 Hz: below a 250 Hz stack, and not 100 Hz either."""
    from mavlink_bridge.px4.estimator import ekf2_update_hz

    imu = imu_integ_rate_for(rate_hz)
    if ekf2_update_hz(imu, EKF2_PREDICT_US_DEFAULT) >= rate_hz - 1e-9:
        return EKF2_PREDICT_US_DEFAULT
    return int(round(1e6 / imu))


MOCAP_LATENCY_MS = 10.0  # the lab's motion capture (and the simulated one's default)


def lab_params(
    rate_hz: float, n_rotors: int, mocap_latency_ms: float = MOCAP_LATENCY_MS
) -> list[Param]:
    """What a no-RC, motion-capture lab flight with a companion on TELEM2 needs (SPEC §15):
    each value is the one ``px4-params`` writes, each ``doc`` the reason written beside it;
    :data:`PX4_V1_14_DEFAULTS` holds PX4's stock values of the same parameters."""
    out = [
        Param("COM_RC_IN_MODE", 4, INT32, True, allowed=(0, 1, 2, 3, 4),
              doc="4: stick input disabled, no RC transmitter in this lab (v1.14 arms in OFFBOARD "
                  "without one either way; 4 keeps a joystick that appears from taking over)"),
        Param("COM_RCL_EXCEPT", 4, INT32, True, 0, 7,
              doc="bit 2: RC loss does not end OFFBOARD (a second guard; no RC is expected)"),
        Param("NAV_RCL_ACT", 3, INT32, True, allowed=(0, 1, 2, 3, 5, 6),
              doc="RC loss action: 3 Land (Return needs a home and GPS, none indoors)"),
        Param("NAV_DLL_ACT", 0, INT32, True, allowed=(0, 1, 2, 3, 5, 6),
              doc="no ground-station link is required: the companion flies the vehicle"),
        Param("MAV_0_CONFIG", TELEM1, INT32, True, allowed=(0, 101, 102, 103, 104, 201, 202, 203),
              doc="MAVLink instance 0 (ground station) on TELEM 1, PX4's default"),
        Param("MAV_0_MODE", 0, INT32, True, allowed=(0, 2),
              doc="instance 0 streams as PX4's Normal mode (a ground station's)"),
        Param("MAV_0_RATE", 0, INT32, True, 0, 10_000_000,
              doc="instance 0 data rate [B/s] (0: half the UART's); UDP links here have none"),
        Param("MAV_1_CONFIG", TELEM2, INT32, True, allowed=(0, 101, 102, 103, 104, 201, 202, 203),
              doc="MAVLink instance 1 on TELEM 2, the companion computer's (PX4: disabled)"),
        Param("MAV_1_MODE", 2, INT32, True, allowed=(0, 2),
              doc="instance 1 streams as PX4's Onboard mode (ODOMETRY 30 Hz until asked)"),
        Param("MAV_1_RATE", 92160, INT32, True, 0, 10_000_000,
              doc="instance 1 may use the whole 921600-baud UART (92160 B/s), not half of it"),
        Param("SER_TEL2_BAUD", 921600, INT32, True,
              allowed=(9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1500000),
              doc="TELEM 2 runs at the companion's 921600 baud"),
        Param("IMU_INTEG_RATE", imu_integ_rate_for(rate_hz), INT32, True, allowed=IMU_INTEG_RATES,
              doc="IMU samples come at least at the control rate (EKF2 sums them per update)"),
        Param("EKF2_PREDICT_US", ekf2_predict_us_for(rate_hz), INT32, True, 1_000, 20_000,
              doc="EKF2 updates, and ODOMETRY can go out, at least at the control rate "
                  "(v1.14 rounds it to whole IMU samples: 10000 at 250 Hz gives 125 Hz)"),
        # EKF2 on motion capture, no GPS (PX4's user guide, "Using Vision or Motion Capture")
        Param("EKF2_EV_CTRL", 11, INT32, True, 0, 15,
              doc="fuse vision horizontal (1) and vertical (2) position and yaw (8); the stack "
                  "forwards poses, no velocity (4)"),
        Param("EKF2_HGT_REF", 3, INT32, True, allowed=(0, 1, 2, 3),
              doc="3: height from vision (motion capture), not the barometer indoors"),
        Param("EKF2_BARO_CTRL", 0, INT32, True, allowed=(0, 1),
              doc="0: the barometer not fused indoors (doors, air conditioning and the rotors' "
                  "wash move it by decimetres; the height comes from vision)"),
        Param("EKF2_MAG_TYPE", 5, INT32, True, allowed=(0, 1, 2, 3, 4, 5),
              doc="5: no magnetometer (a lab's steel and the motors' currents bend the field; "
                  "yaw comes from vision)"),
        Param("EKF2_GPS_CTRL", 0, INT32, True, 0, 15,
              doc="no GPS indoors (and its 110 ms delay out of EKF2's fusion horizon)"),
        Param("EKF2_EV_DELAY", mocap_latency_ms, REAL32, True, 0.0, 300.0,
              doc="the motion capture's capture-to-companion lag [ms]: poses are stamped on arrival"),
        Param("EKF2_EVP_NOISE", 0.01, REAL32, True, 0.01, 10.0,
              doc="vision position noise [m]: PX4's least; motion capture is better (sub-mm)"),
        Param("EKF2_EVA_NOISE", 0.05, REAL32, True, 0.05, 1.0,
              doc="vision attitude noise [rad]: PX4's least; motion capture is better"),
        Param("EKF2_NOAID_TOUT", 5_000_000, INT32, True, 500_000, 50_000_000,
              doc="local position invalid after this long without vision [us] (PX4's default)"),
        # a stopped motor (control_allocator, commander/failure_detector)
        Param("CA_FAILURE_MODE", 1, INT32, True, allowed=(0, 1),
              doc="1: a motor the failure detector finds failed is removed from the allocation "
                  "(`flightstack inspect --rotor-loss`: HR01 hovers on any five); PX4: 0, ignored"),
        Param("FD_ACT_EN", 1, INT32, True, allowed=(0, 1),
              doc="the motor-failure detector on ESC telemetry (PX4's default)"),
        Param("FD_ACT_MOT_THR", 0.2, REAL32, True, 0.0, 1.0,
              doc="a motor is judged above this throttle only (PX4's default)"),
        Param("FD_ACT_MOT_C2T", 2.0, REAL32, True, 0.0, 50.0,
              doc="failed below this current per unit throttle [A] (PX4's default; a healthy "
                  "HR01 motor draws ~12 A per unit at hover)"),
        Param("FD_ACT_MOT_TOUT", 100, INT32, True, 10, 10_000,
              doc="... for longer than this [ms] (PX4's default)"),
    ]  # fmt: skip
    for i in range(1, n_rotors + 1):
        out.append(
            Param(f"PWM_MAIN_FUNC{i}", PWM_MOTOR_1 + i - 1, INT32, True, 0, 2000,
                  doc=f"main output {i} drives Motor {i} (CA_ROTOR{i - 1}, the URDF's rotor_{i})")
        )  # fmt: skip
    return out


# PX4 v1.14's stock values of the parameters above (commander_params.c, navigator_params.c,
# mavlink/module.yaml: MAV_x_CONFIG [TEL1, 0, 0], MAV_x_MODE [0, 2, 0], MAV_x_RATE [1200, 0, 0];
# imu_parameters.c; ekf2_params.c: vision fused when it comes (EKF2_EV_CTRL 15), the height
# from the GPS, a GPS on; output functions
# unassigned); what ``vehicle --params px4-defaults`` loads
PX4_V1_14_DEFAULTS: dict[str, float] = {
    "COM_RC_IN_MODE": 3,
    "COM_RCL_EXCEPT": 0,
    "NAV_RCL_ACT": 2,
    "NAV_DLL_ACT": 0,
    "MAV_0_CONFIG": TELEM1,
    "MAV_0_MODE": 0,
    "MAV_0_RATE": 1200,
    "MAV_1_CONFIG": 0,
    "MAV_1_MODE": 2,
    "MAV_1_RATE": 0,
    "SER_TEL2_BAUD": 921600,
    "IMU_INTEG_RATE": 200,
    "EKF2_PREDICT_US": EKF2_PREDICT_US_DEFAULT,
    "EKF2_EV_CTRL": 15,
    "EKF2_HGT_REF": 1,
    "EKF2_GPS_CTRL": 7,
    "EKF2_BARO_CTRL": 1,
    "EKF2_MAG_TYPE": 0,
    "EKF2_EV_DELAY": 0.0,
    "EKF2_EVP_NOISE": 0.1,
    "EKF2_EVA_NOISE": 0.1,
    "EKF2_NOAID_TOUT": 5_000_000,
    "CA_FAILURE_MODE": 0,
    "FD_ACT_EN": 1,
    "FD_ACT_MOT_THR": 0.2,
    "FD_ACT_MOT_C2T": 2.0,
    "FD_ACT_MOT_TOUT": 100,
    "COM_OF_LOSS_T": 1.0,
    "COM_OBL_RC_ACT": 0,
    "COM_DISARM_LAND": 2.0,
    "COM_DISARM_PRFLT": 10.0,
    "COM_FAIL_ACT_T": 5.0,
    "MIS_TAKEOFF_ALT": 2.5,
    "MPC_TKO_SPEED": 1.5,
    "MPC_LAND_SPEED": 0.7,
    "MPC_XY_VEL_MAX": 12.0,
    **{f"PWM_MAIN_FUNC{i}": 0 for i in range(1, 17)},
}


def load_px4_defaults(table: ParamTable) -> list[str]:
    """Set the table's writable parameters to PX4 v1.14's stock values (the airframe's
    geometry stays); returns the names changed."""
    changed = []
    for name, value in PX4_V1_14_DEFAULTS.items():
        if name in table and table.param(name).writable:
            p = table.param(name)
            p.value = float(value)  # stock values may lie outside this vehicle's emulated set
            changed.append(name)
    return changed


def position_params(hover_thrust: float) -> list[Param]:
    """MPC_* of v1.14's mc_pos_control (PositionControl's gains and limits) with PX4's
    defaults, but MPC_THR_HOVER: the airframe's own normalised hover thrust."""
    from mavlink_bridge.px4.mc_pos_control import PositionGains

    g = PositionGains()
    return [
        Param("MPC_XY_P", g.xy_p, REAL32, True, 0.0, 2.0, doc="horizontal position gain [1/s]"),
        Param("MPC_Z_P", g.z_p, REAL32, True, 0.0, 2.0, doc="vertical position gain [1/s]"),
        Param("MPC_XY_VEL_P_ACC", g.xy_vel_p, REAL32, True, 1.2, 5.0, doc="horizontal velocity P"),
        Param("MPC_XY_VEL_I_ACC", g.xy_vel_i, REAL32, True, 0.0, 60.0, doc="horizontal velocity I"),
        Param("MPC_XY_VEL_D_ACC", g.xy_vel_d, REAL32, True, 0.1, 2.0, doc="horizontal velocity D"),
        Param("MPC_Z_VEL_P_ACC", g.z_vel_p, REAL32, True, 2.0, 15.0, doc="vertical velocity P"),
        Param("MPC_Z_VEL_I_ACC", g.z_vel_i, REAL32, True, 0.2, 3.0, doc="vertical velocity I"),
        Param("MPC_Z_VEL_D_ACC", g.z_vel_d, REAL32, True, 0.0, 2.0, doc="vertical velocity D"),
        Param("MPC_Z_VEL_MAX_UP", g.z_vel_max_up_m_s, REAL32, True, 0.5, 8.0, doc="climb limit [m/s]"),
        Param("MPC_Z_VEL_MAX_DN", g.z_vel_max_dn_m_s, REAL32, True, 0.5, 4.0, doc="descent limit [m/s]"),
        Param("MPC_TILTMAX_AIR", math.degrees(g.tilt_max_rad), REAL32, True, 20.0, 89.0,
              doc="tilt limit of the position controller [deg]"),
        Param("MPC_THR_HOVER", round(hover_thrust, 4), REAL32, True, 0.1, 0.8,
              doc="this airframe's normalised hover thrust (per-axis allocator scale, v1.14)"),
        Param("MPC_THR_MIN", g.thr_min, REAL32, True, 0.05, 1.0, doc="least collective thrust"),
        Param("MPC_THR_MAX", g.thr_max, REAL32, True, 0.0, 1.0, doc="largest collective thrust"),
    ]  # fmt: skip


def position_gains(table: ParamTable) -> Any:
    """The :class:`~.mc_pos_control.PositionGains` the table's MPC_* values say."""
    from mavlink_bridge.px4.mc_pos_control import PositionGains

    return PositionGains(
        xy_p=table["MPC_XY_P"], z_p=table["MPC_Z_P"], xy_vel_p=table["MPC_XY_VEL_P_ACC"],
        xy_vel_i=table["MPC_XY_VEL_I_ACC"], xy_vel_d=table["MPC_XY_VEL_D_ACC"],
        z_vel_p=table["MPC_Z_VEL_P_ACC"], z_vel_i=table["MPC_Z_VEL_I_ACC"],
        z_vel_d=table["MPC_Z_VEL_D_ACC"], xy_vel_max_m_s=table["MPC_XY_VEL_MAX"],
        z_vel_max_up_m_s=table["MPC_Z_VEL_MAX_UP"], z_vel_max_dn_m_s=table["MPC_Z_VEL_MAX_DN"],
        tilt_max_rad=math.radians(table["MPC_TILTMAX_AIR"]), thr_hover=table["MPC_THR_HOVER"],
        thr_min=table["MPC_THR_MIN"], thr_max=table["MPC_THR_MAX"],
    )  # fmt: skip


def inner_loop_params(att: Any = None, rate: Any = None) -> list[Param]:
    """MC_* gains and limits of PX4's attitude and rate controllers, IMU_GYRO_RATEMAX."""
    from mavlink_bridge.px4.inner_loop import AttitudeGains, RateGains

    att = att or AttitudeGains()
    rate = rate or RateGains()
    # the ranges are v1.14's metadata (mc_att_control_params.c, mc_rate_control_params.c,
    # imu_gyro_parameters.c), which QGroundControl enforces; the firmware's param_set does
    # not, and this table is the stricter of the two
    out = [
        Param("MC_ROLL_P", att.roll_p, REAL32, True, 0.0, 12.0, doc="roll attitude gain [1/s]"),
        Param("MC_PITCH_P", att.pitch_p, REAL32, True, 0.0, 12.0, doc="pitch attitude gain"),
        Param("MC_YAW_P", att.yaw_p, REAL32, True, 0.0, 5.0, doc="yaw attitude gain"),
        Param("MC_YAW_WEIGHT", att.yaw_weight, REAL32, True, 0.0, 1.0, doc="yaw weight"),
        Param(
            "IMU_GYRO_RATEMAX",
            500,
            INT32,
            True,
            allowed=(100, 200, 250, 500, 1000),
            doc="inner-loop rate [Hz] (must divide the physics rate)",
        ),
        Param(
            "IMU_GYRO_CUTOFF",
            rate.gyro_cutoff_hz,
            REAL32,
            True,
            0.0,
            1000.0,
            doc="gyro low-pass [Hz] (second-order Butterworth; 0: none)",
        ),
        Param(
            "IMU_DGYRO_CUTOFF",
            rate.d_cutoff_hz,
            REAL32,
            True,
            0.0,
            1000.0,
            doc="rate derivative low-pass [Hz] (first order; 0: none)",
        ),
    ]
    # v1.14's ranges per axis: P, D (None: no maximum) and K
    p_max, d_max, k_min = (0.5, 0.6, 0.6), (0.01, math.inf, math.inf), (0.01, 0.01, 0.0)
    for axis, name, lim_name in ((0, "ROLL", "RR"), (1, "PITCH", "PR"), (2, "YAW", "YR")):
        out += [
            Param(
                f"MC_{name}RATE_P",
                rate.p[axis],
                REAL32,
                True,
                0.01 if axis < 2 else 0.0,
                p_max[axis],
                doc=f"{name.lower()} rate P (times K: tuned_gains)",
            ),
            Param(
                f"MC_{name}RATE_I",
                rate.i[axis],
                REAL32,
                True,
                0.0,
                math.inf,
                doc=f"{name.lower()} rate I (times K)",
            ),
            Param(
                f"MC_{name}RATE_D",
                rate.d[axis],
                REAL32,
                True,
                0.0,
                d_max[axis],
                doc=f"{name.lower()} rate D (times K)",
            ),
            Param(
                f"MC_{name}RATE_FF",
                rate.ff[axis],
                REAL32,
                True,
                0.0,
                math.inf,
                doc=f"{name.lower()} rate feed-forward (PX4's default)",
            ),
            Param(
                f"MC_{name}RATE_K",
                rate.k[axis],
                REAL32,
                True,
                k_min[axis],
                5.0,
                doc=f"{name.lower()} rate gain K: multiplies P, I and D (tuned_gains)",
            ),
            Param(
                f"MC_{lim_name}_INT_LIM",
                rate.int_lim[axis],
                REAL32,
                True,
                0.0,
                math.inf,
                doc="rate integral limit",
            ),
            Param(
                f"MC_{name}RATE_MAX",
                math.degrees(att.rate_max_rad_s[axis]),
                REAL32,
                True,
                0.0,
                1800.0,
                doc="body-rate limit [deg/s]",
            ),
        ]
    return out


def inner_loop_gains(table: ParamTable) -> tuple[Any, Any]:
    """(AttitudeGains, RateGains) from the table's MC_* values."""
    from mavlink_bridge.px4.inner_loop import AttitudeGains, RateGains

    names = ("ROLL", "PITCH", "YAW")
    att = AttitudeGains(
        roll_p=table["MC_ROLL_P"],
        pitch_p=table["MC_PITCH_P"],
        yaw_p=table["MC_YAW_P"],
        yaw_weight=table["MC_YAW_WEIGHT"],
        rate_max_rad_s=tuple(math.radians(table[f"MC_{n}RATE_MAX"]) for n in names),  # type: ignore[arg-type]
    )
    rate = RateGains(
        p=tuple(table[f"MC_{n}RATE_P"] for n in names),  # type: ignore[arg-type]
        i=tuple(table[f"MC_{n}RATE_I"] for n in names),  # type: ignore[arg-type]
        d=tuple(table[f"MC_{n}RATE_D"] for n in names),  # type: ignore[arg-type]
        ff=tuple(table[f"MC_{n}RATE_FF"] for n in names),  # type: ignore[arg-type]
        int_lim=tuple(table[f"MC_{k}_INT_LIM"] for k in ("RR", "PR", "YR")),  # type: ignore[arg-type]
        d_cutoff_hz=table["IMU_DGYRO_CUTOFF"],
        k=tuple(table[f"MC_{n}RATE_K"] for n in names),  # type: ignore[arg-type]
        gyro_cutoff_hz=table["IMU_GYRO_CUTOFF"],
    )
    return att, rate
