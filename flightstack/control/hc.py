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

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import Allocation
from dynamics.frames import cross, norm3, quat_conj, quat_mul, quat_to_rot
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control.base import ControllerError, check_option
from flightstack.control.gains import HCGains
from flightstack.reference import Reference

Vec = NDArray[np.float64]
log = logging.getLogger(__name__)

HC_VARIANTS = ("hc-original", "hc-revised", "hc")
W_D_DOT_POLICIES = ("filtered", "analytic", "zero")
OMEGA_DELTA_FORMS = ("plain", "rotated")
E3 = np.array([0.0, 0.0, 1.0])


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


def _exp_quat(w: Vec, dt: float) -> Vec:
    """Quaternion of the rotation ``w dt`` (body increment)."""
    angle = norm3(w) * dt
    if angle < 1e-12:
        return np.array([1.0, 0.5 * w[0] * dt, 0.5 * w[1] * dt, 0.5 * w[2] * dt])
    axis = w * (dt / angle)
    s = math.sin(0.5 * angle)
    return np.array([math.cos(0.5 * angle), s * axis[0], s * axis[1], s * axis[2]])


def _shortest_error(q_a: Vec, q_b: Vec) -> Vec:
    """``q_a^-1 * q_b`` with a non-negative scalar part (erratum 5)."""
    e = quat_mul(quat_conj(q_a), q_b)
    return -e if e[0] < 0.0 else e


