"""Compiled kernels of the controllers' laws (Numba): the one implementation each controller
class calls.

:func:`hc_law` is the hierarchical controller's update up to its rotor wrench, in the same
floating-point operations, in the same order, as the scalar Python it replaced (a test holds
rotor commands recorded before to the last bit); :func:`hc_torque` finishes it once
``w_d_dot`` is known, :func:`hc_advance` integrates its states.  The class
(:class:`flightstack.control.hc.HierarchicalController`) keeps the protocol, the options,
the ``analytic`` w_d_dot (vector NumPy), the actuator protection and the logging.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from dynamics.kernels import bounded_command
from dynamics.kernels import qmul as _qmul

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

# indices into the HC's parameter vector (hc_params)
P_M, P_G, P_KPP, P_KPD, P_KPI, P_KAP, P_KAD, P_KQ = range(8)
P_CEP, P_CEV, P_CXI, P_CFD, P_USE_DDOT, P_ROTATED = range(8, 14)
N_PARAMS = 14
OUT = 42  # the size of hc_law's result vector
W_D_DOT_CODES = {"filtered": 0, "zero": 1, "analytic": 2}
# anti-windup by back-calculation (actuator protection): the time constant that pulls f_c to
# the force achieved [s] and the rate that pulls q_d to the attitude flown [1/s]; chosen on
# the actuator campaign (docs/actuators.md): faster than the position loop, slower than the
# attitude loop
AW_FORCE_TAU_S = 0.05
AW_ATTITUDE_RATE = 20.0


@njit(cache=True)
def _rot(w: float, x: float, y: float, z: float) -> Vec:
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
    R = np.empty(9)
    R[0], R[1], R[2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    R[3], R[4], R[5] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    R[6], R[7], R[8] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    return R


@njit(cache=True)
def _mv(R: Vec, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        R[0] * x + R[1] * y + R[2] * z,
        R[3] * x + R[4] * y + R[5] * z,
        R[6] * x + R[7] * y + R[8] * z,
    )


@njit(cache=True)
def _mtv(R: Vec, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        R[0] * x + R[3] * y + R[6] * z,
        R[1] * x + R[4] * y + R[7] * z,
        R[2] * x + R[5] * y + R[8] * z,
    )


@njit(cache=True)
def _shortest(
    q: tuple[float, float, float, float],
) -> tuple[float, float, float, float]:
    if q[0] < 0.0:
        return (-q[0], -q[1], -q[2], -q[3])
    return q


@njit(cache=True)
def quat_error(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    """``a^-1 b`` with a non-negative scalar part (the shortest rotation, erratum 5)."""
    return _shortest(_qmul(aw, -ax, -ay, -az, bw, bx, by, bz))


@njit(cache=True)
def hc_law(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_j: Vec,
    r_q: Vec,
    r_w: Vec,
    prm: Vec,
    f_c: float,
    qd: Vec,
    xi: Vec,
    out: Vec,
) -> None:
    """Everything of the HC's update before ``w_d_dot``; results into ``out`` (OUT floats):
    d* (0:3), d*_dot (3:6), nu (6:9), f_c_dot (9), f_delta (10:13), w_d (13:16),
    q_Delta = q_d^-1 q (16:20), w_e (20:23), e_p (23:26), e_v (26:29),
    q'_Delta = q_r^-1 q_d (29:33), R(q_d) row-major (33:42)."""
    m, g = prm[P_M], prm[P_G]
    px, py, pz = p[0], p[1], p[2]
    vx, vy, vz = v[0], v[1], v[2]
    wx, wy, wz = w[0], w[1], w[2]
    epx, epy, epz = px - r_p[0], py - r_p[1], pz - r_p[2]
    evx, evy, evz = vx - r_v[0], vy - r_v[1], vz - r_v[2]
    ax, ay, az = r_a[0], r_a[1], r_a[2]
    jx, jy, jz = r_j[0], r_j[1], r_j[2]
    Rr = _rot(r_q[0], r_q[1], r_q[2], r_q[3])
    fax, fay, faz = m * ax, m * ay, m * (g + az)
    dx, dy, dz = _mtv(Rr, fax, fay, faz)  # d = R(q_r)^T m (g e3 + a_r)
    nd = math.sqrt(dx * dx + dy * dy + dz * dz)
    sx, sy, sz = dx / nd, dy / nd, dz / nd
    if prm[P_USE_DDOT] != 0.0:
        wrx, wry, wrz = r_w[0], r_w[1], r_w[2]
        mjx, mjy, mjz = _mtv(Rr, m * jx, m * jy, m * jz)
        ddx = -(wry * dz - wrz * dy) + mjx
        ddy = -(wrz * dx - wrx * dz) + mjy
        ddz = -(wrx * dy - wry * dx) + mjz
        c = sx * ddx + sy * ddy + sz * ddz
        tx, ty, tz = (ddx - sx * c) / nd, (ddy - sy * c) / nd, (ddz - sz * c) / nd
    else:
        tx = ty = tz = 0.0
    xix, xiy, xiz = xi[0], xi[1], xi[2]
    kpp, kpd, kpi = prm[P_KPP], prm[P_KPD], prm[P_KPI]
    frx = fax - kpp * epx - kpd * evx - kpi * xix
    fry = fay - kpp * epy - kpd * evy - kpi * xiy
    frz = faz - kpp * epz - kpd * evz - kpi * xiz
    Rd = _rot(qd[0], qd[1], qd[2], qd[3])
    bx, by, bz = _mv(Rd, sx, sy, sz)  # R(q_d) d*
    fdx, fdy, fdz = bx * f_c - frx, by * f_c - fry, bz * f_c - frz
    hx, hy, hz = _mv(Rd, tx, ty, tz)  # R(q_d) d*_dot
    c_ep, c_ev, c_xi, c_fd = prm[P_CEP], prm[P_CEV], prm[P_CXI], prm[P_CFD]
    nux = c_ep * epx + c_ev * evx + c_xi * xix - c_fd * fdx + m * jx - hx * f_c
    nuy = c_ep * epy + c_ev * evy + c_xi * xiy - c_fd * fdy + m * jy - hy * f_c
    nuz = c_ep * epz + c_ev * evz + c_xi * xiz - c_fd * fdz + m * jz - hz * f_c
    f_c_dot = bx * nux + by * nuy + bz * nuz
    e1 = _shortest(_qmul(r_q[0], -r_q[1], -r_q[2], -r_q[3], qd[0], qd[1], qd[2], qd[3]))
    nbx, nby, nbz = _mtv(Rd, nux, nuy, nuz)  # R(q_d)^T nu
    k = prm[P_KQ] * (sx * e1[1] + sy * e1[2] + sz * e1[3])
    wdx = (sy * nbz - sz * nby) / f_c - k * sx
    wdy = (sz * nbx - sx * nbz) / f_c - k * sy
    wdz = (sx * nby - sy * nbx) / f_c - k * sz
    e2 = _shortest(_qmul(qd[0], -qd[1], -qd[2], -qd[3], q[0], q[1], q[2], q[3]))
    if prm[P_ROTATED] != 0.0:
        rx, ry, rz = _mtv(_rot(e2[0], e2[1], e2[2], e2[3]), wdx, wdy, wdz)
    else:
        rx, ry, rz = wdx, wdy, wdz
    out[0], out[1], out[2] = sx, sy, sz
    out[3], out[4], out[5] = tx, ty, tz
    out[6], out[7], out[8] = nux, nuy, nuz
    out[9] = f_c_dot
    out[10], out[11], out[12] = fdx, fdy, fdz
    out[13], out[14], out[15] = wdx, wdy, wdz
    out[16], out[17], out[18], out[19] = e2[0], e2[1], e2[2], e2[3]
    out[20], out[21], out[22] = wx - rx, wy - ry, wz - rz
    out[23], out[24], out[25] = epx, epy, epz
    out[26], out[27], out[28] = evx, evy, evz
    out[29], out[30], out[31], out[32] = e1[0], e1[1], e1[2], e1[3]
    out[33:42] = Rd


