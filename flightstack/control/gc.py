"""Geometric controller (thesis section 4.2.1) with the corrections of SPEC section 6.

``e_a = 1/2 vee(R_r^T R - R^T R_r)``, ``e_w = w - R^T R_r w_r``;
``v_p = p_r'' - K_p1 e_p - K_p2 e_p' - K_p3 int e_p`` and
``v_R = w_r' - K_R1 e_a - K_R2 e_w - K_R3 int e_a`` (eqs. 4.5-4.6, proportional gains first);
``u = K_T^-1 (-b + v)`` with ``K_T = blkdiag(R/m, J^-1) A`` and ``b = [-g e3; -J^-1 (w x J w)]``,
evaluated as ``u = A^-1 [m R^T (v_p + g e3); J v_R + w x J w]`` (the same expression, no 6x6
inverse per step).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation, BoundedAllocation, shared_allocation
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control.gains import GCGains
from flightstack.control.kernels import gc_update
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


class GeometricController:
    """Geometric controller with integral terms on position and attitude."""

    def __init__(
        self,
        vehicle: VehicleModel,
        gains: GCGains,
        dt_s: float,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
        allocation: Allocation | None = None,
        bounded: BoundedAllocation | None = None,
    ) -> None:
        self.name = "gc"
        self.dt_s = dt_s
        self.gains = gains
        self.m = float(vehicle.mass_kg)
        self.J = np.array(vehicle.inertia_kg_m2, dtype=float)
        self.g = float(g_m_s2)
        self.alloc = shared_allocation(vehicle, allocation)
        self._k = np.array(
            [getattr(gains, name) for name in ("k_p1", "k_p2", "k_p3", "k_r1", "k_r2", "k_r3")],
            dtype=float,
        )
        self.int_e_p = np.zeros(3)
        self.int_e_a = np.zeros(3)
        # actuator protection: bounded allocation; integrals held while it saturates
        self.bounded = bounded
        self.saturated = False
        self._A_f = np.ascontiguousarray(self.alloc.A_pinv[:, :3])
        self._A_tau = np.ascontiguousarray(self.alloc.A_pinv[:, 3:])
        self._u_max = bounded.u_max if bounded is not None else np.ones(self.alloc.n)

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        self.int_e_p = np.zeros(3)
        self.int_e_a = np.zeros(3)

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        # the whole update is one compiled kernel (flightstack.control.kernels.gc_update)
        u, self.saturated = gc_update(
            state.p_W, state.v_W, state.q_WB, state.w_B, ref.p_W, ref.v_W, ref.a_W, ref.q_WB,
            ref.w_B, ref.w_dot_B, self._k, self.m, self.g, self.J, self.int_e_p, self.int_e_a,
            float(self.dt_s), self._A_f, self._A_tau, self.bounded is not None, self._u_max,
        )  # fmt: skip
        return u
