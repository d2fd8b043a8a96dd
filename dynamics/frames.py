"""Every convention change of the project lives here.

Conventions
-----------
* Internal world frame ``W``: ENU, z up, gravity ``-g e3``.  Body frame ``B``: FLU.
* Controller-facing quaternions are Hamilton, scalar first ``[w, x, y, z]``, body -> world.
* Pinocchio's free-flyer configuration is ``[x, y, z, qx, qy, qz, qw]`` (scalar last).
* MAVLink uses world NED and body FRD.

The world ENU -> NED map and the body FLU -> FRD map are both their own inverses, so every
conversion below is an involution; the round-trip tests rely on it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

_SQRT1_2 = math.sqrt(0.5)


# --- small linear algebra -------------------------------------------------------------------


def skew(v: Vec) -> Vec:
    """Skew-symmetric matrix ``[v]x`` such that ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def vee(S: Vec) -> Vec:
    """Inverse of :func:`skew` (uses the antisymmetric part of ``S``)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def cross(a: Vec, b: Vec) -> Vec:
    """Cross product of two 3-vectors (much faster than ``np.cross`` on single vectors)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(a: Vec) -> float:
    """Euclidean norm of a short vector (cheaper than ``np.linalg.norm`` per call)."""
    return math.sqrt(float(a @ a))


# --- quaternions, Hamilton, scalar first --------------------------------------------------


def quat_mul(p: Vec, q: Vec) -> Vec:
    """Hamilton product ``p * q`` of two ``[w, x, y, z]`` quaternions."""
    pw, px, py, pz = p.tolist() if isinstance(p, np.ndarray) else p
    qw, qx, qy, qz = q.tolist() if isinstance(q, np.ndarray) else q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_conj(q: Vec) -> Vec:
    """Conjugate (the inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: Vec) -> Vec:
    """Unit quaternion along ``q``; raises on a zero or non-finite input."""
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalise quaternion {q!r}")
    return np.asarray(q, dtype=float) / n


def quat_shortest(q: Vec) -> Vec:
    """The representative of ``q`` with a non-negative scalar part (shortest rotation)."""
    return -q if q[0] < 0.0 else q


def quat_to_rot(q: Vec) -> Vec:
    """Rotation matrix of a unit ``[w, x, y, z]`` quaternion."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return np.array(
        [
            1 - 2 * (yy + zz),
            2 * (xy - wz),
            2 * (xz + wy),
            2 * (xy + wz),
            1 - 2 * (xx + zz),
            2 * (yz - wx),
            2 * (xz - wy),
            2 * (yz + wx),
            1 - 2 * (xx + yy),
        ]
    ).reshape(3, 3)


def rot_to_quat(R: Vec) -> Vec:
    """Unit ``[w, x, y, z]`` quaternion (scalar part >= 0) of a rotation matrix."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_shortest(quat_normalize(np.array(q)))


def quat_from_axis_angle(axis: Vec, angle_rad: float) -> Vec:
    """Quaternion of a rotation of ``angle_rad`` about the unit ``axis``."""
    h = 0.5 * angle_rad
    a = np.asarray(axis, dtype=float)
    return np.concatenate(([math.cos(h)], math.sin(h) * a))


def quat_angle_rad(q: Vec, q_ref: Vec) -> float:
    """Riemannian distance ``2 arccos(|q·q_ref|)`` in rad (handles the double cover)."""
    c = abs(float(np.dot(q, q_ref)))
    return 2.0 * math.acos(min(1.0, c))


# --- Euler angles ZYX (roll phi, pitch theta, yaw psi); R = Rz(psi) Ry(theta) Rx(phi) --------


def rot_from_euler_zyx(rpy_rad: Vec) -> Vec:
    """``R = Rz(psi) Ry(theta) Rx(phi)`` for ``rpy_rad = [phi, theta, psi]``."""
    cr, sr = math.cos(rpy_rad[0]), math.sin(rpy_rad[0])
    cp, sp = math.cos(rpy_rad[1]), math.sin(rpy_rad[1])
    cy, sy = math.cos(rpy_rad[2]), math.sin(rpy_rad[2])
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_zyx_from_rot(R: Vec) -> Vec:
    """``[phi, theta, psi]`` in rad of a rotation matrix (theta in [-pi/2, pi/2])."""
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    phi = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    return np.array([phi, theta, psi])


def quat_from_euler_zyx(rpy_rad: Vec) -> Vec:
    """``[w, x, y, z]`` quaternion of ZYX Euler angles."""
    hr, hp, hy = 0.5 * rpy_rad[0], 0.5 * rpy_rad[1], 0.5 * rpy_rad[2]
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


def euler_zyx_from_quat(q: Vec) -> Vec:
    """ZYX Euler angles in rad of a ``[w, x, y, z]`` quaternion."""
    return euler_zyx_from_rot(quat_to_rot(q))


def euler_zyx_from_quats(q: Vec) -> Vec:
    """Row-wise ZYX Euler angles (N, 3) of ``[w, x, y, z]`` quaternions (N, 4), vectorised."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    phi = np.arctan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    theta = -np.arcsin(np.clip(2 * (x * z - w * y), -1.0, 1.0))
    psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    return np.column_stack([phi, theta, psi])