@njit(cache=True)
def hc_w_d_dot_filtered(
    w_d: Vec, filt: Vec, has_filt: bool, tau: float, alpha: float
) -> tuple[float, float, float]:
    """First-order dirty derivative ``(w_d - lowpass(w_d)) / tau``; advances ``filt``."""
    if not has_filt:
        filt[0], filt[1], filt[2] = w_d[0], w_d[1], w_d[2]
    f0, f1, f2 = filt[0], filt[1], filt[2]
    rate = ((w_d[0] - f0) / tau, (w_d[1] - f1) / tau, (w_d[2] - f2) / tau)
    filt[0] = f0 + alpha * (w_d[0] - f0)
    filt[1] = f1 + alpha * (w_d[1] - f1)
    filt[2] = f2 + alpha * (w_d[2] - f2)
    return rate


@njit(cache=True)
def _cross(a: Vec, b: Vec) -> Vec:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@njit(cache=True)
def hc_w_d_dot_analytic(
    o: Vec, q: Vec, r_a: Vec, r_j: Vec, r_s: Vec, r_w: Vec, prm: Vec, f_c: float
) -> Vec:
    """d(w_d)/dt along the nominal model (the ``analytic`` policy; ``o``: :func:`hc_law`'s
    result): the plant force is R(q) d* f_c (F u = d* f_c).  Neglected: the second derivative
    of d* and w_r_dot inside q'_Delta.  Array products where the vector form has them, so both
    round alike."""
    m, g = prm[P_M], prm[P_G]
    R = _rot(q[0], q[1], q[2], q[3]).reshape(3, 3)
    d_s, d_s_dot, nu = o[0:3].copy(), o[3:6].copy(), o[6:9].copy()
    f_c_dot = o[9]
    w_d = o[13:16].copy()
    e_p, e_v = o[23:26].copy(), o[26:29].copy()
    q_dr = o[29:33].copy()
    R_d = o[33:42].copy().reshape(3, 3)
    g_e3 = np.array([0.0, 0.0, g])
    e_v_dot = R @ d_s * (f_c / m) - g_e3 - r_a
    f_r_dot = m * r_j - prm[P_KPP] * e_v - prm[P_KPD] * e_v_dot - prm[P_KPI] * e_p
    f_delta_dot = R_d @ (_cross(w_d, d_s) * f_c + d_s_dot * f_c + d_s * f_c_dot) - f_r_dot
    nu_dot = (
        prm[P_CEP] * e_v
        + prm[P_CEV] * e_v_dot
        + prm[P_CXI] * e_p
        - prm[P_CFD] * f_delta_dot
        + m * r_s
        - R_d @ (_cross(w_d, d_s_dot) * f_c + d_s_dot * f_c_dot)
    )
    # R.T @ x on the transposed view, as NumPy does (a copied transpose sums in another order)
    RdT_nu = R_d.T @ nu
    RdT_nu_dot = -_cross(w_d, RdT_nu) + R_d.T @ nu_dot
    w0_dot = (
        -f_c_dot / f_c**2 * _cross(d_s, RdT_nu)
        + (_cross(d_s_dot, RdT_nu) + _cross(d_s, RdT_nu_dot)) / f_c
    )
    eta, eps = q_dr[0], q_dr[1:].copy()
    R_dr = _rot(q_dr[0], q_dr[1], q_dr[2], q_dr[3]).reshape(3, 3)
    w_rel = w_d - R_dr.T @ r_w
    eps_dot = 0.5 * (eta * w_rel + _cross(eps, w_rel))
    w1_dot = -prm[P_KQ] * (
        d_s_dot * np.dot(d_s, eps) + d_s * np.dot(d_s_dot, eps) + d_s * np.dot(d_s, eps_dot)
    )
    return w0_dot + w1_dot


