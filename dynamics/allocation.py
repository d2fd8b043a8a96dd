"""Rotor allocation (SPEC section 3): the one owner of F, M, A and their inverses.

``f_B = F u`` and ``tau_B = M u`` with ``u_i = |w_i| w_i`` [Hz^2] and

* ``F = [c_f z_P1 ... c_f z_Pn]``,
* ``M = [c_f p_Pi x z_Pi + c_tau_i z_Pi]_i``,
* ``A = [F; M]``.

The hierarchical controller also needs ``F_bar`` (a basis of ker F), the generalized right
pseudo-inverse ``M_K^+ = K M^T (M K M^T)^-1`` with ``K = F_bar F_bar^T`` (so that
``F M_K^+ = 0`` and ``M M_K^+ = I``) and ``u_bar(d*) = A^+ [d*; 0]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.model import UnderActuatedError, VehicleModel

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

RANK_TOL = 1e-9



def null_space(A: Vec) -> Vec:
    """An orthonormal basis of ker ``A`` (columns), by SVD: scipy.linalg.null_space's rule
    (singular values above ``eps * max(shape) * s_max`` count) in numpy, which every process
    has loaded, where scipy.linalg would cost each process start 0.2-0.3 s."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    _, s, vh = np.linalg.svd(A, full_matrices=True)
    tol = (s.max() if s.size else 0.0) * np.finfo(float).eps * max(A.shape)
    return vh[int(np.sum(s > tol)) :].T.conj()

def force_matrix(vehicle: VehicleModel) -> Vec:
    """``F`` (3 x n): body force per unit rotor command [N/Hz^2]."""
    return np.column_stack([r.thrust_coeff_n_per_hz2 * r.axis for r in vehicle.rotors])


def moment_matrix(vehicle: VehicleModel) -> Vec:
    """``M`` (3 x n): body moment about the origin per unit rotor command [N m/Hz^2]."""
    cols = [
        r.thrust_coeff_n_per_hz2 * np.cross(r.position_m, r.axis)
        + r.torque_coeff_nm_per_hz2 * r.axis
        for r in vehicle.rotors
    ]
    return np.column_stack(cols)


def _rank(a: Vec) -> int:
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, float(s[0]) if s.size else 1.0)))


@dataclass(frozen=True, eq=False)
class ActuationReport:
    """Ranks that decide whether a rotor geometry is fully actuated."""

    rank_F: int
    rank_M: int
    rank_A: int
    rank_M_Fbar: int
    cond_A: float

    def failures(self) -> list[str]:
        out = []
        if self.rank_A < 6:
            out.append(f"rank [F; M] = {self.rank_A} < 6")
        if self.rank_M_Fbar < 3:
            out.append(f"rank(M F_bar) = {self.rank_M_Fbar} < 3")
        return out


