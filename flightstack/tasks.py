"""Navigation tasks (thesis sections 4.3.1 and 4.4.1, SPEC section 7) and their references.

A task gives the position reference with three derivatives and the attitude reference as
ZYX Euler angles split into a smooth part and a list of steps.  :class:`ReferenceSampler`
turns that into ``q_r, w_r, w_r_dot`` under one of the ``reference_derivatives`` policies:

``exact`` (default)
    Steps carry no impulse: ``w_r`` and ``w_r_dot`` are the analytic derivatives between steps.
``numeric``
    Backward differences at the control rate, as a Simulink Derivative block gives: each step
    puts a one-sample impulse into ``w_r`` and ``w_r_dot`` (and so into ``d_dot``).
``smooth``
    Each step passes a critically damped second-order prefilter (natural frequency
    ``smooth_wn_rad_s``); errors are measured against the filtered reference.

``numeric`` takes an optional filter, ``derivative_filter_hz``: each backward difference then
passes a first-order low-pass (corner ``f``), the discrete form of the filtered derivative
``c s / (s + c)``, c = 2 pi f, that a Simulink model gets from a Derivative block followed by a
filter; the reference ``q_r`` itself keeps its steps.

Everything is vectorised over time so a closed loop samples its whole reference at once.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from numpy.typing import ArrayLike, NDArray

from dynamics.frames import quat_from_euler_zyx
from dynamics.state import State
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings
DEG = math.pi / 180.0
REFERENCE_POLICIES = ("exact", "numeric", "smooth")
TASKS = ("nt01", "nt02", "nt03", "hover", "takeoff")


class TaskError(ValueError):
    """A task that cannot be built (bad file, bad option)."""


@dataclass(frozen=True)
class Steps:
    """Euler-angle steps: at ``times_s[k]`` the reference jumps by ``jumps_rad[k]`` (3,)."""

    times_s: tuple[float, ...] = ()
    jumps_rad: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class Task:
    """A navigation task.

    Attributes
    ----------
    name : str
    duration_s : float
    position : BPoly-like callable
        ``position(t, nu)``: nu-th derivative of p_r at times t, shape (N, 3).
    euler_smooth : callable
        ``euler_smooth(t, nu)``: nu-th derivative (nu = 0, 1, 2) of the smooth Euler part, (N, 3).
    steps : Steps
    initial_state : State
    ground_start : bool
        True when the task starts on the ground (ground contact on).
    """

    name: str
    duration_s: float
    position: object
    euler_smooth: object
    steps: Steps
    initial_state: State
    ground_start: bool = False
    phase_split_s: tuple[float, ...] = field(default=())


# --- building blocks ----------------------------------------------------------------------


class Circle:
    """``p = c + r [cos W(t - t0), sin W(t - t0), 0]`` with all derivatives."""

    def __init__(self, center: Vec, radius_m: float, rate_rad_s: float, t0_s: float = 0.0) -> None:
        self.c, self.r, self.w, self.t0 = np.asarray(center, float), radius_m, rate_rad_s, t0_s

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        ph = self.w * (np.asarray(t, float) - self.t0)
        c, s = np.cos(ph), np.sin(ph)
        # d^nu/dt^nu of (cos, sin) = w^nu (cos, sin) rotated by nu * 90 deg
        rot = [(c, s), (-s, c), (-c, -s), (s, -c)][nu % 4]
        out = np.zeros((ph.size, 3))
        out[:, 0] = self.r * self.w**nu * rot[0]
        out[:, 1] = self.r * self.w**nu * rot[1]
        if nu == 0:
            out += self.c
        return out


class Piecewise:
    """Pieces ``f_k`` valid from ``starts[k]`` on (the last piece extends to +inf)."""

    def __init__(self, starts: list[float], pieces: list[object]) -> None:
        self.starts = np.asarray(starts, float)
        self.pieces = pieces

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        t = np.atleast_1d(np.asarray(t, float))
        idx = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        out = np.zeros((t.size, 3))
        for k, piece in enumerate(self.pieces):
            mask = idx == k
            if np.any(mask):
                out[mask] = piece(t[mask], nu)  # type: ignore[operator]
        return out


class Constant:
    def __init__(self, value: Vec) -> None:
        self.value = np.asarray(value, float)

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        n = np.atleast_1d(t).size
        return np.tile(self.value, (n, 1)) if nu == 0 else np.zeros((n, 3))


class Ramp:
    """``value0 + rate (t - t0)``."""

    def __init__(self, value0: Vec, rate: Vec, t0: float = 0.0) -> None:
        self.v0, self.rate, self.t0 = np.asarray(value0, float), np.asarray(rate, float), t0

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        t = np.atleast_1d(np.asarray(t, float))
        if nu == 0:
            return self.v0 + np.outer(t - self.t0, self.rate)
        if nu == 1:
            return np.tile(self.rate, (t.size, 1))
        return np.zeros((t.size, 3))


# The degree-7 Hermite segment on u in [0, 1]: with b_k the coefficients of u^k, b_k = d_k h^k / k!
# for k < 4 from the left end's derivatives d_k (h: the segment's length); the right end's
# e_m h^m = sum_k b_k k! / (k - m)! for m < 4 gives the other four through this matrix's inverse
# (rows m = 0..3, columns k = 4..7, the integers k! / (k - m)!).
_SEPTIC_RIGHT = np.array([[math.perm(k, m) for k in range(4, 8)] for m in range(4)], dtype=float)
_SEPTIC_LEFT = np.array([[math.perm(k, m) for k in range(4)] for m in range(4)], dtype=float)


class Septic:
    """Degree-7 segments joining given (p, v, a, j) at breakpoints: C^3 everywhere.

    The same curve as scipy's ``BPoly.from_derivatives`` with four derivatives at each end
    (tested against it), evaluated in numpy: scipy.interpolate's import cost each process
    start 0.3-0.4 s. Outside the breakpoints the end segments go on (extrapolation).
    """

    def __init__(self, times_s: list[float], derivs: list[list[Vec]]) -> None:
        t = np.asarray(times_s, dtype=float)
        if t.ndim != 1 or len(t) < 2 or not np.all(np.diff(t) > 0.0):
            raise ValueError(f"Septic: breakpoints must increase, got {times_s}")
        if len(derivs) != len(t) or any(len(d) != 4 for d in derivs):
            raise ValueError("Septic: four derivatives (p, v, a, j) at every breakpoint")
        d = np.asarray(derivs, dtype=float)  # (breakpoint, derivative, axis)
        h = np.diff(t)
        fact = np.array([1.0, 1.0, 2.0, 6.0])
        powers = h[:, None] ** np.arange(4)[None, :]  # (segment, k)
        left = d[:-1] * (powers / fact)[:, :, None]  # b_0..b_3
        right = d[1:] * powers[:, :, None]  # e_m h^m
        rest = right - np.einsum("mk,skx->smx", _SEPTIC_LEFT, left)
        upper = np.einsum("km,smx->skx", np.linalg.inv(_SEPTIC_RIGHT), rest)  # b_4..b_7
        b = np.concatenate([left, upper], axis=1)  # (segment, k = 0..7, axis)
        self._t, self._h = t, h
        # the nu-th derivative's coefficients in u: d^nu/du^nu u^k = k!/(k - nu)! u^(k - nu)
        self._coef = [
            b[:, nu:] * np.array([math.perm(k, nu) for k in range(nu, 8)])[None, :, None]
            for nu in range(8)
        ]

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        t = np.atleast_1d(np.asarray(t, float))
        if nu >= 8:
            return np.zeros((len(t), self._coef[0].shape[2]))
        seg = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._h) - 1)
        h = self._h[seg]
        u = (t - self._t[seg]) / h
        c = self._coef[nu][seg]  # (point, power, axis)
        powers = u[:, None] ** np.arange(c.shape[1])[None, :]
        return np.einsum("np,npx->nx", powers, c) / (h**nu)[:, None]


def _state(p: ArrayLike, v: ArrayLike, rpy_deg: ArrayLike) -> State:
    return State(
        np.asarray(p, float),
        np.asarray(v, float),
        quat_from_euler_zyx(np.asarray(rpy_deg) * DEG),
        np.zeros(3),
    )


# --- the thesis tasks --------------------------------------------------------------------

CIRCLE_RATE_RAD_S = 0.31416
CIRCLE_RADIUS_M = 2.0


def nt01(duration_s: float = 60.0, rate_rad_s: float = CIRCLE_RATE_RAD_S) -> Task:
    """Circle at z = 1 with roll/pitch/yaw steps (thesis section 4.3.1)."""
    pos = Circle(np.array([0.0, 0.0, 1.0]), CIRCLE_RADIUS_M, rate_rad_s)
    steps_t = [20.0, 40.0] + [12.0 * k for k in range(1, 5)]
    jumps = [(7 * DEG, 3.5 * DEG, 0.0), (7 * DEG, 3.5 * DEG, 0.0)] + [(0.0, 0.0, 45 * DEG)] * 4
    order = np.argsort(steps_t, kind="stable")
    steps = Steps(tuple(steps_t[i] for i in order), tuple(jumps[i] for i in order))
    v0 = CIRCLE_RADIUS_M * rate_rad_s
    return Task(
        "nt01",
        duration_s,
        pos,
        Constant(np.array([-7 * DEG, 0.0, 90 * DEG])),
        steps,
        _state([2, 0, 1], [0, v0, 0], [-7, 0, 90]),
    )


def nt02(
    duration_s: float = 60.0, attitude: str = "x0", rate_rad_s: float = CIRCLE_RATE_RAD_S
) -> Task:
    """Circle at z = 1, yaw ramp at the circle rate.

    ``attitude="x0"``: roll 7 deg, pitch 0 (the thesis' initial state, default);
    ``attitude="text"``: roll 0, pitch 7 deg (the thesis' prose).
    """
    if attitude not in ("x0", "text"):
        raise TaskError(f"nt02 attitude must be 'x0' or 'text', got {attitude!r}")
    rp = (7.0, 0.0) if attitude == "x0" else (0.0, 7.0)
    pos = Circle(np.array([0.0, 0.0, 1.0]), CIRCLE_RADIUS_M, rate_rad_s)
    euler = Ramp(np.array([rp[0] * DEG, rp[1] * DEG, 0.0]), np.array([0.0, 0.0, rate_rad_s]))
    v0 = CIRCLE_RADIUS_M * rate_rad_s
    return Task(
        "nt02", duration_s, pos, euler, Steps(), _state([2, 0, 1], [0, v0, 0], [rp[0], rp[1], 0])
    )


def nt03(
    duration_s: float = 60.0, rate_rad_s: float = CIRCLE_RATE_RAD_S, altitude_m: float = 2.0
) -> Task:
    """Physics-based task: take-off, roll, a C^3 entry manoeuvre, then 40 s on the circle."""
    z = altitude_m
    circle = Circle(np.array([0.0, 0.0, z]), CIRCLE_RADIUS_M, rate_rad_s, t0_s=20.0)
    zero = np.zeros(3)
    start, top = np.array([2.0, 0.0, 0.0]), np.array([2.0, 0.0, z])
    entry = [circle(np.array([20.0]), k)[0] for k in range(4)]
    climb = Septic([0.0, 5.0], [[start, zero, zero, zero], [top, zero, zero, zero]])
    manoeuvre = Septic([10.0, 20.0], [[top, zero, zero, zero], entry])
    pos = Piecewise([0.0, 5.0, 10.0, 20.0], [climb, Constant(top), manoeuvre, circle])
    third = (duration_s - 20.0) / 3.0
    steps = Steps(
        (5.0, 20.0 + third, 20.0 + 2 * third),
        ((-7 * DEG, 0.0, 0.0), (7 * DEG, 3.5 * DEG, 0.0), (7 * DEG, 3.5 * DEG, 0.0)),
    )
    return Task(
        "nt03",
        duration_s,
        pos,
        Constant(zero),
        steps,
        _state(start, zero, zero),
        ground_start=True,
        phase_split_s=(20.0,),
    )


def hover(duration_s: float = 10.0, position_m: Vec | None = None, yaw_deg: float = 0.0) -> Task:
    p = np.array([0.0, 0.0, 1.0]) if position_m is None else np.asarray(position_m, float)
    return Task(
        "hover",
        duration_s,
        Constant(p),
        Constant(np.array([0.0, 0.0, yaw_deg * DEG])),
        Steps(),
        _state(p, np.zeros(3), [0, 0, yaw_deg]),
        ground_start=bool(p[2] <= 0.0),
    )


def takeoff(duration_s: float = 15.0, altitude_m: float = 1.0) -> Task:
    """From the ground where NT03 (and the simulated vehicle) starts, (2, 0, 0), climb to
    ``altitude_m`` in 5 s on NT03's C^3 climb, level, and hold there: a first hover, flown
    from where a vehicle stands (``hover`` starts in the air)."""
    zero = np.zeros(3)
    start = np.array([2.0, 0.0, 0.0])
    top = np.array([2.0, 0.0, altitude_m])
    climb = Septic([0.0, 5.0], [[start, zero, zero, zero], [top, zero, zero, zero]])
    return Task(
        "takeoff",
        duration_s,
        Piecewise([0.0, 5.0], [climb, Constant(top)]),
        Constant(zero),
        Steps(),
        _state(start, zero, zero),
        ground_start=True,
    )


def waypoints(path: str | Path) -> Task:
    """User task from a CSV (``t_s,x_m,y_m,z_m[,yaw_deg]``) or TOML (``[[waypoint]]``) file.

    Between waypoints the path is a degree-7 polynomial; interior velocities are central
    differences of the waypoints, accelerations and jerks are zero there, so the reference is
    C^3 and starts and ends at rest.
    """
    t, pts, yaw = _read_waypoints(Path(path))
    vel = np.zeros_like(pts)
    yaw_rate = np.zeros_like(yaw)
    for k in range(1, len(t) - 1):
        vel[k] = (pts[k + 1] - pts[k - 1]) / (t[k + 1] - t[k - 1])
        yaw_rate[k] = (yaw[k + 1] - yaw[k - 1]) / (t[k + 1] - t[k - 1])
    zero = np.zeros(3)
    pos = Septic(list(t), [[pts[k], vel[k], zero, zero] for k in range(len(t))])
    euler_pts = [np.array([0.0, 0.0, y]) for y in yaw]
    euler_vel = [np.array([0.0, 0.0, r]) for r in yaw_rate]
    euler = Septic(list(t), [[euler_pts[k], euler_vel[k], zero, zero] for k in range(len(t))])
    p0 = pts[0]
    return Task(
        Path(path).stem,
        float(t[-1]),
        _Clamped(pos, t[0], t[-1]),
        _Clamped(euler, t[0], t[-1]),
        Steps(),
        _state(p0, zero, [0, 0, yaw[0] / DEG]),
        ground_start=bool(p0[2] <= 0.0),
    )


class _Clamped:
    """Hold the end values outside [t0, t1]."""

    def __init__(self, f: Septic, t0: float, t1: float) -> None:
        self.f, self.t0, self.t1 = f, t0, t1

    def __call__(self, t: Vec, nu: int = 0) -> Vec:
        tc = np.clip(np.atleast_1d(np.asarray(t, float)), self.t0, self.t1)
        out = self.f(tc, nu)
        if nu > 0:
            out[(np.atleast_1d(t) < self.t0) | (np.atleast_1d(t) > self.t1)] = 0.0
        return out


def _read_waypoints(path: Path) -> tuple[Vec, Vec, Vec]:
    if not path.is_file():
        raise TaskError(f"waypoint file not found: {path}")
    rows: list[dict[str, object]]
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise TaskError(f"{path}: not valid TOML ({exc})") from exc
        rows = list(data.get("waypoint", []))
    elif path.suffix.lower() == ".csv":
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    else:
        raise TaskError(f"{path}: waypoint files are .csv or .toml")
    if len(rows) < 2:
        raise TaskError(f"{path}: need at least two waypoints with t_s, x_m, y_m, z_m")
    try:
        t = np.array([float(r["t_s"]) for r in rows])  # type: ignore[arg-type]
        pts = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])  # type: ignore[arg-type]
        yaw = np.array([float(r.get("yaw_deg", 0.0) or 0.0) * DEG for r in rows])  # type: ignore[arg-type]
    except (KeyError, ValueError, TypeError) as exc:
        raise TaskError(
            f"{path}: each waypoint needs numeric t_s, x_m, y_m, z_m (optional yaw_deg): {exc}"
        ) from exc
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pts)) and np.all(np.isfinite(yaw))):
        raise TaskError(f"{path}: waypoint values must be finite")
    if np.any(np.diff(t) <= 0):
        raise TaskError(f"{path}: waypoint times t_s must increase strictly")
    return t, pts, yaw


def make_task(
    name_or_path: str, duration_s: float | None = None, nt02_attitude: str = "x0"
) -> Task:
    """``nt01``, ``nt02``, ``nt03``, ``hover``, ``takeoff`` or a waypoint file path."""
    kw: dict[str, Any] = {} if duration_s is None else {"duration_s": duration_s}
    if name_or_path == "nt01":
        return nt01(**kw)
    if name_or_path == "nt02":
        return nt02(attitude=nt02_attitude, **kw)
    if name_or_path == "nt03":
        return nt03(**kw)
    if name_or_path == "hover":
        return hover(**kw)
    if name_or_path == "takeoff":
        return takeoff(**kw)
    if Path(name_or_path).suffix.lower() in (".csv", ".toml"):
        task = waypoints(name_or_path)
        if duration_s is not None:
            task = Task(
                task.name,
                duration_s,
                task.position,
                task.euler_smooth,
                task.steps,
                task.initial_state,
                task.ground_start,
            )
        return task
    raise TaskError(
        f"unknown task {name_or_path!r}; choose one of {TASKS} or a .csv/.toml waypoint file"
    )


def shift_steps(task: Task, shift_s: float) -> Task:
    """The task with every attitude step moved by ``shift_s`` [s] (later when positive)."""
    if not math.isfinite(shift_s):
        raise TaskError(f"step shift must be finite, got {shift_s!r}")
    if shift_s == 0.0 or not task.steps.times_s:
        return task
    times = tuple(t + shift_s for t in task.steps.times_s)
    if times[0] <= 0.0:
        raise TaskError(
            f"a step shift of {shift_s:g} s moves the first step to or before t = 0: "
            f"the steps are at {', '.join(f'{t:g}' for t in task.steps.times_s)} s"
        )
    return dataclasses.replace(task, steps=Steps(times, task.steps.jumps_rad))


# --- attitude references ------------------------------------------------------------------


def euler_rates_to_body(delta: Vec, d_delta: Vec, dd_delta: Vec) -> tuple[Vec, Vec]:
    """Body rates ``w = T^-1(delta) delta'`` and their derivative, row-wise for (N, 3) inputs."""
    ph, th = delta[:, 0], delta[:, 1]
    dph, dth, dps = d_delta[:, 0], d_delta[:, 1], d_delta[:, 2]
    sph, cph, sth, cth = np.sin(ph), np.cos(ph), np.sin(th), np.cos(th)
    w = np.column_stack(
        [dph - sth * dps, cph * dth + cth * sph * dps, -sph * dth + cth * cph * dps]
    )
    a, b, c = dd_delta[:, 0], dd_delta[:, 1], dd_delta[:, 2]
    w_dot = np.column_stack(
        [
            a - sth * c - cth * dth * dps,
            cph * b - sph * dph * dth + cth * sph * c + (cth * cph * dph - sth * sph * dth) * dps,
            -sph * b - cph * dph * dth + cth * cph * c - (cth * sph * dph + sth * cph * dth) * dps,
        ]
    )
    return w, w_dot


def _step_sum(task: Task, t: Vec, wn: float | None) -> tuple[Vec, Vec, Vec]:
    """Euler-angle step contributions (raw, or through the critically damped prefilter)."""
    n = t.size
    d0, d1, d2 = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for ts, jump in zip(task.steps.times_s, task.steps.jumps_rad):
        J = np.asarray(jump)
        tau = t - ts
        on = tau >= -1e-9  # a step at a control instant belongs to that instant
        if wn is None:
            d0[on] += J
            continue
        x = wn * np.where(on, tau, 0.0)
        e = np.exp(-x)
        d0 += np.outer(np.where(on, 1.0 - (1.0 + x) * e, 0.0), J)
        d1 += np.outer(np.where(on, wn * x * e, 0.0), J)
        d2 += np.outer(np.where(on, wn * wn * (1.0 - x) * e, 0.0), J)
    return d0, d1, d2


def _euler(task: Task, t: Vec, wn: float | None) -> tuple[Vec, Vec, Vec]:
    s0, s1, s2 = _step_sum(task, t, wn)
    f = task.euler_smooth
    return f(t, 0) + s0, f(t, 1) + s1, f(t, 2) + s2  # type: ignore[operator]


def _quats(delta: Vec) -> Vec:
    # quat_from_euler_zyx row by row, compiled (the same numbers; a test holds it)
    from dynamics.kernels import quats_from_euler_zyx

    return quats_from_euler_zyx(np.ascontiguousarray(delta, dtype=float))


def _body_rate_from_quats(q_prev: Vec, q_now: Vec, dt: float) -> Vec:
    """Row-wise body rate that turns ``q_prev`` into ``q_now`` in ``dt``: the rotation vector of
    ``q_prev^-1 q_now`` (shortest way) over ``dt``."""
    pw, px, py, pz = (q_prev[:, i] for i in range(4))
    qw, qx, qy, qz = (q_now[:, i] for i in range(4))
    # conj(p) * q, the Hamilton product of dynamics.frames.quat_mul written out per component
    e = np.column_stack(
        [
            pw * qw + px * qx + py * qy + pz * qz,
            pw * qx - px * qw - py * qz + pz * qy,
            pw * qy + px * qz - py * qw - pz * qx,
            pw * qz - px * qy + py * qx - pz * qw,
        ]
    )
    e[e[:, 0] < 0] *= -1.0
    nrm = np.linalg.norm(e[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(nrm, e[:, 0])
    safe = np.where(nrm > 1e-15, nrm, 1.0)
    return np.where(
        (nrm > 1e-15)[:, None],
        (angle / dt)[:, None] * (e[:, 1:] / safe[:, None]),
        2.0 * e[:, 1:] / dt,
    )


def check_reference_options(
    policy: str, smooth_wn_rad_s: float, derivative_filter_hz: float
) -> None:
    """Refuse a reference-derivative policy or constant that :class:`ReferenceSampler` can't use."""
    if policy not in REFERENCE_POLICIES:
        raise TaskError(
            f"reference_derivatives must be one of {REFERENCE_POLICIES}, got {policy!r}"
        )
    if not (math.isfinite(smooth_wn_rad_s) and smooth_wn_rad_s > 0):
        raise TaskError(f"smooth_wn_rad_s must be positive, got {smooth_wn_rad_s!r}")
    f = derivative_filter_hz
    if not (math.isfinite(f) and f >= 0):
        raise TaskError(f"derivative_filter_hz must be >= 0, got {f!r}")
    if f > 0 and policy != "numeric":
        raise TaskError(
            "derivative_filter_hz filters the numeric policy's differences: "
            f"use reference_derivatives numeric (got {policy!r})"
        )


@dataclass(frozen=True)
class ReferenceSampler:
    """Samples a task's full reference under a ``reference_derivatives`` policy.

    Attributes
    ----------
    task : Task
    policy : str
        ``exact``, ``numeric`` or ``smooth``.
    dt_s : float
        Control period: the backward-difference step of ``numeric``.
    smooth_wn_rad_s : float
        Natural frequency of the ``smooth`` prefilter [rad/s].
    derivative_filter_hz : float
        ``numeric`` only: corner of the first-order filter on each backward difference [Hz];
        0 (default) leaves the differences raw.  With a filter, :meth:`sample` takes the
        uniform grid ``k * dt_s`` from 0 (a filter has a history).
    """

    task: Task
    policy: str = "exact"
    dt_s: float = 1e-3
    smooth_wn_rad_s: float = 10.0
    derivative_filter_hz: float = 0.0

    def __post_init__(self) -> None:
        check_reference_options(self.policy, self.smooth_wn_rad_s, self.derivative_filter_hz)

    def sample(self, t: Vec) -> dict[str, Vec]:
        """Arrays ``p, v, a, j, s`` (N, 3), ``q`` (N, 4), ``w, w_dot`` (N, 3) at times ``t``."""
        t = np.atleast_1d(np.asarray(t, float))
        pos = self.task.position
        out = {k: pos(t, nu) for nu, k in enumerate(("p", "v", "a", "j", "s"))}  # type: ignore[operator]
        wn = self.smooth_wn_rad_s if self.policy == "smooth" else None
        delta, d1, d2 = _euler(self.task, t, wn)
        out["q"] = _quats(delta)
        if self.policy == "numeric":
            q1 = _quats(_euler(self.task, t - self.dt_s, None)[0])
            q2 = _quats(_euler(self.task, t - 2 * self.dt_s, None)[0])
            w_now = _body_rate_from_quats(q1, out["q"], self.dt_s)
            w_prev = _body_rate_from_quats(q2, q1, self.dt_s)
            if self.derivative_filter_hz > 0:
                out["w"], out["w_dot"] = self._filtered(t, w_now)
            else:
                out["w"], out["w_dot"] = w_now, (w_now - w_prev) / self.dt_s
        else:
            out["w"], out["w_dot"] = euler_rates_to_body(delta, d1, d2)
        return out

    def _filtered(self, t: Vec, w_raw: Vec) -> tuple[Vec, Vec]:
        """The filtered derivative chain: ``w`` = low-pass of the angle differences, ``w_dot``
        = low-pass of the differences of that ``w`` (each filter starts at its first input)."""
        from scipy.signal import lfilter

        k = np.rint(t / self.dt_s)
        if t.size and (
            k[0] != 0 or np.any(np.abs(t - k * self.dt_s) > 1e-9) or np.any(np.diff(k) != 1)
        ):
            raise TaskError(
                "a filtered numeric derivative samples the control grid k * dt_s from 0 on"
            )
        a = math.exp(-2.0 * math.pi * self.derivative_filter_hz * self.dt_s)

        def low_pass(x: Vec) -> Vec:
            return lfilter([1.0 - a], [1.0, -a], x, axis=0, zi=a * x[:1])[0]

        w = low_pass(w_raw)
        d = np.diff(w, axis=0, prepend=w[:1]) / self.dt_s
        return w, low_pass(d)

    def at(self, t_s: float) -> Reference:
        """The reference at one time."""
        if self.derivative_filter_hz > 0:  # a filter's output depends on its history
            k = int(round(t_s / self.dt_s))
            return reference_row(self.sample(np.arange(k + 1) * self.dt_s), k)
        s = self.sample(np.array([t_s]))
        return reference_row(s, 0)


def reference_row(table: dict[str, Vec], k: int) -> Reference:
    """Row ``k`` of a sampled table as a :class:`Reference`."""
    return Reference(
        table["p"][k],
        table["v"][k],
        table["a"][k],
        table["j"][k],
        table["q"][k],
        table["w"][k],
        table["w_dot"][k],
        table["s"][k],
    )