@njit(cache=True)
def hc_torque(
    w: Vec, J: Vec, k_ap: float, k_ad: float, e2: Vec, w_e: Vec, ddot: Vec
) -> tuple[float, float, float]:
    """``tau_r = -k_ap vec(q_Delta) - k_ad w_e + w x J w + J w_d_dot``."""
    wx, wy, wz = w[0], w[1], w[2]
    jwx, jwy, jwz = _mv(J, wx, wy, wz)
    jdx, jdy, jdz = _mv(J, ddot[0], ddot[1], ddot[2])
    taux = -k_ap * e2[1] - k_ad * w_e[0] + (wy * jwz - wz * jwy) + jdx
    tauy = -k_ap * e2[2] - k_ad * w_e[1] + (wz * jwx - wx * jwz) + jdy
    tauz = -k_ap * e2[3] - k_ad * w_e[2] + (wx * jwy - wy * jwx) + jdz
    return taux, tauy, tauz


@njit(cache=True)
def hc_advance(
    f_c: float,
    f_c_dot: float,
    qd: Vec,
    w_d: Vec,
    xi: Vec,
    e_p: Vec,
    dt: float,
    floor: float,
    integrate: bool,
) -> tuple[float, bool]:
    """One step of the HC's states: f_c (floored), q_d along w_d, xi along e_p (in place for
    q_d and xi); returns (f_c, whether the floor acted)."""
    f_c = f_c + dt * f_c_dot
    hit = False
    if f_c < floor:
        f_c = floor
        hit = True
    wx, wy, wz = w_d[0], w_d[1], w_d[2]
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    if angle < 1e-12:
        ew, ex, ey, ez = 1.0, 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt
    else:
        s = math.sin(0.5 * angle) * dt / angle
        ew, ex, ey, ez = math.cos(0.5 * angle), s * wx, s * wy, s * wz
    a, b, c, d = _qmul(qd[0], qd[1], qd[2], qd[3], ew, ex, ey, ez)
    n = math.sqrt(a * a + b * b + c * c + d * d)
    qd[0], qd[1], qd[2], qd[3] = a / n, b / n, c / n, d / n
    if integrate:
        xi[0] = xi[0] + dt * e_p[0]
        xi[1] = xi[1] + dt * e_p[1]
        xi[2] = xi[2] + dt * e_p[2]
    return f_c, hit


