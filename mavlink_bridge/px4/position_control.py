"""The simulated vehicle's onboard position controller: Hold, take-off, land, failsafe.

A stand-in for PX4's mc_pos_control, not PX4's algorithm: a fully-actuated vehicle can hold
itself level while it moves, so one law serves every auto mode.  Position error -> velocity
setpoint (gain ``pos_p``, limited to the horizontal speed limit and the climb/descent speeds),
velocity error -> world force ``m (g e3 + vel_p (v_sp - v))``, level attitude with the yaw
held by a PD on SO(3) (``att_p``, ``rate_p``) plus the gyroscopic term, and the wrench
allocated with the vehicle's own pseudo-inverse (rotor commands clipped at 0; the simulator
clips at ``u_max``).  Frames: world ENU, body FLU (the controllers' frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation
from dynamics.frames import cross, quat_to_rot, rot_from_euler_zyx, vee
from dynamics.state import State

Vec = NDArray[Any]


@dataclass(frozen=True)
class PositionGains:
    """Gains and limits of the onboard controller (the HRV_* and MPC_* parameters)."""

    pos_p: float = 1.0  # [1/s]
    vel_p: float = 2.0  # [1/s]
    att_p: float = 25.0  # [1/s^2]
    rate_p: float = 10.0  # [1/s]
    xy_vel_max_m_s: float = 2.0
    climb_m_s: float = 1.5
    descent_m_s: float = 0.7


@dataclass(frozen=True)
class Setpoint:
    """Where the vehicle should be: a position (ENU) and yaw; ``descend`` overrides height.

    ``descend`` (landing): the vertical velocity setpoint is ``-descent_m_s`` whatever the
    height error, the horizontal position is held.
    """

    p_W: Vec
    yaw_rad: float
    descend: bool = False
    v_W: Vec | None = None  # a velocity setpoint (feed-forward, or alone without a position)
    hold_position: bool = True  # False: fly v_W alone (no position loop)


def yaw_of(state: State) -> float:
    R = quat_to_rot(state.q_WB)
    return math.atan2(R[1, 0], R[0, 0])


def velocity_setpoint(state: State, sp: Setpoint, gains: PositionGains) -> Vec:
    """Velocity setpoint (ENU) of the position loop, with its limits."""
    v = np.zeros(3)
    if sp.hold_position:
        v = gains.pos_p * (np.asarray(sp.p_W, dtype=float) - state.p_W)
    if sp.v_W is not None:
        v = v + np.asarray(sp.v_W, dtype=float)
    xy = math.hypot(v[0], v[1])
    if xy > gains.xy_vel_max_m_s:
        v[:2] *= gains.xy_vel_max_m_s / xy
    v[2] = -gains.descent_m_s if sp.descend else min(max(v[2], -gains.descent_m_s), gains.climb_m_s)
    return v


def position_command(
    state: State,
    sp: Setpoint,
    alloc: Allocation,
    mass_kg: float,
    J: Vec,
    g_m_s2: float,
    gains: PositionGains,
) -> Vec:
    """Rotor command ``u`` [Hz^2] that flies ``state`` towards ``sp``, level, yaw held."""
    v_sp = velocity_setpoint(state, sp, gains)
    f_W = mass_kg * (np.array([0.0, 0.0, g_m_s2]) + gains.vel_p * (v_sp - state.v_W))
    R = quat_to_rot(state.q_WB)
    R_des = rot_from_euler_zyx(np.array([0.0, 0.0, sp.yaw_rad]))
    e_R = 0.5 * vee(R_des.T @ R - R.T @ R_des)
    w = state.w_B
    tau = J @ (-gains.att_p * e_R - gains.rate_p * w) + cross(w, J @ w)
    return np.maximum(alloc.wrench_to_u(R.T @ f_W, tau), 0.0)
