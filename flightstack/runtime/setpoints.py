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
asked for).

PX4's attitude law is a proportional one, ``rate_sp = MC_*_P e`` (v1.14's
``AttitudeControl::update``; roll/pitch rates of SET_ATTITUDE_TARGET are not taken beside an
attitude): a setpoint turning at ``w`` is followed ``w / P`` behind, 1.4 deg on NT03 for the
HC at the ranges' largest gains (12 on roll and pitch).  The setpoint therefore leads: the
attitude sent is the controller's rotated on by ``w_i / P_i`` about each body axis (``w``
the HC's ``w_d``, the reference's ``w_B`` for FC and GC), so that PX4's law asks for ``w``
when the vehicle is where the controller wants it.  The gains are those
``flightstack px4-params`` writes for the same URDF (:func:`~mavlink_bridge.px4.inner_loop.
tuned_gains`).  Newtons become PX4's normalised thrust through PX4's own normalisation of the
effectiveness built from the same CA_* parameters (:class:`~mavlink_bridge.px4.inner_loop.
ControlAllocator`), computed once from the URDF on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation, shared_allocation
from dynamics.frames import flu_to_frd, q_enu_flu_to_ned_frd, quat_from_axis_angle, quat_mul
from dynamics.model import VehicleModel
from flightstack.reference import Reference
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.inner_loop import ControlAllocator, tuned_gains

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

    def __init__(
        self, vehicle: VehicleModel, allocation: Allocation | None = None, lead: bool = True
    ) -> None:
        self.alloc = shared_allocation(vehicle, allocation)
        values = airframe_values(vehicle)
        self.px4 = ControlAllocator(values)
        att, _ = tuned_gains(values, vehicle.inertia_kg_m2)
        # PX4's attitude loop's time constant per body axis (MC_ROLL_P, MC_PITCH_P, MC_YAW_P:
        # yaw's small-signal gain, its weight divided out): how far the setpoint leads
        gains = np.array([att.roll_p, att.pitch_p, att.yaw_p])
        self.lead_s = 1.0 / gains if lead else np.zeros(3)

    def lead(self, q_WB: Vec, w_B: Vec) -> Vec:
        """``q_WB`` rotated on by ``w_B * lead_s`` (body axes, FLU; a first-order step)."""
        step = np.asarray(w_B, dtype=float) * self.lead_s
        angle = float(np.linalg.norm(step))
        if angle < 1e-12:
            return q_WB
        return quat_mul(q_WB, quat_from_axis_angle(step / angle, angle))

    def setpoint(self, controller: Any, u: Vec, ref: Reference) -> AttitudeSetpoint:
        q = getattr(controller, "q_d", None)
        if q is not None:  # the HC's desired attitude and its rate
            w = getattr(controller, "last", {}).get("w_d")
            q_WB = np.asarray(q, dtype=float)
        else:
            q_WB, w = np.asarray(ref.q_WB, dtype=float), ref.w_B
        if w is not None:
            q_WB = self.lead(q_WB, np.asarray(w, dtype=float))
        f_sp = getattr(controller, "f_B_sp", None)
        f_B = self.alloc.F @ np.asarray(u, dtype=float) if f_sp is None else np.asarray(f_sp)
        _, thrust = self.px4.normalise(np.zeros(3), flu_to_frd(f_B))
        yaw_rate = getattr(controller, "yaw_rate_W", None)  # ENU: about the world's up axis
        return AttitudeSetpoint(
            q_enu_flu_to_ned_frd(q_WB), thrust, q_WB, f_B,
            None if yaw_rate is None else -float(yaw_rate),
        )  # fmt: skip