@njit(cache=True)
def hc_finish(
    o: Vec,
    ddot: Vec,
    q: Vec,
    w: Vec,
    J: Vec,
    k_ap: float,
    k_ad: float,
    f_c: float,
    qd: Vec,
    xi: Vec,
    dt: float,
    floor: float,
    integrate: bool,
    B: Vec,
    F: Vec,
    protect: bool,
    A_f: Vec,
    A_tau: Vec,
    u_max: Vec,
) -> tuple[Vec, float, bool, bool, float]:
    """The HC's update after ``w_d_dot`` (``o``: :func:`hc_law`'s result): the torque, the rotor
    command ``u = B [tau_r; d* f_c]``, with ``protect`` the bounded command and the anti-windup
    (f_c back-calculated toward the force the bounded command gives along d*, q_d pulled toward
    the attitude flown, xi held), then one step of the states.  Returns ``(u, f_c, floor hit,
    saturated, f_c before the floor)``; q_d and xi advance in place."""
    tau = hc_torque(w, J, k_ap, k_ad, o[16:20], o[20:23], ddot)
    sx, sy, sz = o[0], o[1], o[2]
    x = np.array([tau[0], tau[1], tau[2], sx * f_c, sy * f_c, sz * f_c])
    u = B @ x
    f_c_dot = o[9]
    w_d = o[13:16].copy()
    e_p = o[23:26].copy()
    saturated = False
    if protect:
        u, saturated, _, _ = bounded_command(u, x[3:6].copy(), x[0:3].copy(), A_f, A_tau, u_max)
        if saturated:
            f = F @ u
            f_along = f[0] * sx + f[1] * sy + f[2] * sz
            f_c_dot = f_c_dot + (f_along - f_c) / AW_FORCE_TAU_S
            e = quat_error(qd[0], qd[1], qd[2], qd[3], q[0], q[1], q[2], q[3])
            k = AW_ATTITUDE_RATE
            w_d = np.array([w_d[0] + k * e[1], w_d[1] + k * e[2], w_d[2] + k * e[3]])
            e_p = np.zeros(3)
    unfloored = f_c + dt * f_c_dot
    f_c, hit = hc_advance(f_c, f_c_dot, qd, w_d, xi, e_p, dt, floor, integrate)
    return u, f_c, hit, saturated, unfloored


