"""Compiled kernels of the plant (Numba): the free-flyer's forward dynamics, ``q (+) dq`` on
SE(3) and the two fixed-step integrators of :mod:`dynamics.integrate`.

They compute what :mod:`dynamics.rigid_body` asks of Pinocchio (``pin.aba`` on the one-body
free-flyer model, ``pin.integrate``), in closed form, for the ``compiled`` engine of
:class:`dynamics.simulator.Simulator`; the Pinocchio engine stays the reference and tests hold
the two together (acceleration to 1e-10 relative at random states and wrenches, whole flights
to 1e-8).

For one rigid body whose centre of mass is the body origin, with body velocity ``v`` (linear)
and ``w`` (angular), body wrench ``(f, tau)`` and gravity (with any constant world force folded
in) ``g_W``, the spatial acceleration Pinocchio returns is::

    dv = f / m + R^T g_W - w x v
    dw = J^-1 (tau - w x J w)

Compiled once per machine (``cache=True``, beside this file); :func:`warm_up` triggers it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


@njit(cache=True)
def qmul(
    pw: float, px: float, py: float, pz: float, qw: float, qx: float, qy: float, qz: float
) -> tuple[float, float, float, float]:
    """Hamilton product ``p q`` of two ``[w, x, y, z]`` quaternions given as scalars."""
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


@njit(cache=True)
def _rot_xyzw(x: float, y: float, z: float, w: float) -> Vec:
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit(cache=True)
def free_flyer_accel(q: Vec, v: Vec, wrench: Vec, m: float, J: Vec, J_inv: Vec, g_W: Vec) -> Vec:
    """``pin.aba`` of the one-body free-flyer: ``q = [p, quat_xyzw]``, ``v = [v_B, w_B]``
    (:func:`_accel_t` on arrays)."""
    a = _accel_t(
        (q[0], q[1], q[2], q[3], q[4], q[5], q[6]), (v[0], v[1], v[2], v[3], v[4], v[5]),
        wrench, m, J, J_inv, g_W,
    )  # fmt: skip
    out = np.empty(6)
    for i in range(6):
        out[i] = a[i]
    return out


@njit(cache=True)
def se3_integrate(q: Vec, dq: Vec) -> Vec:
    """``pin.integrate`` on the free-flyer: ``q (+) dq = q exp6(dq)`` (body-frame twist;
    :func:`_integrate_t` on arrays)."""
    r = _integrate_t(
        (q[0], q[1], q[2], q[3], q[4], q[5], q[6]), (dq[0], dq[1], dq[2], dq[3], dq[4], dq[5])
    )
    out = np.empty(7)
    for i in range(7):
        out[i] = r[i]
    return out


@njit(cache=True)
def _accel_t(q, v, wrench, m, J, J_inv, g_W):
    """:func:`free_flyer_accel` on tuples (no arrays made): the same operations."""
    x, y, z, w = q[3], q[4], q[5], q[6]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    vx, vy, vz, wx, wy, wz = v
    a0 = wrench[0] / m + r00 * g_W[0] + r10 * g_W[1] + r20 * g_W[2]
    a1 = wrench[1] / m + r01 * g_W[0] + r11 * g_W[1] + r21 * g_W[2]
    a2 = wrench[2] / m + r02 * g_W[0] + r12 * g_W[1] + r22 * g_W[2]
    a0 -= wy * vz - wz * vy
    a1 -= wz * vx - wx * vz
    a2 -= wx * vy - wy * vx
    jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    t0 = wrench[3] - (wy * jw2 - wz * jw1)
    t1 = wrench[4] - (wz * jw0 - wx * jw2)
    t2 = wrench[5] - (wx * jw1 - wy * jw0)
    a3 = J_inv[0, 0] * t0 + J_inv[0, 1] * t1 + J_inv[0, 2] * t2
    a4 = J_inv[1, 0] * t0 + J_inv[1, 1] * t1 + J_inv[1, 2] * t2
    a5 = J_inv[2, 0] * t0 + J_inv[2, 1] * t1 + J_inv[2, 2] * t2
    return (a0, a1, a2, a3, a4, a5)


@njit(cache=True)
def _integrate_t(q, dq):
    """:func:`se3_integrate` on tuples (no arrays made): the same operations."""
    ux, uy, uz, wx, wy, wz = dq
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-6:
        b = 0.5 - th2 / 24.0
        c = 1.0 / 6.0 - th2 / 120.0
        s_half = 0.5 - th2 / 48.0
    else:
        b = (1.0 - math.cos(th)) / th2
        c = (th - math.sin(th)) / (th2 * th)
        s_half = math.sin(0.5 * th) / th
    cx, cy, cz = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
    ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    tx = ux + b * cx + c * ccx
    ty = uy + b * cy + c * ccy
    tz = uz + b * cz + c * ccz
    x, y, z, w = q[3], q[4], q[5], q[6]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    p0 = q[0] + r00 * tx + r01 * ty + r02 * tz
    p1 = q[1] + r10 * tx + r11 * ty + r12 * tz
    p2 = q[2] + r20 * tx + r21 * ty + r22 * tz
    ew, ex, ey, ez = math.cos(0.5 * th), s_half * wx, s_half * wy, s_half * wz
    nw = w * ew - x * ex - y * ey - z * ez
    nx = w * ex + x * ew + y * ez - z * ey
    ny = w * ey - x * ez + y * ew + z * ex
    nz = w * ez + x * ey - y * ex + z * ew
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (p0, p1, p2, nx / n, ny / n, nz / n, nw / n)


@njit(cache=True)
def _bracket_t(a, b):
    return (
        a[4] * b[2] - a[5] * b[1] + a[1] * b[5] - a[2] * b[4],
        a[5] * b[0] - a[3] * b[2] + a[2] * b[3] - a[0] * b[5],
        a[3] * b[1] - a[4] * b[0] + a[0] * b[4] - a[1] * b[3],
        a[4] * b[5] - a[5] * b[4],
        a[5] * b[3] - a[3] * b[5],
        a[3] * b[4] - a[4] * b[3],
    )


@njit(cache=True)
def _axpy(x, k, y):
    """``x + k y`` of two 6-tuples."""
    return (
        x[0] + k * y[0], x[1] + k * y[1], x[2] + k * y[2],
        x[3] + k * y[3], x[4] + k * y[4], x[5] + k * y[5],
    )  # fmt: skip


@njit(cache=True)
def _scale(k, x):
    return (k * x[0], k * x[1], k * x[2], k * x[3], k * x[4], k * x[5])


@njit(cache=True)
def rk4_step(
    q: Vec, v: Vec, dt: float, wrench: Vec, m: float, J: Vec, J_inv: Vec, g_W: Vec
) -> tuple[Vec, Vec]:
    """One RKMK4 step, the scheme of :func:`dynamics.integrate.rk4_step` (Munthe-Kaas'
    two-commutator form) with the wrench held over the step.  Stages on tuples: the same
    operations as the array form, without its small arrays."""
    h = 0.5 * dt
    q0 = (q[0], q[1], q[2], q[3], q[4], q[5], q[6])
    v1 = (v[0], v[1], v[2], v[3], v[4], v[5])
    a1 = _accel_t(q0, v1, wrench, m, J, J_inv, g_W)
    v2 = _axpy(v1, h, a1)
    a2 = _accel_t(_integrate_t(q0, _scale(h, v1)), v2, wrench, m, J, J_inv, g_W)
    v3 = _axpy(v1, h, a2)
    t3 = _axpy(_scale(h, v2), dt * dt / 8.0, _bracket_t(v1, v2))
    a3 = _accel_t(_integrate_t(q0, t3), v3, wrench, m, J, J_inv, g_W)
    v4 = _axpy(v1, dt, a3)
    a4 = _accel_t(_integrate_t(q0, _scale(dt, v3)), v4, wrench, m, J, J_inv, g_W)
    s = dt / 6.0
    c = dt * dt / 12.0
    b14 = _bracket_t(v1, v4)
    qn = _integrate_t(
        q0,
        (
            s * (v1[0] + 2.0 * (v2[0] + v3[0]) + v4[0]) + c * b14[0],
            s * (v1[1] + 2.0 * (v2[1] + v3[1]) + v4[1]) + c * b14[1],
            s * (v1[2] + 2.0 * (v2[2] + v3[2]) + v4[2]) + c * b14[2],
            s * (v1[3] + 2.0 * (v2[3] + v3[3]) + v4[3]) + c * b14[3],
            s * (v1[4] + 2.0 * (v2[4] + v3[4]) + v4[4]) + c * b14[4],
            s * (v1[5] + 2.0 * (v2[5] + v3[5]) + v4[5]) + c * b14[5],
        ),
    )
    q_out = np.empty(7)
    v_out = np.empty(6)
    for i in range(7):
        q_out[i] = qn[i]
    for i in range(6):
        v_out[i] = v1[i] + s * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
    return q_out, v_out


@njit(cache=True)
def semi_implicit_step(
    q: Vec, v: Vec, dt: float, wrench: Vec, m: float, J: Vec, J_inv: Vec, g_W: Vec
) -> tuple[Vec, Vec]:
    """One symplectic-Euler step, as :func:`dynamics.integrate.semi_implicit_step`."""
    v_next = v + dt * free_flyer_accel(q, v, wrench, m, J, J_inv, g_W)
    return se3_integrate(q, dt * v_next), v_next


@njit(cache=True)
def rotor_aero_wrench(
    u: Vec,
    v_B: Vec,
    w_B: Vec,
    wind_B: Vec,
    P: Vec,
    Z: Vec,
    c_f: Vec,
    c_tau: Vec,
    c_drag: Vec,
    c_roll: Vec,
    zero_thrust_airspeed: float,
) -> Vec:
    """The motor model's rotor aerodynamics (:mod:`dynamics.aero`), rotor by rotor: body wrench
    of commands ``u`` [Hz^2] with rotors at ``P`` (n, 3) along ``Z`` (n, 3)."""
    out = np.zeros(6)
    for i in range(u.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        zx, zy, zz = Z[i, 0], Z[i, 1], Z[i, 2]
        # air-relative velocity of the rotor's centre: v + w x p - wind
        ax = v_B[0] - wind_B[0] + (w_B[1] * pz - w_B[2] * py)
        ay = v_B[1] - wind_B[1] + (w_B[2] * px - w_B[0] * pz)
        az = v_B[2] - wind_B[2] + (w_B[0] * py - w_B[1] * px)
        axial = ax * zx + ay * zy + az * zz
        scale = 1.0 - abs(axial) / zero_thrust_airspeed
        scale = 0.0 if scale < 0.0 else (1.0 if scale > 1.0 else scale)
        vx, vy, vz = ax - axial * zx, ay - axial * zy, az - axial * zz
        speed = 2.0 * math.pi * math.sqrt(abs(u[i]))
        dx, dy, dz = -speed * c_drag[i] * vx, -speed * c_drag[i] * vy, -speed * c_drag[i] * vz
        thrust = c_f[i] * u[i] * scale
        fx, fy, fz = thrust * zx + dx, thrust * zy + dy, thrust * zz + dz
        out[0] += fx
        out[1] += fy
        out[2] += fz
        # moment of thrust and drag at the rotor, reaction torque, rolling moment
        react = c_tau[i] * u[i]
        roll = -speed * c_roll[i]
        out[3] += py * fz - pz * fy + react * zx + roll * vx
        out[4] += pz * fx - px * fz + react * zy + roll * vy
        out[5] += px * fy - py * fx + react * zz + roll * vz
    return out


@njit(cache=True)
def _force_interval(a: Vec, b: Vec, c: Vec, r: float) -> tuple[float, float]:
    """The ``s`` in ``[0, 1]`` with ``0 <= s a_i + r b_i <= c_i`` for every i (empty: lo > hi)."""
    lo, hi = 0.0, 1.0
    for i in range(a.shape[0]):
        ai, bi, ci = a[i], b[i], c[i]
        low, high = -r * bi, ci - r * bi
        if abs(ai) < 1e-300:
            if low > 0.0 or high < 0.0:
                return 1.0, 0.0
            continue
        if ai > 0:
            x1, x2 = low / ai, high / ai
        else:
            x1, x2 = high / ai, low / ai
        lo, hi = max(lo, x1), min(hi, x2)
    return lo, hi


@njit(cache=True)
def priority_shares(u_f: Vec, u_tau: Vec, u_max: Vec) -> tuple[float, float]:
    """``(s, r)`` of :class:`dynamics.allocation.BoundedAllocation`: the largest torque share
    ``r`` (bisection to 2^-40), then the largest force share ``s``, with
    ``0 <= s u_f + r u_tau <= u_max``."""
    lo, hi = _force_interval(u_f, u_tau, u_max, 1.0)
    if lo <= hi:
        return hi, 1.0
    r_lo, r_hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (r_lo + r_hi)
        lo, hi = _force_interval(u_f, u_tau, u_max, mid)
        if lo <= hi:
            r_lo = mid
        else:
            r_hi = mid
    lo, hi = _force_interval(u_f, u_tau, u_max, r_lo)
    return max(hi, lo), r_lo


@njit(cache=True)
def plant_steps(
    n: int,
    q: Vec,
    v: Vec,
    u_cmd: Vec,
    speed: Vec,
    motors: Vec,
    A: Vec,
    aero: Vec,
    winds: Vec,
    torque_B: Vec,
    body: Vec,
    J: Vec,
    J_inv: Vec,
    g_W: Vec,
    flags: Vec,
) -> tuple[Vec, Vec, Vec, float, int]:
    """``n`` :func:`plant_step` under one held command, the wind of step i in ``winds[i]``
    (one row: the same wind throughout); ``flags[5]`` (on the ground) is kept in place.
    Returns ``(q, v, u applied at the last step, touchdown speed or -1, the step it happened
    in or -1)``."""
    u_applied = np.empty(u_cmd.shape[0])
    touch, touch_at = -1.0, -1
    for i in range(n):
        wind_W = winds[i] if winds.shape[0] > 1 else winds[0]
        u_applied = np.empty(u_cmd.shape[0])
        q, v, on_ground, t = plant_step(
            q, v, u_cmd, speed, u_applied, motors, A, aero, wind_W, torque_B, body, J, J_inv,
            g_W, flags,
        )  # fmt: skip
        flags[5] = 1.0 if on_ground else 0.0
        if t >= 0.0:
            touch, touch_at = t, i
    return q, v, u_applied, touch, touch_at


@njit(cache=True)
def bounded_command(
    u: Vec, f_B: Vec, tau_B: Vec, A_f: Vec, A_tau: Vec, u_max: Vec
) -> tuple[Vec, bool, float, float]:
    """:meth:`dynamics.allocation.BoundedAllocation.bound`: ``(u, False, 1, 1)`` when ``u`` is
    inside ``0 <= u <= u_max``, else ``(s A_f f + r A_tau tau clipped to the box, True, s, r)``
    with the shares of :func:`priority_shares` (``A_f``, ``A_tau``: the force and torque
    columns of ``A^+``, contiguous)."""
    inside = True
    for i in range(u.shape[0]):
        if not (u[i] >= 0.0 and u[i] <= u_max[i]):
            inside = False
    if inside:
        return u, False, 1.0, 1.0
    u_f = A_f @ f_B
    u_tau = A_tau @ tau_B
    s, r = priority_shares(u_f, u_tau, u_max)
    out = s * u_f + r * u_tau
    for i in range(out.shape[0]):
        out[i] = min(max(out[i], 0.0), u_max[i])
    return out, True, s, r


@njit(cache=True)
def _quat_from_euler(phi: float, theta: float, psi: float) -> Vec:
    """:func:`dynamics.frames.quat_from_euler_zyx` (the same operations)."""
    hr, hp, hy = 0.5 * phi, 0.5 * theta, 0.5 * psi
    cr, sr = math.cos(hr), math.sin(hr)
    cp, sp = math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


@njit(cache=True)
def quats_from_euler_zyx(rpy: Vec) -> Vec:
    """Row-wise :func:`dynamics.frames.quat_from_euler_zyx`: ``[w, x, y, z]`` (N, 4) of ZYX
    angles (N, 3), the same numbers as the scalar function row by row."""
    out = np.empty((rpy.shape[0], 4))
    for k in range(rpy.shape[0]):
        out[k] = _quat_from_euler(rpy[k, 0], rpy[k, 1], rpy[k, 2])
    return out


@njit(cache=True)
def noisy_state(p: Vec, v: Vec, q: Vec, w: Vec, n: Vec) -> tuple[Vec, Vec, Vec, Vec]:
    """:meth:`dynamics.sensors.MeasurementNoise.apply` for the draws ``n`` (12, already scaled):
    position, velocity and rate plus their noise, the attitude through ZYX Euler angles plus
    theirs (``[w, x, y, z]`` in and out; the operations of :mod:`dynamics.frames`)."""
    R = _rot_xyzw(q[1], q[2], q[3], q[0])
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0]))) + n[4]
    phi = math.atan2(R[2, 1], R[2, 2]) + n[3]
    psi = math.atan2(R[1, 0], R[0, 0]) + n[5]
    return p + n[0:3], v + n[6:9], _quat_from_euler(phi, theta, psi), w + n[9:12]


KERNEL_STEPS = {"rk4": rk4_step, "semi_implicit": semi_implicit_step}
INTEGRATOR_CODES = {"rk4": 0, "semi_implicit": 1}


@njit(cache=True)
def motors_step(
    u_cmd: Vec, speed: Vec, w_max: Vec, up: Vec, down: Vec, saturate: bool, lag: bool, u_out: Vec
) -> None:
    """:meth:`dynamics.motors.Motors.step` with lag or saturation: rotor speeds ``speed`` [Hz]
    advance in place under commands ``u_cmd`` [Hz^2] (clamped to ``[0, w_max]``, then a
    first-order lag with per-step factors ``up``/``down``); the applied ``u`` into ``u_out``."""
    for i in range(u_cmd.shape[0]):
        u = u_cmd[i]
        w = math.copysign(math.sqrt(abs(u)), u)
        if saturate:
            w = 0.0 if w < 0.0 else (w_max[i] if w > w_max[i] else w)
        if lag:
            w0 = speed[i]
            w = w0 + (up[i] if w > w0 else down[i]) * (w - w0)
        speed[i] = w
        u_out[i] = abs(w) * w


@njit(cache=True)
def plant_step(
    q: Vec,
    v: Vec,
    u_cmd: Vec,
    speed: Vec,
    u_applied: Vec,
    motors: Vec,
    A: Vec,
    aero: Vec,
    wind_W: Vec,
    torque_B: Vec,
    body: Vec,
    J: Vec,
    J_inv: Vec,
    g_W: Vec,
    flags: Vec,
) -> tuple[Vec, Vec, bool, float]:
    """One step of :class:`dynamics.simulator.Simulator` with the compiled engine: actuators,
    the body wrench (``A u`` or the rotor aerodynamics in the wind), the body-torque
    disturbance, ground contact and the integrator.  Returns ``(q, v, on_ground, touchdown
    speed or -1)``; ``speed`` and ``u_applied`` are written in place.

    Packed arguments (built once by the simulator): ``motors`` rows w_max, up, down (3, n);
    ``aero`` rows P (3), Z (3), c_f, c_tau, c_drag, c_roll (n, 10); ``body`` = [dt, m, m g,
    f_W,z, zero-thrust airspeed]; ``flags`` = [saturate, lag, aero, has torque, ground,
    on ground, integrator code]."""
    n = u_cmd.shape[0]
    saturate, lag = flags[0] != 0.0, flags[1] != 0.0
    if saturate or lag:
        motors_step(u_cmd, speed, motors[0], motors[1], motors[2], saturate, lag, u_applied)
    else:
        for i in range(n):
            u_applied[i] = u_cmd[i]
    R = _rot_xyzw(q[3], q[4], q[5], q[6])
    if flags[2] != 0.0:
        wind_B = R.T @ wind_W
        wrench = rotor_aero_wrench(
            u_applied, v[:3], v[3:], wind_B, aero[:, 0:3], aero[:, 3:6], aero[:, 6], aero[:, 7],
            aero[:, 8], aero[:, 9], body[4],
        )  # fmt: skip
    else:
        wrench = A @ u_applied
    if flags[3] != 0.0:
        wrench[3] += torque_B[0]
        wrench[4] += torque_B[1]
        wrench[5] += torque_B[2]
    dt = body[0]
    if flags[5] != 0.0:  # resting on the ground: lifts off once the rotors beat the weight
        up_force = R[2, 0] * wrench[0] + R[2, 1] * wrench[1] + R[2, 2] * wrench[2] + body[3]
        if not up_force > body[2]:
            return q, v, True, -1.0
    if flags[6] == 0.0:
        q, v = rk4_step(q, v, dt, wrench, body[1], J, J_inv, g_W)
    else:
        q, v = semi_implicit_step(q, v, dt, wrench, body[1], J, J_inv, g_W)
    if flags[4] != 0.0 and q[2] < 0.0:  # touchdown: inelastic, at rest on z = 0
        R = _rot_xyzw(q[3], q[4], q[5], q[6])
        vw = R @ v[:3]
        touch = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1] + vw[2] * vw[2])
        q[2] = 0.0
        return q, np.zeros(6), True, touch
    return q, v, False, -1.0


@njit(cache=True)
def wind_steps(mean_W: Vec, R_WT: Vec, A: Vec, B: Vec, C: Vec, D: Vec, x: Vec, noise: Vec) -> Vec:
    """``n`` steps of the wind model (:class:`dynamics.wind.Wind`): per turbulence axis i,
    ``y = C_i x_i + D_i e`` and ``x_i <- A_i x_i + B_i e`` on the noise samples ``noise[:,
    i]``; the wind is ``mean_W + R_WT y`` (world frame), one row per step.  The filter
    states ``x`` (3, m) are advanced in place."""
    n, m = noise.shape[0], x.shape[1]
    out = np.empty((n, 3))
    y = np.empty(3)
    xn = np.empty(m)
    for k in range(n):
        for i in range(3):
            e = noise[k, i]
            s = 0.0
            for j in range(m):
                s += C[i, j] * x[i, j]
            y[i] = s + D[i] * e
            for r in range(m):
                s = 0.0
                for j in range(m):
                    s += A[i, r, j] * x[i, j]
                xn[r] = s + B[i, r] * e
            for r in range(m):
                x[i, r] = xn[r]
        for r in range(3):
            out[k, r] = mean_W[r] + (R_WT[r, 0] * y[0] + R_WT[r, 1] * y[1] + R_WT[r, 2] * y[2])
    return out


def warm_up() -> float:
    """Compile (or load from the cache) every kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    q = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    v = np.zeros(6)
    J = np.eye(3)
    for step in KERNEL_STEPS.values():
        step(q, v, 1e-3, np.zeros(6), 1.0, J, J, np.array([0.0, 0.0, -9.81]))
    priority_shares(np.ones(2), -np.ones(2), np.ones(2))
    quats_from_euler_zyx(np.zeros((1, 3)))
    n1 = np.ones(1)
    motors_step(n1, n1.copy(), n1, n1, n1, True, True, n1.copy())
    noisy_state(v[:3], v[:3], np.array([1.0, 0.0, 0.0, 0.0]), v[:3], np.zeros(12))
    plant_steps(
        2, q.copy(), v.copy(), n1, n1.copy(), np.ones((3, 1)), np.ones((6, 1)), np.ones((1, 10)),
        np.zeros((1, 3)), v[:3], np.ones(5), J, J, np.array([0.0, 0.0, -9.81]), np.zeros(7),
    )  # fmt: skip
    cols = np.ones((2, 3))
    bounded_command(-np.ones(2), np.ones(3), np.ones(3), cols, cols, np.ones(2))
    one = np.ones((1, 3))
    rotor_aero_wrench(np.ones(1), v[:3], v[3:], v[:3], one, one, v[:1], v[:1], v[:1], v[:1], 25.0)
    wind_steps(
        v[:3], J, np.zeros((3, 1, 1)), one.T.copy(), one.T.copy(), v[:3], np.zeros((3, 1)), one
    )
    n = np.ones(1)
    plant_step(
        q.copy(), v.copy(), n, n.copy(), n.copy(), np.ones((3, 1)), np.ones((6, 1)),
        np.ones((1, 10)), v[:3], v[:3], np.ones(5), J, J, np.array([0.0, 0.0, -9.81]), np.zeros(7),
    )  # fmt: skip
    return time.perf_counter() - t0


