"""The hierarchical controller's update written with NumPy vectors, straight from SPEC section 4.

This is the product's original vector form, kept as an independent reference: the product's
float implementation must give the same rotor commands (tests/unit/test_hc_reference.py).
"""

from __future__ import annotations

import numpy as np

from dynamics.frames import cross, norm3, quat_conj, quat_mul, quat_to_rot
from dynamics.state import State
from flightstack.control.hc import E3, HierarchicalController
from flightstack.reference import Reference

Vec = np.ndarray


def _shortest_error(q_a: Vec, q_b: Vec) -> Vec:
    e = quat_mul(quat_conj(q_a), q_b)
    return -e if e[0] < 0.0 else e


class ReferenceHC(HierarchicalController):
    """Same states and options as the product; ``update`` in NumPy vector form."""

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        super().reset(t_s, state, ref)
        self._w_d_prev: Vec | None = None  # first filtered-derivative sample seeds the filter

    def _f_r_np(self, e_p: Vec, e_v: Vec, ref: Reference) -> Vec:
        g_ = self.gains
        return (
            self.m * (self.g * E3 + ref.a_W) - g_.k_pp * e_p - g_.k_pd * e_v - self._k_pi * self.xi
        )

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
        f_r = self._f_r_np(e_p, e_v, ref)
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
        w_d_dot = self._w_d_dot_np(
            w_d, state, ref, d_s, d_s_dot, nu, f_c_dot, f_delta, e_v, R_d, q_dr
        )
        w = state.w_B
        tau_r = -g_.k_ap * q_e[1:] - g_.k_ad * w_delta + cross(w, self.J @ w) + self.J @ w_d_dot
        u = self.alloc.M_K_pinv @ tau_r + self.alloc.u_bar(d_s) * f_c
        self.last = {"f_c": f_c, "f_delta": f_delta, "w_d": w_d, "q_d": self.q_d, "tau_r": tau_r}
        self._advance_np(f_c_dot, w_d, e_p)
        return u

    def _w_d_dot_np(self, w_d, state, ref, d_s, d_s_dot, nu, f_c_dot, f_delta, e_v, R_d, q_dr):
        policy = self.options.w_d_dot
        if policy == "zero":
            return np.zeros(3)
        if policy == "filtered":
            if self._w_d_prev is None:
                self._w_d_filt = w_d.copy()
            self._w_d_prev = w_d
            rate = (w_d - self._w_d_filt) / self.options.w_d_dot_tau_s
            alpha = 1.0 - np.exp(-self.dt_s / self.options.w_d_dot_tau_s)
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
        """d(w_d)/dt along the nominal model (the ``analytic`` policy, vector form): the plant
        force is R(q) d* f_c (F u = d* f_c).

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

    def _advance_np(self, f_c_dot, w_d, e_p):
        dt = self.dt_s
        f_c = self.f_c + dt * f_c_dot
        if f_c < self.f_c_floor_n:
            self.floor_hits += 1
            f_c = self.f_c_floor_n
        self.f_c = f_c
        angle = norm3(w_d) * dt
        axis = w_d * (dt / angle) if angle > 1e-12 else np.zeros(3)
        dq = (
            np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]
            if angle > 1e-12
            else np.r_[1.0, 0.5 * w_d * dt]
        )
        q = quat_mul(self.q_d, dq)
        self.q_d = q / norm3(q)
        if self.use_integral:
            self.xi = self.xi + dt * e_p