@njit(cache=True)
def hc_update(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_j: Vec,
    r_q: Vec,
    r_w: Vec,
    r_s: Vec,
    prm: Vec,
    f_c: float,
    qd: Vec,
    xi: Vec,
    out: Vec,
    policy: int,
    filt: Vec,
    has_filt: bool,
    tau_s: float,
    alpha: float,
    J: Vec,
    dt: float,
    floor: float,
    integrate: bool,
    B: Vec,
    F: Vec,
    protect: bool,
    A_f: Vec,
    A_tau: Vec,
    u_max: Vec,
) -> tuple[Vec, float, bool, bool, float]:
    """The whole HC update with a ``filtered`` (policy 0), ``zero`` (1) or ``analytic`` (2)
    w_d_dot: :func:`hc_law`, w_d_dot, :func:`hc_finish` (its result).  ``r_s``: the reference
    snap (the analytic policy's feed-forward)."""
    hc_law(p, v, q, w, r_p, r_v, r_a, r_j, r_q, r_w, prm, f_c, qd, xi, out)
    if policy == 0:
        ddot = np.array(hc_w_d_dot_filtered(out[13:16], filt, has_filt, tau_s, alpha))
    elif policy == 2:
        ddot = hc_w_d_dot_analytic(out, q, r_a, r_j, r_s, r_w, prm, f_c)
    else:
        ddot = np.zeros(3)
    return hc_finish(
        out, ddot, q, w, J, prm[P_KAP], prm[P_KAD], f_c, qd, xi, dt, floor, integrate, B, F,
        protect, A_f, A_tau, u_max,
    )  # fmt: skip


@njit(cache=True)
def _rot3(q: Vec) -> Vec:
    """``dynamics.frames.quat_to_rot`` (same operations), as a 3 x 3 array."""
    return _rot(q[0], q[1], q[2], q[3]).reshape(3, 3)


@njit(cache=True)
def gc_wrench(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_q: Vec,
    r_w: Vec,
    r_w_dot: Vec,
    k: Vec,
    m: float,
    g: float,
    J: Vec,
    int_e_p: Vec,
    int_e_a: Vec,
) -> tuple[Vec, Vec, Vec, Vec]:
    """The geometric controller's body wrench ``(f_B, tau_B)`` and its errors ``(e_p, e_a)``
    (eqs. 4.5-4.6; ``k`` rows: k_p1, k_p2, k_p3, k_r1, k_r2, k_r3)."""
    R, R_r = _rot3(q), _rot3(r_q)
    M = R.T @ R_r
    # e_a = 1/2 (1/2 vee(S)), S = M^T - M, element by element (the same operations)
    e_a = np.empty(3)
    e_a[0] = 0.5 * (0.5 * ((M[1, 2] - M[2, 1]) - (M[2, 1] - M[1, 2])))
    e_a[1] = 0.5 * (0.5 * ((M[2, 0] - M[0, 2]) - (M[0, 2] - M[2, 0])))
    e_a[2] = 0.5 * (0.5 * ((M[0, 1] - M[1, 0]) - (M[1, 0] - M[0, 1])))
    e_w = M @ r_w
    # the vector expressions of the law, element by element in the same order (no temporaries)
    e_p, v_p, v_R = np.empty(3), np.empty(3), np.empty(3)
    for i in range(3):
        e_p[i] = p[i] - r_p[i]
        e_v = v[i] - r_v[i]
        e_w[i] = w[i] - e_w[i]
        v_p[i] = r_a[i] - k[0, i] * e_p[i] - k[1, i] * e_v - k[2, i] * int_e_p[i]
        v_R[i] = r_w_dot[i] - k[3, i] * e_a[i] - k[4, i] * e_w[i] - k[5, i] * int_e_a[i]
    v_p[2] = v_p[2] + g  # (v_p + g e3)
    f_B = R.T @ v_p
    for i in range(3):
        f_B[i] = m * f_B[i]
    Jw = J @ w
    tau_B = J @ v_R
    tau_B[0] += w[1] * Jw[2] - w[2] * Jw[1]
    tau_B[1] += w[2] * Jw[0] - w[0] * Jw[2]
    tau_B[2] += w[0] * Jw[1] - w[1] * Jw[0]
    return f_B, tau_B, e_p, e_a


