"""Flying on after a rotor is lost: the cascade of Michieletto, Ryll and Franchi (ICRA 2017) for
a statically hoverable vehicle, on the rotors left.

Why the thesis' laws cannot fly on: with five rotors ``rank(M F_bar) = 2`` (the HC's moments in
ker F are gone), and the GC and FC track a full pose the five cannot hold.  What the five can
do (:mod:`dynamics.rotor_loss`): give a force with no moment along one body direction ``d_B``
(the largest such force's; for HR01 13.2° off the body z axis, the rotor opposite the lost one
at zero).  The vehicle is then flown like a multirotor whose thrust axis is ``d_B``:

1. position: ``f_W = m (a_r - K_p e_p - K_v e_v - K_i int e_p + g e3)`` (the GC's position law,
   :func:`~flightstack.control.kernels.gc_wrench`, with this module's gains);
2. attitude: the one that turns ``d_B`` along ``f_W`` (tilted at most ``max_tilt_deg`` from up)
   with the **yaw given up**: the heading about ``f_W`` is the one the vehicle has, so no yaw
   error is ever asked for, and the yaw moment is allocated with a small weight (tried: asking
   for a heading, the yaw moment takes the rotors to their bounds and the vehicle drifts; with
   yaw given up it holds within 0.16 m after any single loss, `tests/unit/test_rotor_loss_flight.py`);
3. the geometric attitude law on that attitude (``gc_wrench``: ``tau = J v_R + w x J w``);
4. the rotors left: thrust ``T = f_W . (R d_B)`` along ``d_B``, no force across it, the
   moments; met by bounded weighted least squares over ``0 <= u <= u_max`` (SciPy's
   ``lsq_linear``), the moments weighted ``moment_weight`` times the thrust, the yaw moment
   ``yaw_weight`` times that, the cross force as the thrust.

On PX4's path (``--setpoint attitude``) PX4's rate loop and its five-rotor allocation stand
between steps 3 and 4: the stack sends the attitude of step 2, and two things more, since
CA_METHOD 0 (pseudo-inverse, outputs clipped) realises only what five rotors can give.

* The force is ``T d_B`` (``f_B_sp``), a force the rotors give with no moment at all, rather
  than step 4's ``F u``, whose moments PX4 does not ask for: [0; F u] lies outside what
  the five give, PX4's pseudo-inverse spreads the difference and a rotor near zero (the one
  opposite the lost one) is clipped, which adds thrust.
* The yaw is given up on PX4's side too: ``yaw_keep`` (0.9) of the vehicle's own yaw rate is
  sent as PX4's yaw feed-forward (``yaw_rate_W``; PX4 v1.14's ``yaw_sp_move_rate``, from
  SET_ATTITUDE_TARGET's ``body_yaw_rate``), so that PX4's yaw loop slows a spin gently
  instead of stopping it with yaw torque that five rotors give only by clipping.  Without
  either, rotor 2 lost mid-circle climbed 1.2 m with the stack asking 12 N less than the
  weight (PX4's yaw integrator wound up against a 0.7 rad/s spin); with both it holds
  within 0.09 m (``bench/rotor_loss_table.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import force_matrix, moment_matrix, null_space
from dynamics.frames import quat_to_rot, rot_to_quat
from dynamics.rigid_body import STANDARD_GRAVITY_M_S2
from dynamics.rotor_loss import analyse_loss
from dynamics.state import State
from dynamics.vehicle import VehicleModel
from flightstack.control.kernels import gc_wrench
from flightstack.reference import Reference

Vec = NDArray[Any]


@dataclass(frozen=True)
class LossGains:
    """Gains of the cascade: position (natural frequency, damping, integral), attitude
    (natural frequency, damping) and the allocation's weights."""

    w_p: float = 1.5  # [rad/s]
    zeta_p: float = 0.9
    k_i: float = 0.2  # [1/s^3]
    w_a: float = 15.0  # [rad/s]: ten times the position loop
    zeta_a: float = 0.8
    moment_weight: float = 10.0  # [1/(N m)] against the thrust's 1/(m g)
    cross_weight: float = 1.0  # the force across the thrust axis, against the thrust
    yaw_weight: float = 0.01  # the yaw moment's share of moment_weight at no yaw rate ...
    yaw_rate_weight: float = 0.005  # ... and its growth per rad/s of yaw rate ...
    yaw_rate_free: float = 3.0  # ... above this yaw rate [rad/s] (a spin is stopped, not a turn)
    yaw_keep: float = 0.9  # PX4's path: the share of the yaw rate fed forward (see below)
    max_tilt_deg: float = 35.0  # of the thrust axis from up
    # the thrust axis: "middle" of the zero-moment force directions, or "max-force" (the
    # largest force's, where a rotor sits at zero)
    direction: str = "middle"

    def matrix(self) -> Vec:
        """The (6, 3) gain rows of :func:`gc_wrench` (k_p1, k_p2, k_p3, k_r1, k_r2, k_r3)."""
        rows = (self.w_p**2, 2 * self.zeta_p * self.w_p, self.k_i,
                self.w_a**2, 2 * self.zeta_a * self.w_a, 0.0)  # fmt: skip
        return np.array([[r] * 3 for r in rows], dtype=float)


