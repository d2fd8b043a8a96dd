"""Fixed-step integrators on SE(3) x R^6 built on ``pin.integrate``.

``rk4`` is a fourth-order Runge-Kutta-Munthe-Kaas scheme: the stages live in the tangent
space at the step's start, ``q_i = q0 (+) Theta_i``, with the two Lie-bracket corrections
that make it fourth order on SE(3) (H. Munthe-Kaas, "High order Runge-Kutta methods on
manifolds", Appl. Numer. Math. 29, 1999).  Without them a tangent-space RK4 is only second
order on the rotation and the world-frame angular momentum of a tumbling body drifts
thousands of times faster (a test measures both).

``semi_implicit`` is symplectic Euler: ``v+ = v + dt a(q, v)``, ``q+ = q (+) dt v+``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

AccelerationFn = Callable[[Vec, Vec], Vec]
IntegrateFn = Callable[[Vec, Vec], Vec]

INTEGRATORS = ("rk4", "semi_implicit")


def se3_bracket(a: Vec, b: Vec) -> Vec:
    """Lie bracket ``[a, b]`` of two body twists ``[v, w]`` (Pinocchio's ``Motion.cross``)."""
    return np.array(_bracket(a.tolist(), b.tolist()))


def _bracket(a: list[float], b: list[float]) -> list[float]:
    av0, av1, av2, aw0, aw1, aw2 = a
    bv0, bv1, bv2, bw0, bw1, bw2 = b
    return [
        aw1 * bv2 - aw2 * bv1 + av1 * bw2 - av2 * bw1,
        aw2 * bv0 - aw0 * bv2 + av2 * bw0 - av0 * bw2,
        aw0 * bv1 - aw1 * bv0 + av0 * bw1 - av1 * bw0,
        aw1 * bw2 - aw2 * bw1,
        aw2 * bw0 - aw0 * bw2,
        aw0 * bw1 - aw1 * bw0,
    ]


def rk4_step(
    q: Vec, v: Vec, dt: float, accel: AccelerationFn, integrate: IntegrateFn
) -> tuple[Vec, Vec]:
    """One RKMK4 step of ``(q, v)`` by ``dt`` [s] (Munthe-Kaas' two-commutator form).

    With ``F_i = dt v_i`` the stage configurations are ``q (+) F1/2``,
    ``q (+) (F2/2 + [F1, F2]/8)``, ``q (+) F3`` and the step is
    ``q (+) ((F1 + 2 F2 + 2 F3 + F4)/6 + [F1, F4]/12)``; the signs are those of the
    body-frame (right-trivialised) form ``dM/dt = M v``.  Small-vector arithmetic is done on
    Python floats: on 6-vectors it is about twice as fast as NumPy.
    """
    h = 0.5 * dt
    v1 = v.tolist()
    a1 = accel(q, v).tolist()
    v2 = [x + h * y for x, y in zip(v1, a1)]
    a2 = accel(integrate(q, np.array([h * x for x in v1])), np.array(v2)).tolist()
    v3 = [x + h * y for x, y in zip(v1, a2)]
    c = dt * dt / 8.0
    b12 = _bracket(v1, v2)
    t3 = np.array([h * x + c * y for x, y in zip(v2, b12)])
    a3 = accel(integrate(q, t3), np.array(v3)).tolist()
    v4 = [x + dt * y for x, y in zip(v1, a3)]
    a4 = accel(integrate(q, np.array([dt * x for x in v3])), np.array(v4)).tolist()
    s = dt / 6.0
    c = dt * dt / 12.0
    b14 = _bracket(v1, v4)
    tangent = [
        s * (x1 + 2.0 * (x2 + x3) + x4) + c * y for x1, x2, x3, x4, y in zip(v1, v2, v3, v4, b14)
    ]
    v_next = [x + s * (y1 + 2.0 * (y2 + y3) + y4) for x, y1, y2, y3, y4 in zip(v1, a1, a2, a3, a4)]
    return integrate(q, np.array(tangent)), np.array(v_next)


def semi_implicit_step(
    q: Vec, v: Vec, dt: float, accel: AccelerationFn, integrate: IntegrateFn
) -> tuple[Vec, Vec]:
    """One symplectic-Euler step of ``(q, v)`` by ``dt`` [s]."""
    v_next = v + dt * accel(q, v)
    return integrate(q, dt * v_next), v_next


def stepper(name: str) -> Callable[[Vec, Vec, float, AccelerationFn, IntegrateFn], tuple[Vec, Vec]]:
    """The step function called ``name`` (one of :data:`INTEGRATORS`)."""
    if name == "rk4":
        return rk4_step
    if name == "semi_implicit":
        return semi_implicit_step
    raise ValueError(f"unknown integrator {name!r}; choose one of {INTEGRATORS}")
