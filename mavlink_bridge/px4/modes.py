"""PX4 flight modes as MAVLink carries them.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``
(``src/modules/commander/px4_custom_mode.h``), and MAV_CMD_DO_SET_MODE takes
``param1 = base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main, param3 = sub``.
The names are the ones MAVProxy and QGroundControl print for a PX4 vehicle.
"""

from __future__ import annotations

import enum

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 5, 6, 7
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND = 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 main/sub mode."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main and sub modes are bytes, got {main}/{sub}")
    return (main << 16) | (sub << 24)


def split_custom_mode(value: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT.custom_mode."""
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


class FlightMode(enum.Enum):
    """The modes the simulated vehicle flies (value: PX4's main and sub mode)."""

    OFFBOARD = (MAIN_OFFBOARD, 0)
    TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    HOLD = (MAIN_AUTO, SUB_AUTO_LOITER)
    LAND = (MAIN_AUTO, SUB_AUTO_LAND)

    @property
    def custom_mode(self) -> int:
        return custom_mode(*self.value)

    @property
    def px4_name(self) -> str:
        return mode_name(*self.value)

    @classmethod
    def from_px4(cls, main: int, sub: int) -> FlightMode | None:
        """The mode DO_SET_MODE asks for, or None when the vehicle does not fly it.

        PX4 treats AUTO without a sub mode, and AUTO.READY, as Hold on a multicopter.
        """
        if main == MAIN_AUTO and sub in (0, SUB_AUTO_READY):
            sub = SUB_AUTO_LOITER
        if main == MAIN_OFFBOARD:
            sub = 0
        for m in cls:
            if m.value == (main, sub):
                return m
        return None


# What each mode needs to run and to be armed in: v1.14's getModeRequirements
# (src/modules/commander/ModeUtil/mode_requirements.cpp), for the modes flown here; the
# angular-velocity, attitude and altitude estimates, which this vehicle always has, left out.
# None of them needs manual control (MANUAL, ALTCTL, POSCTL, ACRO and STAB do, absent here).
LOCAL_POSITION, GLOBAL_POSITION, OFFBOARD_SIGNAL = "local position", "global position", "offboard"
MODE_REQUIREMENTS: dict[FlightMode, frozenset[str]] = {
    FlightMode.OFFBOARD: frozenset({OFFBOARD_SIGNAL}),
    FlightMode.TAKEOFF: frozenset({LOCAL_POSITION}),
    FlightMode.HOLD: frozenset({LOCAL_POSITION, GLOBAL_POSITION}),  # AUTO_LOITER
    FlightMode.LAND: frozenset({LOCAL_POSITION}),
}

_MAIN_NAMES = {
    MAIN_MANUAL: "MANUAL",
    MAIN_ALTCTL: "ALTCTL",
    MAIN_POSCTL: "POSCTL",
    MAIN_AUTO: "AUTO",
    MAIN_ACRO: "ACRO",
    MAIN_OFFBOARD: "OFFBOARD",
    MAIN_STABILIZED: "STABILIZED",
}
_AUTO_NAMES = {
    SUB_AUTO_READY: "READY",
    SUB_AUTO_TAKEOFF: "TAKEOFF",
    SUB_AUTO_LOITER: "LOITER",
    SUB_AUTO_MISSION: "MISSION",
    SUB_AUTO_RTL: "RTL",
    SUB_AUTO_LAND: "LAND",
}


def mode_name(main: int, sub: int = 0) -> str:
    """PX4's name of a main/sub mode ("OFFBOARD", "AUTO.LOITER", ...); "UNKNOWN" otherwise."""
    name = _MAIN_NAMES.get(main)
    if name is None:
        return "UNKNOWN"
    if main == MAIN_AUTO:
        sub_name = _AUTO_NAMES.get(sub)
        return f"AUTO.{sub_name}" if sub_name else "AUTO"
    return name