@njit(cache=True)
def gc_update(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_q: Vec,
    r_w: Vec,
    r_w_dot: Vec,
    k: Vec,
    m: float,
    g: float,
    J: Vec,
    int_e_p: Vec,
    int_e_a: Vec,
    dt: float,
    A_f: Vec,
    A_tau: Vec,
    protect: bool,
    u_max: Vec,
) -> tuple[Vec, bool]:
    """The whole GC update: :func:`gc_wrench`, ``u = A^+ [f_B; tau_B]``, with ``protect`` the
    bounded command and conditional integration (the integrals advance in place only while
    the command is inside the box).  Returns ``(u, saturated)``."""
    f_B, tau_B, e_p, e_a = gc_wrench(
        p, v, q, w, r_p, r_v, r_a, r_q, r_w, r_w_dot, k, m, g, J, int_e_p, int_e_a
    )
    u = A_f @ f_B + A_tau @ tau_B
    if protect:
        u, saturated, _, _ = bounded_command(u, f_B, tau_B, A_f, A_tau, u_max)
        if saturated:
            return u, True
    for i in range(3):
        int_e_p[i] = int_e_p[i] + dt * e_p[i]
        int_e_a[i] = int_e_a[i] + dt * e_a[i]
    return u, False


@njit(cache=True)
def remainder_2pi(x: float) -> float:
    """``math.remainder(x, 2 pi)``, exactly, for ``|x| <= 4 pi`` (the FC's yaw difference, two
    angles of ``(-pi, pi]``, is within ``2 pi``): each subtraction of ``2 pi`` there is exact
    (Sterbenz), a tie keeps the even multiple, a zero keeps the sign of ``x``.  Wider ``x``
    (never an FC's) are first brought in by whole turns, not exactly."""
    y = 2.0 * math.pi
    x0 = x
    while x > 2.0 * y or x < -2.0 * y:  # not exact; unreachable for the FC's angles
        x = x - y if x > 0.0 else x + y
    half = 0.5 * y
    turns = 0
    while x > half:
        x, turns = x - y, turns + 1
    while x < -half:
        x, turns = x + y, turns - 1
    if (x == half or x == -half) and turns % 2 != 0:  # a tie goes to the even multiple
        x = x - y if x > 0.0 else x + y
    if x == 0.0:
        return math.copysign(0.0, x0)  # a zero result has the sign of x, as IEEE's remainder
    return x


@njit(cache=True)
def _euler_zyx(R: Vec) -> Vec:
    """``dynamics.frames.euler_zyx_from_rot`` (same operations)."""
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    phi = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    return np.array([phi, theta, psi])


@njit(cache=True)
def fc_attitude_error(q: Vec, r_q: Vec) -> tuple[Vec, Vec]:
    """``(delta - delta_r, delta_r)``: ZYX Euler angles of the attitude and of the reference
    (the caller wraps the yaw difference: Numba has no ``math.remainder``)."""
    delta_r = _euler_zyx(_rot3(r_q))
    return _euler_zyx(_rot3(q)) - delta_r, delta_r


@njit(cache=True)
def fc_wrench(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_w: Vec,
    r_w_dot: Vec,
    e_delta: Vec,
    K: Vec,
    m: float,
    g: float,
    J: Vec,
) -> tuple[Vec, Vec]:
    """The flatness-based controller's body wrench: ``mu = mu_r - K_f (x - x_r)``,
    ``f_B = R^T mu_p``, ``tau_B = mu_tau + w x J w``."""
    err = np.concatenate((p - r_p, v - r_v, e_delta, w - r_w))
    a = r_a.copy()
    a[2] = r_a[2] + g
    mu = np.concatenate((m * a, J @ r_w_dot)) - K @ err
    R = _rot3(q)
    f_B = R.T @ mu[:3]
    Jw = J @ w
    cw = np.array(
        [w[1] * Jw[2] - w[2] * Jw[1], w[2] * Jw[0] - w[0] * Jw[2], w[0] * Jw[1] - w[1] * Jw[0]]
    )
    return f_B, mu[3:] + cw


