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
from dynamics.frames import cross, quat_to_rot
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control.base import ControllerError, check_option
from flightstack.control.gains import HCGains
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings
log = logging.getLogger(__name__)

HC_VARIANTS = ("hc-original", "hc-revised", "hc")
W_D_DOT_POLICIES = ("filtered", "analytic", "zero")
OMEGA_DELTA_FORMS = ("plain", "rotated")
E3 = np.array([0.0, 0.0, 1.0])
# anti-windup by back-calculation (actuator protection): the time constant that pulls f_c to
# the force achieved [s] and the rate that pulls q_d to the attitude flown [1/s]; chosen on
# the actuator campaign (docs/actuators.md): faster than the position loop, slower than the
# attitude loop
AW_FORCE_TAU_S = 0.05
AW_ATTITUDE_RATE = 20.0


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


def _rot(q: tuple[float, ...] | list[float]) -> tuple[float, ...]:
    """Row-major rotation matrix (9 floats) of a unit ``[w, x, y, z]`` quaternion."""
    w, x, y, z = q
    xx, yy, zz, xy, xz, yz, wx, wy, wz = (
        x * x,
        y * y,
        z * z,
        x * y,
        x * z,
        y * z,
        w * x,
        w * y,
        w * z,
    )
    return (
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    )  # fmt: skip


def _mv(R: tuple[float, ...], x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        R[0] * x + R[1] * y + R[2] * z,
        R[3] * x + R[4] * y + R[5] * z,
        R[6] * x + R[7] * y + R[8] * z,
    )


def _mtv(R: tuple[float, ...], x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        R[0] * x + R[3] * y + R[6] * z,
        R[1] * x + R[4] * y + R[7] * z,
        R[2] * x + R[5] * y + R[8] * z,
    )


def _qmul(
    p: tuple[float, ...] | list[float], q: tuple[float, ...] | list[float]
) -> tuple[float, ...]:
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def _shortest(q: tuple[float, ...]) -> tuple[float, ...]:
    """The same rotation with a non-negative scalar part (erratum 5)."""
    return (-q[0], -q[1], -q[2], -q[3]) if q[0] < 0.0 else q


