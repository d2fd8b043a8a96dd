"""What a multirotor can still do when rotors stop: static hover on the rotors that are left.

Michieletto, Ryll and Franchi (ICRA 2017; IEEE T-RO 34(3), 2018) give the condition for rotors
that only push: the vehicle can hover still on the remaining rotors when their moment matrix M
has full rank and its null space holds a command with every rotor turning, u > 0, whose force
F u is not zero; it then hovers with its body turned so that F u points up, and every rotor
keeps room to change its thrust both ways, which the moments need (a command with a rotor at
zero balances, but cannot be steered).  The condition is decided here by a linear programme:
the largest t with M u = 0, t <= u_i <= u_max_i (:func:`interior_command`).  With bounded rotors
(0 <= u <= u_max) the question is how large that force can be: the set
``{F u : M u = 0, 0 <= u <= u_max}`` is a convex polytope, the image of the feasible command
polytope, and its largest force is at one of its vertices, which are images of the command
polytope's vertices.  Those are enumerated here exactly (a vertex has at least ``m - r`` of
its ``m`` coordinates at a bound, ``r = rank M``; the others solve ``M u = 0``).  The largest
force over the weight is the static thrust margin: >= 1, the vehicle hovers; its direction in
the body is the attitude it hovers at.

Pure functions of the vehicle's F and M (:mod:`dynamics.allocation`) and rotor limits; the
command line is ``flightstack inspect --rotor-loss``.  A linear programme in SciPy/HiGHS
(:func:`max_force_along`) is the independent cross-check the tests hold this to.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import null_space
from dynamics.model import VehicleModel

Vec = NDArray[Any]
RANK_TOL = 1e-9
FEAS_TOL = 1e-9  # of u_max, for a vertex's coordinates inside the box


def _rank(a: Vec) -> int:
    if a.size == 0:
        return 0
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, float(s[0]))))


@dataclass(frozen=True, eq=False)
class StaticHover:
    """The largest force the rotors can give with no moment, and the command that gives it."""

    force_n: float  # its magnitude
    direction_B: Vec  # unit, in the body frame (zero vector when there is none)
    u_hz2: Vec  # the command (the remaining rotors')


def max_static_force(F: Vec, M: Vec, u_max: Vec) -> StaticHover:
    """The largest ``|F u|`` with ``M u = 0`` and ``0 <= u <= u_max``, by vertex enumeration."""
    m = F.shape[1]
    # the independent rows of M (a rank-deficient M constrains less)
    U, s, _ = np.linalg.svd(M) if M.size else (np.zeros((0, 0)), np.zeros(0), None)
    r = int(np.sum(s > RANK_TOL * max(1.0, float(s[0]) if s.size else 1.0)))
    Mr = U[:, :r].T @ M if r else np.zeros((0, m))
    best = StaticHover(0.0, np.zeros(3), np.zeros(m))
    for free in itertools.combinations(range(m), r):
        fixed = [i for i in range(m) if i not in free]
        A = Mr[:, list(free)]
        if r and abs(np.linalg.det(A)) < 1e-12 * max(1.0, float(np.abs(A).max()) ** r):
            continue
        for bounds in itertools.product((0, 1), repeat=len(fixed)):
            u = np.zeros(m)
            u[fixed] = np.array(bounds, dtype=float) * u_max[fixed]
            if r:
                u[list(free)] = np.linalg.solve(A, -Mr[:, fixed] @ u[fixed])
            tol = FEAS_TOL * u_max
            if np.any(u < -tol) or np.any(u > u_max + tol):
                continue
            u = np.clip(u, 0.0, u_max)
            f = F @ u
            n = float(np.linalg.norm(f))
            if n > best.force_n:
                best = StaticHover(n, f / n, u)
    return best


def interior_command(F: Vec, M: Vec, u_max: Vec) -> tuple[float, Vec]:
    """The command with no moment whose smallest rotor command is largest (SciPy's HiGHS):
    ``max t`` with ``M u = 0``, ``t <= u_i <= u_max_i``; returns (t over the smallest
    u_max, u).  Positive: every rotor can turn while the moments balance (the papers' u > 0)."""
    m = F.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1.0  # maximise t
    a_ub = np.hstack([-np.eye(m), np.ones((m, 1))])  # t - u_i <= 0
    a_eq = np.hstack([M, np.zeros((M.shape[0], 1))])
    bounds = [(0.0, float(x)) for x in u_max] + [(0.0, float(u_max.min()))]
    import scipy.optimize  # here: its import costs a process start 0.3 s

    res = scipy.optimize.linprog(
        c, A_ub=a_ub, b_ub=np.zeros(m), A_eq=a_eq, b_eq=np.zeros(M.shape[0]), bounds=bounds,
        method="highs",
    )  # fmt: skip
    if res.status != 0:
        raise RuntimeError(f"linprog failed: {res.message}")
    return float(res.x[-1] / u_max.min()), np.asarray(res.x[:m])


def max_force_along(F: Vec, M: Vec, u_max: Vec, d: Vec) -> float:
    """The largest ``d·F u`` with ``M u = 0``, ``0 <= u <= u_max`` (SciPy's HiGHS): the
    polytope's support function, an independent check of :func:`max_static_force`."""
    import scipy.optimize  # here: its import costs a process start 0.3 s

    res = scipy.optimize.linprog(
        -(d @ F), A_eq=M, b_eq=np.zeros(M.shape[0]), bounds=list(zip(np.zeros_like(u_max), u_max)),
        method="highs",
    )  # fmt: skip
    if res.status != 0:
        raise RuntimeError(f"linprog failed: {res.message}")
    return float(-res.fun)


@dataclass(frozen=True, eq=False)
class LossCase:
    """One set of lost rotors and what the others can do."""

    lost: tuple[int, ...]  # rotor indices (0-based)
    rank_M: int  # of the remaining rotors' moment matrix
    rank_A: int  # of their whole wrench matrix [F; M]
    hoverable_unbounded: bool  # the papers' condition (rank M = 3, some u > 0 in ker M, F u != 0)
    interior: float  # the least rotor share of the most even such command (0: none)
    margin: float  # largest static force over the weight, within the rotor limits
    hover: StaticHover
    lost_wrench: Vec  # (6 - rank_A) x 6: unit wrench directions [f; m] they cannot make

    @property
    def hoverable(self) -> bool:
        return self.hoverable_unbounded and self.margin >= 1.0

    @property
    def tilt_deg(self) -> float:
        """The angle between the body z axis and the up direction it hovers with."""
        d = self.hover.direction_B
        return math.degrees(math.acos(max(-1.0, min(1.0, float(d[2]))))) if d.any() else math.nan

    @property
    def tilt_azimuth_deg(self) -> float:
        """Towards which body direction the force leans (atan2(y, x) of it, degrees)."""
        d = self.hover.direction_B
        return math.degrees(math.atan2(float(d[1]), float(d[0]))) if d.any() else math.nan

    def hover_u(self, weight_n: float) -> Vec | None:
        """The remaining rotors' command that hovers (the largest force's, scaled)."""
        if not self.hoverable:
            return None
        return self.hover.u_hz2 * (weight_n / self.hover.force_n)


def analyse_loss(F: Vec, M: Vec, u_max: Vec, weight_n: float, lost: tuple[int, ...]) -> LossCase:
    """What the rotors left after ``lost`` can do (module docstring)."""
    keep = [i for i in range(F.shape[1]) if i not in lost]
    Fk, Mk, uk = F[:, keep], M[:, keep], u_max[keep]
    A = np.vstack([Fk, Mk])
    rank_a = _rank(A)
    left = null_space(A.T).T if rank_a < 6 else np.zeros((0, 6))
    hover = max_static_force(Fk, Mk, uk)
    rank_m = _rank(Mk)
    t, u_in = interior_command(Fk, Mk, uk)
    scale = float(np.abs(Fk).max() * uk.max())
    ok = rank_m == 3 and t > 1e-9 and float(np.linalg.norm(Fk @ u_in)) > 1e-9 * scale
    return LossCase(lost, rank_m, rank_a, bool(ok), t if ok else 0.0,
                    hover.force_n / weight_n, hover, left)  # fmt: skip


def rotor_loss_table(
    vehicle: VehicleModel, max_lost: int = 2, g_m_s2: float = 9.80665
) -> list[LossCase]:
    """Every single rotor lost, then every pair (up to ``max_lost``), in index order; the
    first row loses none (the vehicle as it is)."""
    from dynamics.allocation import force_matrix, moment_matrix

    F, M = force_matrix(vehicle), moment_matrix(vehicle)
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors], dtype=float)
    weight = vehicle.mass_kg * g_m_s2
    out = [analyse_loss(F, M, u_max, weight, ())]
    for k in range(1, max_lost + 1):
        for lost in itertools.combinations(range(vehicle.n_rotors), k):
            out.append(analyse_loss(F, M, u_max, weight, lost))
    return out
