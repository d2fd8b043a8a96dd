"""Key performance indices (thesis section 4.2.3) with the definitions of SPEC section 8.

* ``u_norm_hz``: time mean of sqrt(||u||_2), u in Hz^2 (the thesis' "||u|| [Hz]"; 102.3 at
  HR01's level hover);
* ``omega_norm_rad_s``: time mean of the rotor-speed vector norm in rad/s (Gazebo table unit);
* ``ep_norm_m``: time mean of ||e_p||;
* ``ea_deg``: time mean of ``2 arccos(min(1, |q·q_r|))`` in degrees;
* ``msi``: mean over time and rotors of (u_i / u_max^2)^2 (0.134 at level hover; the printed
  formula squares the sum and is a misprint);
* ``rmse``: per x, y, z [m] and ZYX roll, pitch, yaw [deg], angle differences wrapped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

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


@njit(cache=True)
def _euler_zyx(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    phi = math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    theta = -math.asin(min(max(2 * (x * z - w * y), -1.0), 1.0))
    psi = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


@njit(cache=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def kpi_sums(t_s: Vec, p: Vec, q: Vec, pr: Vec, qr: Vec, u: Vec, u_max: Vec, from_s: float) -> Vec:
    """One pass over the samples with ``t_s >= from_s``: their count, then the sums of
    sqrt(||u||), ||omega|| [rad/s], ||e_p||, the attitude distance [rad], (u_i / u_max,i)^2
    over the rotors, e_p^2 per axis and the wrapped ZYX angle error^2 per axis (12 values)."""
    out = np.zeros(12)
    n_rot = u.shape[1]
    for k in range(t_s.shape[0]):
        if not t_s[k] >= from_s:
            continue
        out[0] += 1.0
        su, sa, sm = 0.0, 0.0, 0.0
        for i in range(n_rot):
            su += u[k, i] * u[k, i]
            sa += abs(u[k, i])
            r = u[k, i] / u_max[i]
            sm += r * r
        out[1] += math.sqrt(math.sqrt(su))
        out[2] += 2.0 * math.pi * math.sqrt(sa)  # |sign(u) sqrt|u|| summed in quadrature
        ex, ey, ez = p[k, 0] - pr[k, 0], p[k, 1] - pr[k, 1], p[k, 2] - pr[k, 2]
        out[3] += math.sqrt(ex * ex + ey * ey + ez * ez)
        c = abs(q[k, 0] * qr[k, 0] + q[k, 1] * qr[k, 1] + q[k, 2] * qr[k, 2] + q[k, 3] * qr[k, 3])
        out[4] += 2.0 * math.acos(min(1.0, c))
        out[5] += sm
        out[6] += ex * ex
        out[7] += ey * ey
        out[8] += ez * ez
        a = _euler_zyx(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        b = _euler_zyx(qr[k, 0], qr[k, 1], qr[k, 2], qr[k, 3])
        for j in range(3):
            e = _wrap(a[j] - b[j])
            out[9 + j] += e * e
    return out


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
    """KPIs over the samples with ``t_s >= from_s`` (arrays are row-per-sample; one compiled
    pass, :func:`kpi_sums`)."""
    f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    u = f(u_hz2)
    u_max = np.broadcast_to(np.asarray(u_max_hz2, dtype=float), u.shape[1:]).copy()
    s = kpi_sums(f(t_s), f(p_W), f(q_WB), f(p_r), f(q_r), u, u_max, float(from_s))
    n = s[0]
    if n == 0:
        raise ValueError(f"no samples at or after from_s = {from_s} s")
    rm = np.sqrt(s[6:12] / n)
    return Kpis(
        u_norm_hz=float(s[1] / n),
        omega_norm_rad_s=float(s[2] / n),
        ep_norm_m=float(s[3] / n),
        ea_deg=float(s[4] / n * RAD2DEG),
        msi=float(s[5] / (n * u.shape[1])),
        rmse=Rmse(*(float(x) for x in rm[:3]), *(float(x) * RAD2DEG for x in rm[3:])),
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