@njit(cache=True)
def fc_update(
    p: Vec,
    v: Vec,
    q: Vec,
    w: Vec,
    r_p: Vec,
    r_v: Vec,
    r_a: Vec,
    r_q: Vec,
    r_w: Vec,
    r_w_dot: Vec,
    K: Vec,
    m: float,
    g: float,
    J: Vec,
    A_f: Vec,
    A_tau: Vec,
    protect: bool,
    u_max: Vec,
) -> tuple[Vec, bool]:
    """The whole FC update with gain ``K``: the attitude error (yaw wrapped), :func:`fc_wrench`,
    ``u = A^+ [f_B; tau_B]``, with ``protect`` the bounded command.  Returns ``(u, saturated)``."""
    e_delta, _ = fc_attitude_error(q, r_q)
    e_delta[2] = remainder_2pi(e_delta[2])
    f_B, tau_B = fc_wrench(p, v, q, w, r_p, r_v, r_a, r_w, r_w_dot, e_delta, K, m, g, J)
    u = A_f @ f_B + A_tau @ tau_B
    if protect:
        u, saturated, _, _ = bounded_command(u, f_B, tau_B, A_f, A_tau, u_max)
        return u, saturated
    return u, False


def warm_up() -> float:
    """Compile (or load from the cache) every law's kernels for the argument types the
    controllers pass; returns the seconds it took.  Called where a process starts, so that no
    flight ever waits for a compiler."""
    import time

    t0 = time.perf_counter()
    z3, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    e3 = np.array([0.0, 0.0, 1.0])
    prm = np.zeros(N_PARAMS)
    prm[P_M], prm[P_G] = 1.0, 9.81
    out = np.zeros(OUT)
    hc_law(z3, z3, q, z3, z3, z3, z3, z3, q, z3, prm, 10.0, q.copy(), z3.copy(), out)
    hc_w_d_dot_filtered(z3, z3.copy(), False, 0.01, 0.1)
    J9 = np.eye(3).reshape(-1).copy()
    hc_torque(z3, J9, 1.0, 1.0, out[16:20], out[20:23], z3)
    hc_advance(10.0, 0.0, q.copy(), z3, z3.copy(), z3, 1e-3, 1.0, True)
    quat_error(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    J = np.eye(3)
    gc_wrench(z3, z3, q, z3, z3, z3, z3, q, z3, z3, np.ones((6, 3)), 1.0, 9.81, J, z3, z3)
    e, _ = fc_attitude_error(q, q)
    fc_wrench(z3, z3, q, z3, z3, z3, e3, z3, z3, e, np.zeros((6, 12)), 1.0, 9.81, J)
    remainder_2pi(1.0)
    n = 6
    B, F, Af = np.ones((n, 6)), np.ones((3, n)), np.ones((n, 3))
    umax = np.ones(n)
    hc_update(
        z3, z3, q, z3, z3, z3, z3, z3, q, z3, z3, prm, 10.0, q.copy(), z3.copy(), out, 2,
        z3.copy(), False, 0.01, 0.1, J9, 1e-3, 1.0, True, B, F, True, Af, Af, umax,
    )  # fmt: skip
    hc_finish(
        out, z3, q, z3, J9, 1.0, 1.0, 10.0, q.copy(), z3.copy(), 1e-3, 1.0, True, B, F, True,
        Af, Af, umax,
    )  # fmt: skip
    k6 = np.ones((6, 3))
    gc_update(
        z3, z3, q, z3, z3, z3, z3, q, z3, z3, k6, 1.0, 9.81, J, z3.copy(), z3.copy(), 1e-3, Af,
        Af, True, umax,
    )  # fmt: skip
    fc_update(
        z3, z3, q, z3, z3, z3, e3, q, z3, z3, np.zeros((6, 12)), 1.0, 9.81, J, Af, Af, True, umax
    )
    return time.perf_counter() - t0
