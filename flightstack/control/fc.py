"""Flatness-based controller (thesis section 4.2.2) with the corrections of SPEC section 5.

State ``x = [p, v, delta, w]`` (delta = ZYX Euler angles), flat input ``mu = [f_W, tau]`` with
``x' = A(delta) x + B mu - g``.  The LQR gain ``K_f`` comes from ``A_0 = A(delta = 0)`` (T = I)
by ``scipy.linalg.solve_continuous_are``; option ``schedule=True`` recomputes it at
``T(delta_r)`` whenever the reference attitude changes.
``mu = mu_r - K_f (x - x_r)``, ``mu_r = [m (p_r'' + g e3); J w_r']`` and
``u = A^-1 [R(delta)^T mu_p; mu_tau + w x J w]``.  The yaw error is wrapped to (-pi, pi].
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation, BoundedAllocation, shared_allocation
from dynamics.frames import euler_rate_matrix
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control.gains import FCGains
from flightstack.control.kernels import fc_attitude_error, fc_update
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


def lqr_gain(mass_kg: float, J: Vec, gains: FCGains, T: Vec | None = None) -> Vec:
    """``K_f`` (6 x 12) of the flat model linearised with Euler-rate matrix ``T`` (default I)."""
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[6:9, 9:12] = np.eye(3) if T is None else T
    B = np.zeros((12, 6))
    B[3:6, 0:3] = np.eye(3) / mass_kg
    B[9:12, 3:6] = np.linalg.inv(J)
    import scipy.linalg  # here: 0.2-0.3 s of every process start otherwise, FC or not

    Q, R = np.diag(gains.q_diag), np.diag(gains.r_diag)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


class FlatnessController:
    """Flatness-based LQR controller; stateless apart from the (scheduled) gain."""

    def __init__(
        self,
        vehicle: VehicleModel,
        gains: FCGains,
        dt_s: float,
        schedule: bool = False,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
        allocation: Allocation | None = None,
        bounded: BoundedAllocation | None = None,
    ) -> None:
        self.name = "fc"
        self.dt_s = dt_s
        self.gains = gains
        self.m = float(vehicle.mass_kg)
        self.J = np.array(vehicle.inertia_kg_m2, dtype=float)
        self.g = float(g_m_s2)
        self.schedule = schedule
        self.alloc = shared_allocation(vehicle, allocation)
        self.K = np.ascontiguousarray(lqr_gain(self.m, self.J, gains))
        self._K0 = self.K
        self._scheduled_at: Vec | None = None
        self.bounded = bounded  # actuator protection: the bounded allocation (no integral here)
        self.saturated = False
        self._A_f = np.ascontiguousarray(self.alloc.A_pinv[:, :3])
        self._A_tau = np.ascontiguousarray(self.alloc.A_pinv[:, 3:])
        self._u_max = bounded.u_max if bounded is not None else np.ones(self.alloc.n)

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        self.K = self._K0
        self._scheduled_at = None

    def _gain(self, delta_r: Vec) -> Vec:
        if not self.schedule:
            return self.K
        if self._scheduled_at is None or np.max(np.abs(delta_r - self._scheduled_at)) > 1e-9:
            self.K = np.ascontiguousarray(
                lqr_gain(self.m, self.J, self.gains, euler_rate_matrix(delta_r))
            )
            self._scheduled_at = delta_r.copy()
        return self.K

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        # the whole update is one compiled kernel (flightstack.control.kernels.fc_update); the
        # scheduled gain is chosen here from the reference attitude
        K = self._gain(fc_attitude_error(ref.q_WB, ref.q_WB)[1]) if self.schedule else self.K
        u, self.saturated = fc_update(
            state.p_W, state.v_W, state.q_WB, state.w_B, ref.p_W, ref.v_W, ref.a_W, ref.q_WB,
            ref.w_B, ref.w_dot_B, K, self.m, self.g, self.J, self._A_f, self._A_tau,
            self.bounded is not None, self._u_max,
        )  # fmt: skip
        return u
