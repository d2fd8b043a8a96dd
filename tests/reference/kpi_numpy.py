"""The KPIs of SPEC section 8 in vector NumPy: the independent copy the compiled pass of
:func:`flightstack.kpi.compute_kpis` is tested against (it was the product's implementation
before the kernel)."""

from __future__ import annotations

import math

import numpy as np

from dynamics.frames import euler_zyx_from_quats

RAD2DEG = 180.0 / math.pi


def compute_kpis(t_s, p_W, q_WB, p_r, q_r, u_hz2, u_max_hz2, from_s=0.0) -> dict[str, float]:
    sel = np.asarray(t_s) >= from_s
    p, q, pr, qr, u = p_W[sel], q_WB[sel], p_r[sel], q_r[sel], u_hz2[sel]
    e_p = p - pr
    speeds_rad_s = np.sign(u) * np.sqrt(np.abs(u)) * 2.0 * math.pi
    eul = euler_zyx_from_quats(q / np.linalg.norm(q, axis=1, keepdims=True))
    eul_r = euler_zyx_from_quats(qr / np.linalg.norm(qr, axis=1, keepdims=True))
    e_ang = (eul - eul_r + math.pi) % (2.0 * math.pi) - math.pi
    rm_p = np.sqrt(np.mean(e_p**2, axis=0))
    rm_a = np.sqrt(np.mean(e_ang**2, axis=0)) * RAD2DEG
    c = np.abs(np.sum(q * qr, axis=1))
    return {
        "u_norm_hz": float(np.mean(np.sqrt(np.linalg.norm(u, axis=1)))),
        "omega_norm_rad_s": float(np.mean(np.linalg.norm(speeds_rad_s, axis=1))),
        "ep_norm_m": float(np.mean(np.linalg.norm(e_p, axis=1))),
        "ea_deg": float(np.mean(2.0 * np.arccos(np.minimum(1.0, c))) * RAD2DEG),
        "msi": float(np.mean((u / np.asarray(u_max_hz2)) ** 2)),
        **dict(zip(("x_m", "y_m", "z_m"), map(float, rm_p), strict=True)),
        **dict(zip(("roll_deg", "pitch_deg", "yaw_deg"), map(float, rm_a), strict=True)),
    }