def actuation_report(vehicle: VehicleModel) -> ActuationReport:
    """Ranks of F, M, [F; M] and M F_bar, and cond([F; M])."""
    F, M = force_matrix(vehicle), moment_matrix(vehicle)
    A = np.vstack([F, M])
    Fbar = null_space(F)
    rank_mfb = _rank(M @ Fbar) if Fbar.size else 0
    s = np.linalg.svd(A, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 and A.shape[1] >= 6 else float("inf")
    return ActuationReport(_rank(F), _rank(M), _rank(A), rank_mfb, cond)


def check_full_actuation(vehicle: VehicleModel) -> ActuationReport:
    """Raise :class:`~dynamics.model.UnderActuatedError` naming the failed conditions."""
    report = actuation_report(vehicle)
    failed = report.failures()
    if failed:
        raise UnderActuatedError(
            f"{vehicle.source}: under-actuated vehicle ({vehicle.n_rotors} rotors): "
            + " and ".join(failed)
            + "; a fully-actuated vehicle needs rank [F; M] = 6 and rank(M F_bar) = 3 "
            "(tilt the rotors so their axes are not all parallel)"
        )
    return report


class Allocation:
    """Allocation matrices of one vehicle, computed once.

    Attributes
    ----------
    F, M, A : ndarray
        Force (3 x n), moment (3 x n) and stacked (6 x n) input matrices.
    A_pinv : ndarray (n x 6)
        ``A^+`` (``A^-1`` for six rotors): rotor commands of a body wrench.
    F_bar : ndarray (n x (n-3))
        Orthonormal basis of ker F.
    K : ndarray (n x n)
        ``F_bar F_bar^T``, the weight of the generalized pseudo-inverse.
    M_K_pinv : ndarray (n x 3)
        ``K M^T (M K M^T)^-1``.
    """

    def __init__(self, vehicle: VehicleModel) -> None:
        self.report = check_full_actuation(vehicle)
        self.vehicle = vehicle
        self.n = vehicle.n_rotors
        self.F = force_matrix(vehicle)
        self.M = moment_matrix(vehicle)
        self.A = np.vstack([self.F, self.M])
        self.A_pinv = np.linalg.pinv(self.A)
        self.F_bar = null_space(self.F)
        self.K = self.F_bar @ self.F_bar.T
        MK = self.M @ self.K
        self.M_K_pinv = self.K @ self.M.T @ np.linalg.inv(MK @ self.M.T)
        # u_bar(d*) = A^+ [d*; 0] is linear in d*: keep the first three columns.
        self._ubar_map = self.A_pinv[:, :3].copy()

    def wrench_to_u(self, f_B: Vec, tau_B: Vec) -> Vec:
        """Rotor commands ``u`` [Hz^2] that produce body force ``f_B`` [N] and moment [N m]."""
        return self.A_pinv[:, :3] @ f_B + self.A_pinv[:, 3:] @ tau_B

    def u_to_wrench(self, u: Vec) -> tuple[Vec, Vec]:
        """Body force [N] and moment [N m] of rotor commands ``u`` [Hz^2]."""
        return self.F @ u, self.M @ u

    def u_bar(self, d_star: Vec) -> Vec:
        """``u_bar`` with ``M u_bar = 0`` and ``F u_bar = d*``."""
        return self._ubar_map @ d_star

    def hover_u(self, mass_kg: float, g_m_s2: float) -> Vec:
        """Rotor commands [Hz^2] holding the vehicle level against gravity."""
        return self.wrench_to_u(np.array([0.0, 0.0, mass_kg * g_m_s2]), np.zeros(3))


class BoundedAllocation:
    """Rotor commands inside ``0 <= u <= u_max`` for a demanded body wrench, by priority.

    A command already inside the box is returned unchanged, so a controller that never
    saturates flies exactly as without this.  Otherwise, with ``u_f = A^+ [f; 0]`` and
    ``u_tau = A^+ [0; tau]``, the command is ``u = s u_f + r u_tau`` with

    1. ``r`` (the share of the torque kept) as large as possible in ``[0, 1]`` such that some
       ``s`` in ``[0, 1]`` keeps ``u`` in the box: the torque, i.e. attitude authority, first;
       its direction is always kept;
    2. then ``s`` (the share of the force kept) as large as possible: the collective force
       second, its direction kept and only its size reduced.

    ``u = 0`` is always inside the box, so a solution always exists.  For a fixed ``r`` the
    admissible ``s`` form an interval (one linear inequality pair per rotor), and the
    admissible ``r`` form an interval ``[0, r_max]`` (the admissible ``(s, r)`` are a convex
    polygon holding the origin), found by bisection to 2^-40 (a compiled kernel,
    :func:`dynamics.kernels.priority_shares`).  The box holds exactly: the result is clipped to
    it after round-off.
    """

    def __init__(self, allocation: Allocation, u_max_hz2: Vec) -> None:
        self.alloc = allocation
        self.u_max = np.asarray(u_max_hz2, dtype=float).copy()
        if self.u_max.shape != (allocation.n,) or not np.all(self.u_max > 0):
            raise ValueError(
                f"u_max_hz2 must hold {allocation.n} positive bounds, got {u_max_hz2!r}"
            )
        self.u_min = np.zeros(allocation.n)
        self.A_f = np.ascontiguousarray(allocation.A_pinv[:, :3])  # force columns of A^+
        self.A_tau = np.ascontiguousarray(allocation.A_pinv[:, 3:])  # torque columns
        self.saturations = 0
        self.last_shares = (1.0, 1.0)  # (s, r) of the last call

    def inside(self, u: Vec) -> bool:
        return bool(np.all(u >= self.u_min) and np.all(u <= self.u_max))

    def bound(self, u: Vec, f_B: Vec, tau_B: Vec) -> Vec:
        """``u`` itself when inside the box, else the bounded command of ``(f_B, tau_B)``
        (the compiled kernel :func:`dynamics.kernels.bounded_command`, which the controllers'
        kernels call too)."""
        from dynamics.kernels import bounded_command

        u = np.asarray(u, dtype=float)
        out, saturated, s, r = bounded_command(
            u, np.asarray(f_B, dtype=float), np.asarray(tau_B, dtype=float), self.A_f,
            self.A_tau, self.u_max,
        )  # fmt: skip
        self.last_shares = (s, r)
        if not saturated:
            return u
        self.saturations += 1
        return out


def shared_allocation(vehicle: VehicleModel, allocation: Allocation | None) -> Allocation:
    """``allocation`` when it was built for ``vehicle`` (the one shared by a plant and its
    controllers), else a new one; an allocation of another vehicle is refused."""
    if allocation is None:
        return Allocation(vehicle)
    if allocation.vehicle is not vehicle:
        raise ValueError(
            f"the allocation given was built for {allocation.vehicle.source}, not for this "
            f"vehicle ({vehicle.source}): pass the allocation of the same VehicleModel"
        )
    return allocation


def u_to_speed_hz(u_hz2: Vec) -> Vec:
    """Signed rotor speed ``w = sign(u) sqrt(|u|)`` [rev/s] of ``u = |w| w``."""
    return np.sign(u_hz2) * np.sqrt(np.abs(u_hz2))


def speed_to_u_hz2(w_hz: Vec) -> Vec:
    """``u = |w| w`` [Hz^2]."""
    return np.abs(w_hz) * w_hz
