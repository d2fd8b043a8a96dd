"""The compiled closed loop (Numba): :func:`flightstack.runtime.runner.run_closed_loop`'s loop
for the ``compiled`` engine, without a return to Python between control periods.

Per control period it does what the Python loop does, in the same order and through the same
kernels: log the true state, take the measurement (pre-drawn noise through
:func:`dynamics.kernels.noisy_state`), pick the delayed sample, run the controller's whole
update (:func:`flightstack.control.kernels.hc_update`, ``gc_update`` or ``fc_update``), check
for divergence, hand the (delayed) command to the rotors and step the plant
(:func:`dynamics.kernels.plant_steps`, ``sub`` steps).  Nothing of a law lives here: a change to
a law is a change to its kernel, which the controller classes call too, and a test holds this
loop to the Python one (:mod:`tests.integration.test_engines`).

Flown in chunks of control periods so that the caller can report progress and be interrupted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from dynamics.kernels import _rot_xyzw, noisy_state, plant_steps
from flightstack.control.kernels import fc_update, gc_update, hc_update

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

HC, GC, FC = 0, 1, 2  # controller kinds
# divergence codes (status[0]); status[1] is the period it happened in
OK, NONFINITE_STATE, NONFINITE_COMMAND, OUT_OF_BOUND = 0, 1, 2, 3


@njit(cache=True)
def fly_chunk(
    k0: int,
    k1: int,
    sub: int,
    kind: int,
    x: Vec,
    speed: Vec,
    plant: tuple,
    wind: Vec,
    ref: tuple,
    draws: Vec,
    d_meas: int,
    d_cmd: int,
    cmd0: Vec,
    hc: tuple,
    hc_state: Vec,
    gc: tuple,
    fc: tuple,
    common: tuple,
    logs: tuple,
    bound_m: float,
    status: Vec,
    counts: Vec,
) -> int:
    """Fly control periods ``k0`` to ``k1 - 1``; returns the next period (``k1``, or the period after
    the one that diverged, with ``status`` set).

    ``x`` = plant configuration (7) and velocity (6), in place; ``speed``: rotor speeds;
    ``plant`` = plant_step's packed arrays (motors, A, aero, torque_B, body, J, J_inv, g_W,
    flags); ``wind``: world wind per physics step (one zero row without wind); ``ref`` = the
    reference table (p, v, a, j, q, w, w_dot), a row per period; ``draws``: scaled noise, row
    k + 1 for period k (none: zero rows); ``logs`` = (p, v, q, w, u, measurements);
    ``hc`` = (prm, qd, xi, out, filt, J9, B, F, policy, tau_s, alpha, floor, integrate);
    ``hc_state`` = [f_c, has_filt]; ``gc`` = (k, int_e_p, int_e_a); ``fc`` = (K table, K index
    per period); ``common`` = (m, g, J, A_f, A_tau, protect, u_max, dt);
    ``counts`` = [saturated periods, f_c floor hits, f_c before the first floor hit].
    """
    motors, A, aero, torque_B, body, J_p, J_inv_p, g_W, flags = plant
    r_p, r_v, r_a, r_j, r_q, r_w, r_wd, r_s = ref
    P, V, Q, W, U, M = logs
    prm, qd, xi, out, filt, J9, B, F, policy, tau_s, alpha, floor, integrate = hc
    k_gc, int_e_p, int_e_a = gc
    K_table, K_index = fc
    m, g, J, A_f, A_tau, protect, u_max, dt = common
    noisy = draws.shape[1] == 12 and draws.shape[0] > 1
    windy = wind.shape[0] > 1
    q = x[:7].copy()
    v = x[7:].copy()
    n_rot = cmd0.shape[0]
    k = k0
    while k < k1:
        R = _rot_xyzw(q[3], q[4], q[5], q[6])
        p_t = q[:3].copy()
        v_t = R @ v[:3]
        q_t = np.array([q[6], q[3], q[4], q[5]])
        w_t = v[3:].copy()
        P[k], V[k], Q[k], W[k] = p_t, v_t, q_t, w_t
        if noisy:
            p_m, v_m, q_m, w_m = noisy_state(p_t, v_t, q_t, w_t, draws[k + 1])
        else:
            p_m, v_m, q_m, w_m = p_t, v_t, q_t, w_t
        M[k, 0:3], M[k, 3:6], M[k, 6:10], M[k, 10:13] = p_m, v_m, q_m, w_m
        j = k - d_meas if k >= d_meas else 0
        sp, sv, sq, sw = M[j, 0:3].copy(), M[j, 3:6].copy(), M[j, 6:10].copy(), M[j, 10:13].copy()
        if kind == HC:
            u, f_c, hit, sat, unfloored = hc_update(
                sp, sv, sq, sw, r_p[k], r_v[k], r_a[k], r_j[k], r_q[k], r_w[k], r_s[k], prm,
                hc_state[0], qd, xi, out, policy, filt, hc_state[1] != 0.0, tau_s, alpha, J9, dt,
                floor, integrate, B, F, protect, A_f, A_tau, u_max,
            )  # fmt: skip
            hc_state[0] = f_c
            hc_state[1] = 1.0
            if hit:
                if counts[1] == 0.0:
                    counts[2] = unfloored
                counts[1] += 1.0
        elif kind == GC:
            u, sat = gc_update(
                sp, sv, sq, sw, r_p[k], r_v[k], r_a[k], r_q[k], r_w[k], r_wd[k], k_gc, m, g, J,
                int_e_p, int_e_a, dt, A_f, A_tau, protect, u_max,
            )  # fmt: skip
        else:
            u, sat = fc_update(
                sp, sv, sq, sw, r_p[k], r_v[k], r_a[k], r_q[k], r_w[k], r_wd[k],
                K_table[K_index[k]], m, g, J, A_f, A_tau, protect, u_max,
            )  # fmt: skip
        if sat:
            counts[0] += 1.0
        U[k] = u
        u_sum = 0.0
        for i in range(n_rot):
            u_sum += u[i]
        if not math.isfinite(u_sum) or k % 10 == 0:
            code = OK
            # as State.is_finite: one sum of the 13 numbers
            total = np.sum(p_t) + np.sum(v_t) + np.sum(q_t) + np.sum(w_t)
            if not math.isfinite(total):
                code = NONFINITE_STATE
            elif not math.isfinite(u_sum):
                code = NONFINITE_COMMAND
            else:
                e0, e1, e2 = p_t[0] - r_p[k, 0], p_t[1] - r_p[k, 1], p_t[2] - r_p[k, 2]
                if math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) > bound_m:
                    code = OUT_OF_BOUND
            if code != OK:
                status[0], status[1] = code, k
                x[:7], x[7:] = q, v
                return k + 1
        u_rot = U[k - d_cmd] if k >= d_cmd else cmd0
        winds = wind[k * sub : (k + 1) * sub] if windy else wind
        q, v, _, _, _ = plant_steps(
            sub, q, v, u_rot, speed, motors, A, aero, winds, torque_B, body, J_p, J_inv_p, g_W,
            flags,
        )  # fmt: skip
        k += 1
    x[:7], x[7:] = q, v
    return k