class HierarchicalController:
    """The hierarchical controller; states f_c, q_d and the integral xi of e_p."""

    def __init__(
        self,
        vehicle: VehicleModel,
        gains: HCGains,
        dt_s: float,
        options: HCOptions | None = None,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
    ) -> None:
        self.options = options or HCOptions()
        self.name = self.options.variant
        self.gains = gains
        self.dt_s = dt_s
        self.m = vehicle.mass_kg
        self.J = np.array(vehicle.inertia_kg_m2)
        self.g = g_m_s2
        self.alloc = Allocation(vehicle)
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
        self.f_c_floor_n = 0.1 * m * g_m_s2 if floor is None else floor
        self.floor_hits = 0
        self.f_c = m * g_m_s2
        self.q_d = np.array([1.0, 0.0, 0.0, 0.0])
        self.xi = np.zeros(3)
        self._w_d_filt = np.zeros(3)
        self._w_d_prev: Vec | None = None
        self.last: dict[str, Vec | float] = {}

    # --- protocol ---------------------------------------------------------------------------

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        """``f_c(0) = ||f_r(0)||``, ``q_d(0) = q(0)``, ``xi(0) = 0``."""
        self.xi = np.zeros(3)
        self.q_d = np.array(state.q_WB, dtype=float)
        f_r = self._f_r(state.p_W - ref.p_W, state.v_W - ref.v_W, ref)
        self.f_c = max(float(np.linalg.norm(f_r)), self.f_c_floor_n)
        self._w_d_prev = None
        self.floor_hits = 0

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        g_ = self.gains
        m = self.m
        e_p = state.p_W - ref.p_W
        e_v = state.v_W - ref.v_W
        R_r = quat_to_rot(ref.q_WB)
        d = R_r.T @ (m * (self.g * E3 + ref.a_W))
        nd = norm3(d)
        d_s = d / nd
        if self.use_d_dot:
            d_dot = -cross(ref.w_B, d) + R_r.T @ (m * ref.j_W)
            d_s_dot = (d_dot - d_s * float(d_s @ d_dot)) / nd
        else:
            d_s_dot = np.zeros(3)
        f_r = self._f_r(e_p, e_v, ref)
        R_d = quat_to_rot(self.q_d)
        Rd_ds = R_d @ d_s
        f_c = self.f_c
        f_delta = Rd_ds * f_c - f_r
        nu = (
            self._c_ep * e_p
            + self._c_ev * e_v
            + self._c_xi * self.xi
            - self._c_fd * f_delta
            + m * ref.j_W
            - (R_d @ d_s_dot) * f_c
        )
        f_c_dot = float(Rd_ds @ nu)
        q_dr = _shortest_error(ref.q_WB, self.q_d)  # q'_Delta = q_r^-1 q_d
        RdT_nu = R_d.T @ nu
        w_d = cross(d_s, RdT_nu) / f_c - g_.k_q * d_s * float(d_s @ q_dr[1:])
        q_e = _shortest_error(self.q_d, state.q_WB)  # q_Delta = q_d^-1 q
        if self.options.omega_delta == "rotated":
            w_delta = state.w_B - quat_to_rot(q_e).T @ w_d
        else:
            w_delta = state.w_B - w_d
        w_d_dot = self._w_d_dot(w_d, state, ref, d_s, d_s_dot, nu, f_c_dot, f_delta, e_v, R_d, q_dr)
        w = state.w_B
        tau_r = -g_.k_ap * q_e[1:] - g_.k_ad * w_delta + cross(w, self.J @ w) + self.J @ w_d_dot
        u = self.alloc.M_K_pinv @ tau_r + self.alloc.u_bar(d_s) * f_c
        self.last = {"f_c": f_c, "f_delta": f_delta, "w_d": w_d, "q_d": self.q_d, "tau_r": tau_r}
        self._advance(f_c_dot, w_d, e_p)
        return u

    # --- pieces -----------------------------------------------------------------------------

    def _f_r(self, e_p: Vec, e_v: Vec, ref: Reference) -> Vec:
        g_ = self.gains
        return (
            self.m * (self.g * E3 + ref.a_W) - g_.k_pp * e_p - g_.k_pd * e_v - self._k_pi * self.xi
        )

    def _advance(self, f_c_dot: float, w_d: Vec, e_p: Vec) -> None:
        dt = self.dt_s
        f_c = self.f_c + dt * f_c_dot
        if f_c < self.f_c_floor_n:
            if self.floor_hits == 0:
                log.warning(
                    "%s: f_c floor %.3g N active (f_c would be %.3g N)",
                    self.name,
                    self.f_c_floor_n,
                    f_c,
                )
            self.floor_hits += 1
            f_c = self.f_c_floor_n
        self.f_c = f_c
        q = quat_mul(self.q_d, _exp_quat(w_d, dt))
        self.q_d = q / norm3(q)
        if self.use_integral:
            self.xi = self.xi + dt * e_p

    def _w_d_dot(
        self,
        w_d: Vec,
        state: State,
        ref: Reference,
        d_s: Vec,
        d_s_dot: Vec,
        nu: Vec,
        f_c_dot: float,
        f_delta: Vec,
        e_v: Vec,
        R_d: Vec,
        q_dr: Vec,
    ) -> Vec:
        policy = self.options.w_d_dot
        if policy == "zero":
            return np.zeros(3)
        if policy == "filtered":
            if self._w_d_prev is None:
                self._w_d_filt = w_d.copy()
            self._w_d_prev = w_d
            rate = (w_d - self._w_d_filt) / self.options.w_d_dot_tau_s
            alpha = 1.0 - math.exp(-self.dt_s / self.options.w_d_dot_tau_s)
            self._w_d_filt = self._w_d_filt + alpha * (w_d - self._w_d_filt)
            return rate
        return self._analytic_w_d_dot(
            w_d, state, ref, d_s, d_s_dot, nu, f_c_dot, f_delta, e_v, R_d, q_dr
        )

    def _analytic_w_d_dot(
        self,
        w_d: Vec,
        state: State,
        ref: Reference,
        d_s: Vec,
        d_s_dot: Vec,
        nu: Vec,
        f_c_dot: float,
        f_delta: Vec,
        e_v: Vec,
        R_d: Vec,
        q_dr: Vec,
    ) -> Vec:
        """d(w_d)/dt along the nominal model: the plant force is R(q) d* f_c (F u = d* f_c).

        Neglected: the second derivative of d* and w_r_dot inside q'_Delta.
        """
        g_, m, f_c = self.gains, self.m, self.f_c
        R = quat_to_rot(state.q_WB)
        e_p = state.p_W - ref.p_W
        e_v_dot = R @ d_s * (f_c / m) - self.g * E3 - ref.a_W
        f_r_dot = m * ref.j_W - g_.k_pp * e_v - g_.k_pd * e_v_dot - self._k_pi * e_p
        f_delta_dot = R_d @ (cross(w_d, d_s) * f_c + d_s_dot * f_c + d_s * f_c_dot) - f_r_dot
        nu_dot = (
            self._c_ep * e_v
            + self._c_ev * e_v_dot
            + self._c_xi * e_p
            - self._c_fd * f_delta_dot
            + m * ref.s_W
            - R_d @ (cross(w_d, d_s_dot) * f_c + d_s_dot * f_c_dot)
        )
        RdT_nu = R_d.T @ nu
        RdT_nu_dot = -cross(w_d, RdT_nu) + R_d.T @ nu_dot
        w0_dot = (
            -f_c_dot / f_c**2 * cross(d_s, RdT_nu)
            + (cross(d_s_dot, RdT_nu) + cross(d_s, RdT_nu_dot)) / f_c
        )
        eta, eps = q_dr[0], q_dr[1:]
        w_rel = w_d - quat_to_rot(q_dr).T @ ref.w_B
        eps_dot = 0.5 * (eta * w_rel + cross(eps, w_rel))
        w1_dot = -g_.k_q * (
            d_s_dot * float(d_s @ eps) + d_s * float(d_s_dot @ eps) + d_s * float(d_s @ eps_dot)
        )
        return w0_dot + w1_dot


__all__ = ["HC_VARIANTS", "HCOptions", "HierarchicalController"]
