"""How our controllers fly through PX4's own offboard interface (SPEC §13).

PX4 takes an attitude and a 3-D normalised thrust (SET_ATTITUDE_TARGET with
``thrust_body``); its attitude and rate loops and its allocator then stand between our
controller and the rotors.  What each controller hands over:

* HC (every variant): its internal desired attitude ``q_d`` and ``f_c d*``, the force along
  the zero-moment direction; the position and zero-moment layers run offboard, PX4's
  attitude law replaces the HC's inner torque law;
* FC, GC: the reference attitude ``q_r`` and their force command in the body frame of the
  measured attitude, ``R_WB^T f_W``.

Both forces are read off the controller's rotor command as ``F u`` (the force rows of the
allocation: every controller allocates its body force exactly, so this is the force it
asked for).  Newtons become PX4's normalised thrust through PX4's own normalisation of the
effectiveness built from the same CA_* parameters (:class:`~mavlink_bridge.px4.inner_loop.
ControlAllocator`), computed once from the URDF on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation, shared_allocation
from dynamics.frames import flu_to_frd, q_enu_flu_to_ned_frd
from dynamics.model import VehicleModel
from flightstack.reference import Reference
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.inner_loop import ControlAllocator

Vec = NDArray[Any]
SETPOINTS = ("motors", "attitude")


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What goes into SET_ATTITUDE_TARGET: attitude body -> NED, normalised FRD thrust."""

    q_ned_frd: Vec
    thrust_body: Vec
    q_WB: Vec  # the same attitude in our frames (ENU/FLU), for logs
    f_B_n: Vec  # the same force in Newtons, body FLU
    # PX4's yaw feed-forward (NED, about the world's down axis) [rad/s]; None: ignored
    yaw_rate_ned: float | None = None


class AttitudePath:
    """Controller output -> PX4 attitude setpoint, for one vehicle."""

    def __init__(self, vehicle: VehicleModel, allocation: Allocation | None = None) -> None:
        self.alloc = shared_allocation(vehicle, allocation)
        self.px4 = ControlAllocator(airframe_values(vehicle))

    def setpoint(self, controller: Any, u: Vec, ref: Reference) -> AttitudeSetpoint:
        q = getattr(controller, "q_d", None)
        q_WB = np.asarray(q if q is not None else ref.q_WB, dtype=float)
        f_sp = getattr(controller, "f_B_sp", None)
        f_B = self.alloc.F @ np.asarray(u, dtype=float) if f_sp is None else np.asarray(f_sp)
        _, thrust = self.px4.normalise(np.zeros(3), flu_to_frd(f_B))
        yaw_rate = getattr(controller, "yaw_rate_W", None)  # ENU: about the world's up axis
        return AttitudeSetpoint(
            q_enu_flu_to_ned_frd(q_WB), thrust, q_WB, f_B,
            None if yaw_rate is None else -float(yaw_rate),
        )  # fmt: skip
