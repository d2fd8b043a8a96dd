"""Key performance indices (thesis section 4.2.3) with the definitions of SPEC section 8.

* ``u_norm_hz``: time mean of sqrt(||u||_2), u in Hz^2 (the thesis' "||u|| [Hz]"; 102.3 at
  HR01's level hover);
* ``omega_norm_rad_s``: time mean of the rotor-speed vector norm in rad/s (Gazebo table unit);
* ``ep_norm_m``: time mean of ||e_p||;
* ``ea_deg``: time mean of 2 arccos(min(1, |q . q_r|)) in degrees;
* ``msi``: mean over time and rotors of (u_i / u_max^2)^2 (0.134 at level hover; the printed
  formula squares the sum and is a misprint);
* ``rmse``: per x, y, z [m] and ZYX roll, pitch, yaw [deg], angle differences wrapped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frames import euler_zyx_from_quats

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings
RAD2DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Rmse:
    x_m: float
    y_m: float
    z_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class Kpis:
    u_norm_hz: float
    omega_norm_rad_s: float
    ep_norm_m: float
    ea_deg: float
    msi: float
    rmse: Rmse

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def attitude_error_rad(q: Vec, q_r: Vec) -> Vec:
    """Row-wise Riemannian distance on S^3 (double cover handled by the absolute value)."""
    c = np.abs(np.sum(np.asarray(q) * np.asarray(q_r), axis=1))
    return 2.0 * np.arccos(np.minimum(1.0, c))


def _wrap(a: Vec) -> Vec:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def compute_kpis(
    t_s: Vec,
    p_W: Vec,
    q_WB: Vec,
    p_r: Vec,
    q_r: Vec,
    u_hz2: Vec,
    u_max_hz2: Vec,
    from_s: float = 0.0,
) -> Kpis:
    """KPIs over the samples with ``t_s >= from_s`` (arrays are row-per-sample)."""
    sel = np.asarray(t_s) >= from_s
    if not np.any(sel):
        raise ValueError(f"no samples at or after from_s = {from_s} s")
    p, q, pr, qr, u = p_W[sel], q_WB[sel], p_r[sel], q_r[sel], u_hz2[sel]
    e_p = p - pr
    speeds_rad_s = np.sign(u) * np.sqrt(np.abs(u)) * 2.0 * math.pi
    eul = euler_zyx_from_quats(q / np.linalg.norm(q, axis=1, keepdims=True))
    eul_r = euler_zyx_from_quats(qr / np.linalg.norm(qr, axis=1, keepdims=True))
    e_ang = _wrap(eul - eul_r)
    rm_p = np.sqrt(np.mean(e_p**2, axis=0))
    rm_a = np.sqrt(np.mean(e_ang**2, axis=0)) * RAD2DEG
    return Kpis(
        u_norm_hz=float(np.mean(np.sqrt(np.linalg.norm(u, axis=1)))),
        omega_norm_rad_s=float(np.mean(np.linalg.norm(speeds_rad_s, axis=1))),
        ep_norm_m=float(np.mean(np.linalg.norm(e_p, axis=1))),
        ea_deg=float(np.mean(attitude_error_rad(q, qr)) * RAD2DEG),
        msi=float(np.mean((u / np.asarray(u_max_hz2)) ** 2)),
        rmse=Rmse(*(float(x) for x in rm_p), *(float(x) for x in rm_a)),
    )


def format_kpi_table(rows: list[tuple[str, Kpis]]) -> str:
    """A plain-text table, one row per labelled run."""
    head = (
        f"{'run':<22}{'|u| [Hz]':>10}{'|w| [rad/s]':>13}{'|e_p| [m]':>11}{'e_a [deg]':>11}{'MSI':>8}"
        f"{'x':>9}{'y':>9}{'z':>9}{'roll':>8}{'pitch':>8}{'yaw':>8}"
    )
    lines = [head, f"{'':<22}{'':>53}{'RMSE [m]':>27}{'RMSE [deg]':>24}", "-" * len(head)]
    for label, k in rows:
        r = k.rmse
        lines.append(
            f"{label:<22}{k.u_norm_hz:>10.4f}{k.omega_norm_rad_s:>13.2f}{k.ep_norm_m:>11.5f}"
            f"{k.ea_deg:>11.4f}{k.msi:>8.4f}{r.x_m:>9.5f}{r.y_m:>9.5f}{r.z_m:>9.5f}"
            f"{r.roll_deg:>8.4f}{r.pitch_deg:>8.4f}{r.yaw_deg:>8.4f}"
        )
    return "\n".join(lines)
