"""The simulated vehicle's parameters, and how PX4 puts them on the wire.

Three groups, listed by PARAM_REQUEST_LIST in name order (PX4 lists its table sorted):

* the airframe from the URDF (:mod:`.airframe`): read-only, a PARAM_SET is answered with the
  unchanged value (the geometry is the URDF's, not a setting);
* PX4's offboard, failsafe and auto-mode parameters the vehicle honours: COM_OF_LOSS_T,
  COM_OBL_RC_ACT (4 Land, 5 Hold), COM_DISARM_LAND, MIS_TAKEOFF_ALT, MPC_TKO_SPEED,
  MPC_LAND_SPEED, MPC_XY_VEL_MAX;
* the vehicle's own knobs (HRV_*): the gains of its onboard position controller, a stand-in
  for PX4's (see :mod:`.position_control`), and read-only facts (rates, signing).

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


def vehicle_params(
    airframe: dict[str, float | int],
    *,
    rate_hz: float,
    physics_hz: float,
    offboard_loss_s: float = 0.5,
    loss_action: int = 4,
    signing: bool = False,
    inner: tuple[Any, Any] | None = None,
) -> ParamTable:
    """The parameter table of the simulated vehicle (PX4 names where PX4 has the parameter).

    ``inner``: the (AttitudeGains, RateGains) of PX4's inner loop the vehicle runs on the
    attitude path (:func:`~.inner_loop.tuned_gains`); PX4's defaults when None.
    """
    int_names = {"MAV_TYPE", "CA_AIRFRAME", "CA_METHOD", "CA_ROTOR_COUNT"}
    params = [
        Param(n, float(v), INT32 if n in int_names else REAL32, doc="from the URDF")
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
            allowed=tuple(OBL_ACTIONS),
            doc="offboard loss action: 4 Land, 5 Hold",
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
            10.0,
            doc="horizontal speed limit of the auto modes [m/s]",
        ),
        Param(
            "HRV_POS_P",
            1.0,
            REAL32,
            True,
            0.05,
            10.0,
            doc="onboard position controller: position gain [1/s]",
        ),
        Param(
            "HRV_VEL_P",
            2.0,
            REAL32,
            True,
            0.1,
            20.0,
            doc="onboard position controller: velocity gain [1/s]",
        ),
        Param(
            "HRV_ATT_P",
            25.0,
            REAL32,
            True,
            1.0,
            200.0,
            doc="onboard attitude hold: attitude gain [1/s^2]",
        ),
        Param(
            "HRV_RATE_P",
            10.0,
            REAL32,
            True,
            0.5,
            100.0,
            doc="onboard attitude hold: rate gain [1/s]",
        ),
        Param("HRV_RATE_HZ", rate_hz, REAL32, doc="control (ODOMETRY) rate [Hz], --rate-hz"),
        Param("HRV_PHYS_HZ", physics_hz, REAL32, doc="physics rate [Hz], --physics-hz"),
        Param("HRV_SIGNING", 1 if signing else 0, INT32, doc="MAVLink 2 signing, --signing-key"),
    ]
    params += inner_loop_params(*(inner or (None, None)))
    return ParamTable(params)


def inner_loop_params(att: Any = None, rate: Any = None) -> list[Param]:
    """MC_* gains and limits of PX4's attitude and rate controllers, IMU_GYRO_RATEMAX."""
    from mavlink_bridge.px4.inner_loop import AttitudeGains, RateGains

    att = att or AttitudeGains()
    rate = rate or RateGains()
    out = [
        Param("MC_ROLL_P", att.roll_p, REAL32, True, 0.0, 50.0, doc="roll attitude gain [1/s]"),
        Param("MC_PITCH_P", att.pitch_p, REAL32, True, 0.0, 50.0, doc="pitch attitude gain"),
        Param("MC_YAW_P", att.yaw_p, REAL32, True, 0.0, 50.0, doc="yaw attitude gain"),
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
            "IMU_DGYRO_CUTOFF",
            rate.d_cutoff_hz,
            REAL32,
            True,
            1.0,
            200.0,
            doc="rate derivative low-pass [Hz]",
        ),
    ]
    for axis, name, lim_name in ((0, "ROLL", "RR"), (1, "PITCH", "PR"), (2, "YAW", "YR")):
        out += [
            Param(f"MC_{name}RATE_P", rate.p[axis], REAL32, True, 0.0, 5.0, doc="rate P"),
            Param(f"MC_{name}RATE_I", rate.i[axis], REAL32, True, 0.0, 20.0, doc="rate I"),
            Param(f"MC_{name}RATE_D", rate.d[axis], REAL32, True, 0.0, 1.0, doc="rate D"),
            Param(f"MC_{name}RATE_FF", rate.ff[axis], REAL32, True, 0.0, 5.0, doc="rate FF"),
            Param(
                f"MC_{lim_name}_INT_LIM",
                rate.int_lim[axis],
                REAL32,
                True,
                0.0,
                1.0,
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
    )
    return att, rate