def euler_rate_matrix(rpy_rad: Vec) -> Vec:
    """``T(delta)`` of thesis eq. 3.10: ``d(delta)/dt = T(delta) w_B`` for ZYX angles."""
    sr, cr = math.sin(rpy_rad[0]), math.cos(rpy_rad[0])
    tp, cp = math.tan(rpy_rad[1]), math.cos(rpy_rad[1])
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def wrap_angle_rad(a: float | Vec) -> float | Vec:
    """Wrap to ``(-pi, pi]``."""
    w = np.mod(np.asarray(a) + math.pi, 2.0 * math.pi) - math.pi
    w = np.where(w == -math.pi, math.pi, w)
    return float(w) if np.ndim(w) == 0 else w


# --- storage orders -------------------------------------------------------------------------


def wxyz_to_xyzw(q: Vec) -> Vec:
    """Scalar-first to scalar-last (Pinocchio, SciPy)."""
    return np.array([q[1], q[2], q[3], q[0]])


def xyzw_to_wxyz(q: Vec) -> Vec:
    """Scalar-last (Pinocchio, SciPy) to scalar-first."""
    return np.array([q[3], q[0], q[1], q[2]])


# --- ENU/FLU <-> NED/FRD --------------------------------------------------------------------


def enu_to_ned(v_enu: Vec) -> Vec:
    """World vector ENU -> NED: ``(x, y, z)_NED = (y, x, -z)_ENU``. Its own inverse."""
    return np.array([v_enu[1], v_enu[0], -v_enu[2]])


ned_to_enu = enu_to_ned


def flu_to_frd(v_flu: Vec) -> Vec:
    """Body vector FLU -> FRD: ``(x, y, z)_FRD = (x, -y, -z)_FLU``. Its own inverse."""
    return np.array([v_flu[0], -v_flu[1], -v_flu[2]])


frd_to_flu = flu_to_frd


def q_enu_flu_to_ned_frd(q: Vec) -> Vec:
    """Body->world quaternion ENU/FLU -> NED/FRD (SPEC section 2); the same formula inverts.

    ``q_NED_FRD = (1/sqrt 2) (w + z, x + y, x - y, w - z)``.  The result is returned with a
    non-negative scalar part, which represents the same rotation.
    """
    w, x, y, z = q
    out = _SQRT1_2 * np.array([w + z, x + y, x - y, w - z])
    return out


q_ned_frd_to_enu_flu = q_enu_flu_to_ned_frd


def yaw_enu_to_ned_rad(yaw_enu_rad: float) -> float:
    """``psi_NED = pi/2 - psi_ENU``, wrapped to ``(-pi, pi]``. Its own inverse."""
    return float(wrap_angle_rad(0.5 * math.pi - yaw_enu_rad))


yaw_ned_to_enu_rad = yaw_enu_to_ned_rad


def spin_sign_flu_to_frd(spin_sign_about_z_b: int) -> int:
    """Sign of a rotor's spin about the body z axis, FLU -> FRD. Its own inverse.

    A rotor spinning counter-clockwise about FLU's +z (up) spins clockwise about FRD's +z
    (down): mirroring the body frame swaps the handedness that motor tables quote.
    """
    if spin_sign_about_z_b not in (-1, 1):
        raise ValueError(f"spin sign must be +1 or -1, got {spin_sign_about_z_b!r}")
    return -spin_sign_about_z_b