def _exp_quat(w: tuple[float, float, float], dt: float) -> tuple[float, float, float, float]:
    """Quaternion of the body rotation ``w dt``."""
    wx, wy, wz = w
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    if angle < 1e-12:
        return (1.0, 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt)
    s = math.sin(0.5 * angle) * dt / angle
    return (math.cos(0.5 * angle), s * wx, s * wy, s * wz)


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
        self.f_c_floor_n = 0.1 * m * g_m_s2 if floor is None else floor
        self.floor_hits = 0
        self.f_c = m * g_m_s2
        self._qd: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
        self._xi: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._w_d_filt: tuple[float, ...] | None = None
        self._alpha = 1.0 - math.exp(-dt_s / self.options.w_d_dot_tau_s)
        self._J = tuple(float(x) for x in self.J.reshape(-1))
        self._B = np.hstack(
            [self.alloc.M_K_pinv, self.alloc.A_pinv[:, :3]]
        )  # u = B [tau_r; d* f_c]
        self.last: dict[str, object] = {}
        # actuator protection (SPEC section 14): the bounded allocation and the anti-windup
        self.bounded = bounded
        self.saturated = False

    # --- protocol ---------------------------------------------------------------------------

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        """``f_c(0) = ||f_r(0)||``, ``q_d(0) = q(0)``, ``xi(0) = 0``."""
        self.xi = np.zeros(3)
        self.q_d = np.array(state.q_WB, dtype=float)
        f_r = self._f_r(state.p_W - ref.p_W, state.v_W - ref.v_W, ref)
        self.f_c = max(float(np.linalg.norm(f_r)), self.f_c_floor_n)
        self._w_d_filt = None
        self.floor_hits = 0

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        # Scalar arithmetic on Python floats: on 3-vectors it is several times faster than
        # NumPy calls (~1 us each).  tests/reference/hc_numpy.py holds the same law in vector
        # form and a test checks that both give the same command.
        g_, m, g = self.gains, self.m, self.g
        px, py, pz = state.p_W.tolist()
        vx, vy, vz = state.v_W.tolist()
        wx, wy, wz = state.w_B.tolist()
        q = state.q_WB.tolist()
        rpx, rpy, rpz = ref.p_W.tolist()
        rvx, rvy, rvz = ref.v_W.tolist()
        ax, ay, az = ref.a_W.tolist()
        jx, jy, jz = ref.j_W.tolist()
        qr = ref.q_WB.tolist()
        epx, epy, epz = px - rpx, py - rpy, pz - rpz
        evx, evy, evz = vx - rvx, vy - rvy, vz - rvz
        Rr = _rot(qr)
        fax, fay, faz = m * ax, m * ay, m * (g + az)
        dx, dy, dz = _mtv(Rr, fax, fay, faz)  # d = R(q_r)^T m (g e3 + a_r)
        nd = math.sqrt(dx * dx + dy * dy + dz * dz)
        sx, sy, sz = dx / nd, dy / nd, dz / nd
        if self.use_d_dot:
            wrx, wry, wrz = ref.w_B.tolist()
            mjx, mjy, mjz = _mtv(Rr, m * jx, m * jy, m * jz)
            ddx = -(wry * dz - wrz * dy) + mjx
            ddy = -(wrz * dx - wrx * dz) + mjy
            ddz = -(wrx * dy - wry * dx) + mjz
            c = sx * ddx + sy * ddy + sz * ddz
            tx, ty, tz = (ddx - sx * c) / nd, (ddy - sy * c) / nd, (ddz - sz * c) / nd
        else:
            tx = ty = tz = 0.0
        xix, xiy, xiz = self._xi
        kpp, kpd, kpi = g_.k_pp, g_.k_pd, self._k_pi
        frx = fax - kpp * epx - kpd * evx - kpi * xix
        fry = fay - kpp * epy - kpd * evy - kpi * xiy
        frz = faz - kpp * epz - kpd * evz - kpi * xiz
        qd = self._qd
        Rd = _rot(qd)
        bx, by, bz = _mv(Rd, sx, sy, sz)  # R(q_d) d*
        f_c = self.f_c
        fdx, fdy, fdz = bx * f_c - frx, by * f_c - fry, bz * f_c - frz
        hx, hy, hz = _mv(Rd, tx, ty, tz)  # R(q_d) d*_dot
        c_ep, c_ev, c_xi, c_fd = self._c_ep, self._c_ev, self._c_xi, self._c_fd
        nux = c_ep * epx + c_ev * evx + c_xi * xix - c_fd * fdx + m * jx - hx * f_c
        nuy = c_ep * epy + c_ev * evy + c_xi * xiy - c_fd * fdy + m * jy - hy * f_c
        nuz = c_ep * epz + c_ev * evz + c_xi * xiz - c_fd * fdz + m * jz - hz * f_c
        f_c_dot = bx * nux + by * nuy + bz * nuz
        e1 = _shortest(_qmul((qr[0], -qr[1], -qr[2], -qr[3]), qd))  # q'_Delta = q_r^-1 q_d
        nbx, nby, nbz = _mtv(Rd, nux, nuy, nuz)  # R(q_d)^T nu
        k = g_.k_q * (sx * e1[1] + sy * e1[2] + sz * e1[3])
        wdx = (sy * nbz - sz * nby) / f_c - k * sx
        wdy = (sz * nbx - sx * nbz) / f_c - k * sy
        wdz = (sx * nby - sy * nbx) / f_c - k * sz
        e2 = _shortest(_qmul((qd[0], -qd[1], -qd[2], -qd[3]), q))  # q_Delta = q_d^-1 q
        if self.options.omega_delta == "rotated":
            rx, ry, rz = _mtv(_rot(e2), wdx, wdy, wdz)
        else:
            rx, ry, rz = wdx, wdy, wdz
        wex, wey, wez = wx - rx, wy - ry, wz - rz
        w_d = (wdx, wdy, wdz)
        if self.options.w_d_dot == "analytic":
            ddot = self._analytic_w_d_dot(
                np.array(w_d),
                state,
                ref,
                np.array([sx, sy, sz]),
                np.array([tx, ty, tz]),
                np.array([nux, nuy, nuz]),
                f_c_dot,
                np.array([fdx, fdy, fdz]),
                np.array([evx, evy, evz]),
                np.array(Rd).reshape(3, 3),
                np.array(e1),
            ).tolist()
        else:
            ddot = self._w_d_dot(w_d)
        J = self._J
        jwx, jwy, jwz = _mv(J, wx, wy, wz)
        jdx, jdy, jdz = _mv(J, ddot[0], ddot[1], ddot[2])
        kap, kad = g_.k_ap, g_.k_ad
        taux = -kap * e2[1] - kad * wex + (wy * jwz - wz * jwy) + jdx
        tauy = -kap * e2[2] - kad * wey + (wz * jwx - wx * jwz) + jdy
        tauz = -kap * e2[3] - kad * wez + (wx * jwy - wy * jwx) + jdz
        u = self._B @ np.array([taux, tauy, tauz, sx * f_c, sy * f_c, sz * f_c])
        self.last = {"f_c": f_c, "f_delta": (fdx, fdy, fdz), "w_d": w_d}
        if self.bounded is not None:
            u_b = self.bounded.bound(
                u, np.array([sx * f_c, sy * f_c, sz * f_c]), np.array([taux, tauy, tauz])
            )
            self.saturated = u_b is not u
            if self.saturated:
                f_c_dot, w_d = self._windup_guard(u_b, f_c_dot, w_d, (sx, sy, sz), tuple(q))
                self._advance(f_c_dot, w_d, 0.0, 0.0, 0.0)
                return u_b
        self._advance(f_c_dot, w_d, epx, epy, epz)
        return u

    def _windup_guard(
        self,
        u_b: Vec,
        f_c_dot: float,
        w_d: tuple[float, float, float],
        d_s: tuple[float, float, float],
        q: tuple[float, ...],
    ) -> tuple[float, tuple[float, float, float]]:
        """Back-calculation while the rotors saturate: ``f_c`` is pulled toward the force the
        bounded command produces along ``d*`` and ``q_d`` toward the attitude flown, so
        neither runs away from what the vehicle can do (the integral xi is held)."""
        f = self.alloc.F @ u_b
        f_along = float(f[0] * d_s[0] + f[1] * d_s[1] + f[2] * d_s[2])
        f_c_dot = f_c_dot + (f_along - self.f_c) / AW_FORCE_TAU_S
        qd = self._qd
        e = _shortest(_qmul((qd[0], -qd[1], -qd[2], -qd[3]), q))  # q_d^-1 q
        k = AW_ATTITUDE_RATE
        return f_c_dot, (w_d[0] + k * e[1], w_d[1] + k * e[2], w_d[2] + k * e[3])

    # --- pieces -----------------------------------------------------------------------------

    @property
    def q_d(self) -> Vec:
        """Desired attitude (controller state), ``[w, x, y, z]``."""
        return np.array(self._qd)

    @q_d.setter
    def q_d(self, value: Vec) -> None:
        self._qd = tuple(float(x) for x in value)

    @property
    def xi(self) -> Vec:
        """Integral of the position error [m s]."""
        return np.array(self._xi)

    @xi.setter
    def xi(self, value: Vec) -> None:
        self._xi = tuple(float(x) for x in value)

    def _f_r(self, e_p: Vec, e_v: Vec, ref: Reference) -> Vec:
        g_ = self.gains
        return (
            self.m * (self.g * E3 + ref.a_W) - g_.k_pp * e_p - g_.k_pd * e_v - self._k_pi * self.xi
        )

    def _advance(
        self, f_c_dot: float, w_d: tuple[float, float, float], ex: float, ey: float, ez: float
    ) -> None:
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
        q = _qmul(self._qd, _exp_quat(w_d, dt))
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self._qd = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        if self.use_integral:
            x, y, z = self._xi
            self._xi = (x + dt * ex, y + dt * ey, z + dt * ez)

    def _w_d_dot(self, w_d: tuple[float, float, float]) -> tuple[float, float, float]:
        if self.options.w_d_dot == "zero":
            return (0.0, 0.0, 0.0)
        # filtered: first-order dirty derivative (w_d - lowpass(w_d)) / tau
        tau = self.options.w_d_dot_tau_s
        f = self._w_d_filt if self._w_d_filt is not None else w_d
        rate = ((w_d[0] - f[0]) / tau, (w_d[1] - f[1]) / tau, (w_d[2] - f[2]) / tau)
        a = self._alpha
        self._w_d_filt = (
            f[0] + a * (w_d[0] - f[0]),
            f[1] + a * (w_d[1] - f[1]),
            f[2] + a * (w_d[2] - f[2]),
        )
        return rate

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