def wedge_middle(F: Vec, M: Vec, samples: int = 7200) -> Vec:
    """The body direction in the middle of the forces the rotors of ``F``, ``M`` give with no
    moment and every command positive: ker M is scanned around its unit circle (one
    direction when ker M is a line); the middle of the feasible arc's forces, normalised."""
    N = null_space(M)
    if N.shape[1] == 1:
        u = N[:, 0] if N[:, 0].sum() > 0 else -N[:, 0]
        f = F @ u
        return f / np.linalg.norm(f)
    if N.shape[1] != 2:
        raise ValueError(f"ker M has dimension {N.shape[1]}: only one or two are handled")
    th = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    U = N @ np.vstack([np.cos(th), np.sin(th)])  # (n, samples)
    ok = np.all(U >= -1e-12, axis=0)
    if not ok.any():
        raise ValueError("no command with every rotor positive makes zero moment")
    idx = np.flatnonzero(ok)
    if ok[0] and ok[-1] and not ok.all():  # the arc wraps around theta = 0
        idx = np.concatenate(
            [idx[idx >= np.flatnonzero(~ok)[-1]], idx[idx < np.flatnonzero(~ok)[0]]]
        )
    mid = idx[len(idx) // 2]
    f = F @ U[:, mid]
    return f / np.linalg.norm(f)


def _align(a: Vec, b: Vec) -> Vec:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K * ((1.0 - c) / s**2)


class RotorLossController:
    """The cascade above, for ``vehicle`` without the rotors ``lost`` (0-based)."""

    def __init__(
        self,
        vehicle: VehicleModel,
        lost: tuple[int, ...],
        dt_s: float,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
        gains: LossGains | None = None,
    ) -> None:
        self.name = "loss"
        self.dt_s = dt_s
        self.gains = gains or LossGains()
        self.m, self.g = float(vehicle.mass_kg), float(g_m_s2)
        self.J = np.array(vehicle.inertia_kg_m2, dtype=float)
        F, M = force_matrix(vehicle), moment_matrix(vehicle)
        u_max = np.array([r.max_u_hz2 for r in vehicle.rotors], dtype=float)
        case = analyse_loss(F, M, u_max, self.m * self.g, tuple(lost))
        if not case.hoverable:
            names = ", ".join(str(i + 1) for i in lost)
            raise ValueError(
                f"without rotor {names} the vehicle cannot hover (thrust margin "
                f"{case.margin:.2f}): there is nothing to fly on"
            )
        self.lost = tuple(lost)
        self.keep = [i for i in range(vehicle.n_rotors) if i not in self.lost]
        self.n = vehicle.n_rotors
        self.d_B = (
            wedge_middle(F[:, self.keep], M[:, self.keep])
            if self.gains.direction == "middle"
            else case.hover.direction_B
        )
        self.tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, float(self.d_B[2])))))
        self.R_BV = _align(np.array([0.0, 0.0, 1.0]), self.d_B)  # the thrust frame's z -> d_B
        e1 = np.cross(self.d_B, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(self.d_B, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        basis = np.vstack([self.d_B, e1, np.cross(self.d_B, e1)])  # thrust, then across it
        g_ = self.gains
        weights = np.array([1.0, g_.cross_weight, g_.cross_weight, g_.moment_weight * self.m * self.g,
                            g_.moment_weight * self.m * self.g,
                            g_.moment_weight * g_.yaw_weight * self.m * self.g]) / (self.m * self.g)  # fmt: skip
        self._w = weights
        self._A0 = np.vstack([basis @ F[:, self.keep], M[:, self.keep]])
        self._u_max = u_max[self.keep]
        self._k = g_.matrix()
        self._max_tilt = math.radians(g_.max_tilt_deg)
        self.int_e_p = np.zeros(3)
        self.int_e_a = np.zeros(3)
        # the attitude it flies to (ENU/FLU): what PX4's attitude interface is sent, with the
        # thrust F u along d_B (flightstack.runtime.setpoints.AttitudePath reads both)
        self.q_d = np.array([1.0, 0.0, 0.0, 0.0])
        # and on that path, the force and the yaw rate it is sent with (see the module doc)
        self.f_B_sp = np.zeros(3)
        self.yaw_rate_W = 0.0

    def reset(self, t_s: float, state: State, ref: Reference) -> None:
        self.int_e_p = np.zeros(3)
        self.int_e_a = np.zeros(3)

    def attitude_for(self, f_W: Vec, q_WB: Vec) -> Vec:
        """The attitude that turns ``d_B`` along ``f_W`` (at most ``max_tilt_deg`` from up),
        keeping the heading the vehicle has about it (the yaw given up)."""
        n = float(np.linalg.norm(f_W))
        up = np.array([0.0, 0.0, 1.0])
        fh = f_W / n if n > 1e-9 else up
        if math.acos(max(-1.0, min(1.0, float(fh[2])))) > self._max_tilt:
            h = np.array([fh[0], fh[1], 0.0])
            h /= max(float(np.linalg.norm(h)), 1e-12)
            fh = math.cos(self._max_tilt) * up + math.sin(self._max_tilt) * h
        x_now = quat_to_rot(q_WB) @ self.R_BV @ np.array([1.0, 0.0, 0.0])
        heading = np.array([x_now[0], x_now[1], 0.0])  # the thrust frame's, on the ground plane
        y = np.cross(fh, heading)
        if np.linalg.norm(y) < 1e-9:
            y = np.cross(fh, [1.0, 0.0, 0.0])
        y /= np.linalg.norm(y)
        R_WV = np.column_stack([np.cross(y, fh), y, fh])
        return rot_to_quat(R_WV @ self.R_BV.T)

    def update(self, t_s: float, state: State, ref: Reference) -> Vec:
        s, z = state, np.zeros(3)
        f_B, _, e_p, _ = gc_wrench(
            s.p_W, s.v_W, s.q_WB, s.w_B, ref.p_W, ref.v_W, ref.a_W, s.q_WB, z, z, self._k,
            self.m, self.g, self.J, self.int_e_p, self.int_e_a,
        )  # fmt: skip
        R = quat_to_rot(s.q_WB)
        f_W = R @ f_B
        q_d = self.attitude_for(f_W, s.q_WB)
        self.q_d = q_d
        _, tau_B, _, e_a = gc_wrench(
            s.p_W, s.v_W, s.q_WB, s.w_B, ref.p_W, ref.v_W, ref.a_W, q_d, z, z, self._k,
            self.m, self.g, self.J, self.int_e_p, self.int_e_a,
        )  # fmt: skip
        thrust = float(f_W @ (R @ self.d_B))
        self.f_B_sp = max(thrust, 0.0) * self.d_B
        self.yaw_rate_W = self.gains.yaw_keep * float((R @ s.w_B)[2])
        w = self._w.copy()
        g_ = self.gains
        spin = max(0.0, abs(float(s.w_B[2])) - g_.yaw_rate_free)
        w[5] *= min(1.0, g_.yaw_weight + g_.yaw_rate_weight * spin) / g_.yaw_weight
        target = np.concatenate([[thrust, 0.0, 0.0], tau_B]) * w
        import scipy.optimize  # here: only a flight that lost a rotor pays for the import

        sol = scipy.optimize.lsq_linear(
            self._A0 * w[:, None], target, bounds=(0.0, self._u_max), method="bvls"
        )
        u = np.zeros(self.n)
        u[self.keep] = sol.x
        self.int_e_p += self.dt_s * e_p
        self.int_e_a += self.dt_s * e_a
        return u


LOSS_BRAKE_M_S2 = 1.5  # after the loss: brake from the speed it had at this deceleration ...
LOSS_HOLD_S = 3.0  # ... hold where it stops this long [s] ...
LOSS_DESCENT_M_S = 0.5  # ... then descend at this speed to the ground


class LandingPlan:
    """The reference after a loss found at ``t0_s`` with the vehicle at ``p0`` moving at ``v0``:
    brake at a constant deceleration, hold where that ends, descend to a little below the
    ground (so that it touches down)."""

    def __init__(self, t0_s: float, p0: Vec, v0: Vec) -> None:
        self.t0_s = float(t0_s)
        self.p0 = np.array(p0, dtype=float)
        self.v0 = np.array(v0, dtype=float)
        self.brake_s = float(np.linalg.norm(self.v0)) / LOSS_BRAKE_M_S2
        self.hold_p = self.p0 + 0.5 * self.v0 * self.brake_s
        self.descent_at_s = self.t0_s + self.brake_s + LOSS_HOLD_S

    def reference(self, t_s: float) -> Reference:
        zero = np.zeros(3)
        level = np.array([1.0, 0.0, 0.0, 0.0])  # not flown: the cascade chooses the attitude
        tau = t_s - self.t0_s
        if tau < self.brake_s:  # p0 + v0 tau - v0 tau^2 / (2 t_b)
            p = self.p0 + self.v0 * tau * (1.0 - 0.5 * tau / self.brake_s)
            v = self.v0 * (1.0 - tau / self.brake_s)
            return Reference(p, v, -self.v0 / self.brake_s, zero, level, zero, zero, zero)
        down = max(0.0, t_s - self.descent_at_s)
        z = max(float(self.hold_p[2]) - LOSS_DESCENT_M_S * down, -0.3)
        vz = -LOSS_DESCENT_M_S if 0.0 < down and z > -0.3 else 0.0
        p = np.array([self.hold_p[0], self.hold_p[1], z])
        return Reference(p, np.array([0.0, 0.0, vz]), zero, zero, level, zero, zero, zero)