# The events a process says on its first run, when the kernels compile instead of loading
# from their cache (~0.3 s): whoever started the process and times its start-up pauses its
# timer between them (flightstack.runtime.two_process, the tests' Proc), so that a slow or
# busy machine is slower, not failing.
COMPILING_EVENT = "compiling kernels"
COMPILED_EVENT = "kernels compiled"


def warm_up_said(warm: Callable[[], object], say: Callable[[dict[str, Any]], None]) -> float:
    """Run ``warm`` (a kernel warm-up); when Numba compiles a kernel in it (a cache miss: the
    first run on a machine or CPU, not a cache load), ``say`` the :data:`COMPILING_EVENT` at
    the first compile, and the :data:`COMPILED_EVENT` with the warm-up's seconds once it is
    done.  Returns the seconds."""
    from numba.core import event

    t0 = time.perf_counter()
    compiled: list[bool] = []

    class _FirstCompile(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            if not compiled:
                compiled.append(True)
                say({"event": COMPILING_EVENT, "why": "a first run on this machine (or CPU): "
                     "Numba compiles the kernels once into their cache, beside the sources"})

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", _FirstCompile()):
        warm()
    seconds = time.perf_counter() - t0
    if compiled:
        say({"event": COMPILED_EVENT, "s": round(seconds, 1)})
    return seconds
