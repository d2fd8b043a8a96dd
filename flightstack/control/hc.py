"""Hierarchical controller (thesis chapter 3) with the corrections of SPEC section 4.

Variants, selected by name:

``hc-original``  section 3.2: no d*-derivative term in nu, no integral (k_pi ignored);
``hc-revised``   section 3.3: with the ``- R(q_d) d*_dot f_c`` term, no integral;
``hc``           section 3.4 (improved): both.

All variants use the jerk feed-forward ``m p_r'''`` inside nu (erratum 1), ``K = F_bar F_bar^T``
in ``M_K^+`` (via :class:`dynamics.allocation.Allocation`), shortest-path quaternion errors
(erratum 5), a floor on ``f_c`` (erratum 7) and one of three ``w_d_dot`` policies (erratum 6).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation, BoundedAllocation, shared_allocation
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control import kernels as hc_kernels
from flightstack.control.base import ControllerError, check_option
from flightstack.control.gains import HCGains
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings
log = logging.getLogger(__name__)

HC_VARIANTS = ("hc-original", "hc-revised", "hc")
W_D_DOT_POLICIES = ("filtered", "analytic", "zero")
OMEGA_DELTA_FORMS = ("plain", "rotated")
E3 = np.array([0.0, 0.0, 1.0])
# anti-windup constants (back-calculation; defined beside the kernel that applies them)
AW_FORCE_TAU_S = hc_kernels.AW_FORCE_TAU_S
AW_ATTITUDE_RATE = hc_kernels.AW_ATTITUDE_RATE


@dataclass(frozen=True)
class HCOptions:
    """Options of the hierarchical controller.

    Attributes
    ----------
    variant : str
        ``hc-original``, ``hc-revised`` or ``hc``.
    w_d_dot : str
        ``filtered`` (first-order dirty derivative of w_d, default), ``analytic`` (closed-form
        derivative along the nominal model, neglecting the reference snap and d*'s second
        derivative) or ``zero``.  Raw differencing is not offered: w_d jumps on attitude steps.
    w_d_dot_tau_s : float
        Time constant of the ``filtered`` derivative [s].
    omega_delta : str
        ``plain``: w - w_d (thesis);  ``rotated``: w - R(q_Delta)^T w_d.
    f_c_floor_n : float or None
        Lower bound on the thrust intensity f_c [N]; default 10 % of the weight.
    """

    variant: str = "hc"
    w_d_dot: str = "filtered"
    w_d_dot_tau_s: float = 0.01
    omega_delta: str = "plain"
    f_c_floor_n: float | None = None

    def __post_init__(self) -> None:
        check_option("variant", self.variant, HC_VARIANTS)
        check_option("w_d_dot", self.w_d_dot, W_D_DOT_POLICIES)
        check_option("omega_delta", self.omega_delta, OMEGA_DELTA_FORMS)
        if not (math.isfinite(self.w_d_dot_tau_s) and self.w_d_dot_tau_s > 0):
            raise ControllerError(f"w_d_dot_tau_s must be positive, got {self.w_d_dot_tau_s!r}")


class HierarchicalController:
    """The hierarchical controller; states f_c, q_d and the integral xi of e_p."""

    def __init__(
        self,
        vehicle: VehicleModel,
        gains: HCGains,
        dt_s: float,
        options: HCOptions | None = None,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
        allocation: Allocation | None = None,
        bounded: BoundedAllocation | None = None,
    ) -> None:
        self.options = options or HCOptions()
        self.name = self.options.variant
        self.gains = gains
        self.dt_s = dt_s
        self.m = vehicle.mass_kg
        self.J = np.array(vehicle.inertia_kg_m2)
        self.g = g_m_s2
        self.alloc = shared_allocation(vehicle, allocation)
        self.use_integral = self.options.variant == "hc"
        self.use_d_dot = self.options.variant != "hc-original"
        g_ = gains
        k_pi = g_.k_pi if self.use_integral else 0.0
        if self.use_integral and not g_.k_pd * g_.k_pp > self.m * k_pi:
            raise ControllerError(
                f"gain condition k_pd*k_pp > m*k_pi fails: {g_.k_pd}*{g_.k_pp} = "
                f"{g_.k_pd * g_.k_pp:.4g} <= {self.m:.4g}*{k_pi} = {self.m * k_pi:.4g}; "
                "lower k_pi or raise k_pd, k_pp"
            )
        m = self.m
        self._c_ep = g_.k_pd * g_.k_pp / m - k_pi
        self._c_ev = g_.k_pd**2 / m - g_.k_pp
        self._c_xi = g_.k_pd * k_pi / m
        self._c_fd = g_.k_pd / m + g_.k_delta
        self._k_pi = k_pi
        floor = self.options.f_c_floor_n
        self.f_c_floor_n = float(0.1 * m * g_m_s2 if floor is None else floor)
        self.floor_hits = 0
        self.f_c = m * g_m_s2
        self._has_filt = False
        self._alpha = 1.0 - math.exp(-dt_s / self.options.w_d_dot_tau_s)
        self._J = np.ascontiguousarray(self.J.reshape(-1), dtype=float)
        kn = hc_kernels
        self._prm = np.zeros(kn.N_PARAMS)
        for i, value in (
            (kn.P_M, m), (kn.P_G, g_m_s2), (kn.P_KPP, g_.k_pp), (kn.P_KPD, g_.k_pd),
            (kn.P_KPI, k_pi), (kn.P_KAP, g_.k_ap), (kn.P_KAD, g_.k_ad), (kn.P_KQ, g_.k_q),
            (kn.P_CEP, self._c_ep), (kn.P_CEV, self._c_ev), (kn.P_CXI, self._c_xi),
            (kn.P_CFD, self._c_fd), (kn.P_USE_DDOT, float(self.use_d_dot)),
            (kn.P_ROTATED, float(self.options.omega_delta == "rotated")),
        ):  # fmt: skip
            self._prm[i] = value
        self._out = np.zeros(hc_kernels.OUT)
        # floats, always: an int gain (the physics preset's) would compile another kernel
        self._k_ap, self._k_ad = float(g_.k_ap), float(g_.k_ad)
        self._filt = np.zeros(3)
        self._qd_arr = np.array([1.0, 0.0, 0.0, 0.0])
        self._xi_arr = np.zeros(3)
        self._B = np.hstack(
            [self.alloc.M_K_pinv, self.alloc.A_pinv[:, :3]]
        )  # u = B [tau_r; d* f_c]
        self._F = np.ascontiguousarray(self.alloc.F, dtype=float)
        self._A_f = np.ascontiguousarray(self.alloc.A_pinv[:, :3])
        self._A_tau = np.ascontiguousarray(self.alloc.A_pinv[:, 3:])
        self.last: dict[str, object] = {}
        # actuator protection (SPEC section 14): the bounded allocation and the anti-windup
        self.bounded = bounded
        self.saturated = False
        self._u_max = bounded.u_max if bounded is not None else np.ones(self.alloc.n)

    # --- protocol ---------------------------------------------------------------------------

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        """``f_c(0) = ||f_r(0)||``, ``q_d(0) = q(0)``, ``xi(0) = 0``."""
        self.xi = np.zeros(3)
        self.q_d = np.array(state.q_WB, dtype=float)
        f_r = self._f_r(state.p_W - ref.p_W, state.v_W - ref.v_W, ref)
        self.f_c = max(float(np.linalg.norm(f_r)), self.f_c_floor_n)
        self._has_filt = False
        self.floor_hits = 0

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        # The law runs in a compiled kernel (flightstack.control.kernels.hc_update), the same
        # operations in the same order as the scalar Python it replaced (array products where
        # the vector form has them); tests/reference/hc_numpy.py holds it in vector form and a
        # test checks both give the same command.
        o, f_c, kn = self._out, float(self.f_c), hc_kernels
        protect = self.bounded is not None
        policy = self.options.w_d_dot
        u, f_c_new, hit, self.saturated, unfloored = kn.hc_update(
            state.p_W, state.v_W, state.q_WB, state.w_B, ref.p_W, ref.v_W, ref.a_W, ref.j_W,
            ref.q_WB, ref.w_B, ref.s_W, self._prm, f_c, self._qd_arr, self._xi_arr, o,
            kn.W_D_DOT_CODES[policy], self._filt, self._has_filt, self.options.w_d_dot_tau_s,
            self._alpha, self._J, float(self.dt_s), self.f_c_floor_n, self.use_integral,
            self._B, self._F, protect, self._A_f, self._A_tau, self._u_max,
        )  # fmt: skip
        self._has_filt = True
        self.last = {
            "f_c": f_c,
            "f_delta": tuple(o[10:13].tolist()),
            "w_d": tuple(o[13:16].tolist()),
        }
        if hit:
            if self.floor_hits == 0:
                log.warning(
                    "%s: f_c floor %.3g N active (f_c would be %.3g N)",
                    self.name,
                    self.f_c_floor_n,
                    unfloored,
                )
            self.floor_hits += 1
        self.f_c = f_c_new
        return u

    # --- pieces -----------------------------------------------------------------------------

    @property
    def q_d(self) -> Vec:
        """Desired attitude (controller state), ``[w, x, y, z]``."""
        return self._qd_arr.copy()

    @q_d.setter
    def q_d(self, value: Vec) -> None:
        self._qd_arr[:] = np.asarray(value, dtype=float)

    @property
    def xi(self) -> Vec:
        """Integral of the position error [m s]."""
        return self._xi_arr.copy()

    @xi.setter
    def xi(self, value: Vec) -> None:
        self._xi_arr[:] = np.asarray(value, dtype=float)

    def _f_r(self, e_p: Vec, e_v: Vec, ref: Reference) -> Vec:
        g_ = self.gains
        return (
            self.m * (self.g * E3 + ref.a_W) - g_.k_pp * e_p - g_.k_pd * e_v - self._k_pi * self.xi
        )


__all__ = ["HC_VARIANTS", "HCOptions", "HierarchicalController"]
