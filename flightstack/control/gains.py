"""Controller gains: frozen, validated, with the thesis presets and a TOML loader.

Presets
-------
``numerical``
    Thesis Table 4.2 (HC) and Table 4.9 (GC gains, FC weights): the Simulink validation.
``physics``
    Thesis Table 4.17 (HC, FC) for the physics-based flight NT03.  Table 4.17 gives no GC
    gains, so the GC keeps Table 4.9's.
``numerical-lag``, ``physics-lag``
    The same with the GC fit for HR01's motor lag (:func:`fit_gc_for_lag`, at 1 kHz and at
    100 Hz control): what actuator protection flies (``flightstack tune --lag-fit`` writes
    them for any URDF; a test checks these numbers against it).

A gains file is TOML with optional ``base = "numerical"|"physics"`` and tables ``[hc]``,
``[fc]``, ``[gc]`` holding any subset of the fields below; unknown keys and negative values
are errors that name the key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from flightstack.control.base import ControllerError


def _check_nonneg(obj: Any) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ControllerError(
                    f"{type(obj).__name__}.{f.name} must be non-negative and finite, got {value!r}"
                )


@dataclass(frozen=True)
class HCGains:
    """Hierarchical controller gains (thesis Table 4.2).

    Attributes
    ----------
    k_pp : float  position proportional [N/m]
    k_pd : float  position derivative [N s/m]
    k_ap : float  attitude proportional [N m]
    k_ad : float  attitude derivative [N m s]
    k_delta : float  force-mismatch decay rate [1/s]
    k_q : float  q_d -> q_r convergence [1/s]
    k_pi : float  position integral [N/(m s)]
    """

    k_pp: float = 264.0
    k_pd: float = 25.0
    k_ap: float = 25.0
    k_ad: float = 10.0
    k_delta: float = 6.5
    k_q: float = 200.0
    k_pi: float = 200.0

    def __post_init__(self) -> None:
        _check_nonneg(self)


@dataclass(frozen=True)
class FCGains:
    """Flatness-based controller LQR weights on x = [p, v, delta, w] and mu = [f_W, tau_B].

    Attributes
    ----------
    q_diag : tuple of 12 floats
        State weights (Table 4.9b: 1e3 diag([1 1 5 .001 .001 .001 100 100 5 .001 .001 .001])).
    r_diag : tuple of 6 floats
        Input weights (Table 4.9b: 10 diag([2 2 2 2 2 2])).
    """

    q_diag: tuple[float, ...] = tuple(
        1e3 * x for x in (1, 1, 5, 0.001, 0.001, 0.001, 100, 100, 5, 0.001, 0.001, 0.001)
    )
    r_diag: tuple[float, ...] = (20.0,) * 6

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_diag", tuple(float(x) for x in self.q_diag))
        object.__setattr__(self, "r_diag", tuple(float(x) for x in self.r_diag))
        if len(self.q_diag) != 12 or len(self.r_diag) != 6:
            raise ControllerError("FCGains needs 12 q_diag and 6 r_diag weights")
        _check_nonneg(self)
        if min(self.r_diag) <= 0:
            raise ControllerError(f"FCGains.r_diag must be positive, got {self.r_diag}")


def _diag3(*v: float) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class GCGains:
    """Geometric controller diagonal gains, placed as eqs. 4.5-4.6 (Table 4.9a).

    ``k_p1``/``k_r1`` multiply the proportional errors, ``k_p2``/``k_r2`` the derivative
    errors and ``k_p3``/``k_r3`` the integrals.
    """

    k_p1: tuple[float, float, float] = _diag3(200, 200, 120)
    k_p2: tuple[float, float, float] = _diag3(10, 5, 10)
    k_p3: tuple[float, float, float] = _diag3(15, 13, 5)
    k_r1: tuple[float, float, float] = _diag3(1500, 1500, 1500)
    k_r2: tuple[float, float, float] = _diag3(6, 6, 6)
    k_r3: tuple[float, float, float] = _diag3(10, 10, 10)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (tuple, list)) or len(v) != 3:
                raise ControllerError(f"GCGains.{f.name} must be three numbers, got {v!r}")
            object.__setattr__(self, f.name, tuple(float(x) for x in v))
        _check_nonneg(self)


@dataclass(frozen=True)
class GainSet:
    """Gains of all three controller families."""

    hc: HCGains = field(default_factory=HCGains)
    fc: FCGains = field(default_factory=FCGains)
    gc: GCGains = field(default_factory=GCGains)


PRESETS: dict[str, GainSet] = {
    "numerical": GainSet(),
    "physics": GainSet(
        hc=HCGains(k_pp=20, k_pd=3, k_ap=20, k_ad=1.5, k_delta=2, k_q=1, k_pi=1),
        fc=FCGains(
            q_diag=tuple(
                10 * x for x in (100, 100, 100, 0.1, 0.1, 0.1, 800, 800, 800, 0.1, 0.1, 0.1)
            ),
            r_diag=(10.0,) * 6,
        ),
    ),
}


# fit_gc_for_lag(GCGains(), lag_time_constant_s(HR01, rate)): tau = 0.025 s + half a period
PRESETS["numerical-lag"] = dataclasses.replace(
    PRESETS["numerical"],
    gc=GCGains(
        k_p2=(20.391, 20.397, 13.537),
        k_r1=(228.215, 228.215, 228.215),
        k_r2=(26.151, 26.151, 26.151),
    ),
)
PRESETS["physics-lag"] = dataclasses.replace(
    PRESETS["physics"],
    gc=GCGains(
        k_p1=(165.284, 165.194, 120.0),
        k_p2=(22.237, 22.235, 14.61),
        k_r1=(165.059, 165.059, 165.059),
        k_r2=(22.232, 22.232, 22.232),
    ),
)


def _section(cls: type, table: dict[str, Any], base: Any, where: str) -> Any:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(table) - known
    if unknown:
        raise ControllerError(
            f"{where}: unknown keys {sorted(unknown)}; known keys are {sorted(known)}"
        )
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    return dataclasses.replace(base, **values)


def load_gains(spec: str | Path) -> GainSet:
    """A preset by name (``numerical``, ``physics``) or a TOML gains file."""
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]
    path = Path(spec)
    if not path.is_file():
        raise ControllerError(
            f"gains {str(spec)!r} is neither a preset {sorted(PRESETS)} nor a file"
        )
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ControllerError(f"{path}: not valid TOML ({exc})") from exc
    base_name = data.pop("base", "numerical")
    if base_name not in PRESETS:
        raise ControllerError(f"{path}: base must be one of {sorted(PRESETS)}, got {base_name!r}")
    unknown = set(data) - {"hc", "fc", "gc"}
    if unknown:
        raise ControllerError(f"{path}: unknown tables {sorted(unknown)}; use [hc], [fc], [gc]")
    base = PRESETS[base_name]
    return GainSet(
        hc=_section(HCGains, data.get("hc", {}), base.hc, f"{path} [hc]"),
        fc=_section(FCGains, data.get("fc", {}), base.fc, f"{path} [fc]"),
        gc=_section(GCGains, data.get("gc", {}), base.gc, f"{path} [gc]"),
    )


def gains_to_toml(gains: GainSet) -> str:
    """TOML text that :func:`load_gains` reads back to ``gains``."""
    lines = []
    for name in ("hc", "fc", "gc"):
        lines.append(f"[{name}]")
        section = getattr(gains, name)
        for f in dataclasses.fields(section):
            v = getattr(section, f.name)
            text = (
                "[" + ", ".join(repr(float(x)) for x in v) + "]"
                if isinstance(v, tuple)
                else repr(float(v))
            )
            lines.append(f"{f.name} = {text}")
        lines.append("")
    return "\n".join(lines)


# --- gains fit for motor lag (SPEC section 14) ------------------------------------------------

LAG_DAMPING = 0.5  # the criterion: every closed-loop pole damped at least this much


def lag_loop_damping(k_p: float, k_d: float, k_i: float, tau_s: float) -> float:
    """Smallest damping ratio of the poles of one PID-on-acceleration axis behind a lag.

    The axis is ``e'' = -(k_p e + k_d e' + k_i int e)`` with the command passing a first-order
    lag ``1 / (tau s + 1)``: ``tau s^4 + s^3 + k_d s^2 + k_p s + k_i = 0``.  Negative when a pole
    is unstable.  (The geometric controller's axes have this form: its accelerations are exact
    through the allocation, and the rotors add the lag.)
    """
    roots = np.roots([tau_s, 1.0, k_d, k_p, k_i])
    return float(np.min(-roots.real / np.maximum(np.abs(roots), 1e-300)))


def _best_damping(k_p: float, k_i: float, tau_s: float) -> tuple[float, float]:
    """(k_d, damping) maximising the smallest damping ratio for this k_p (golden section)."""
    lo, hi = 1e-3, 4.0 / tau_s
    f = lambda k: -lag_loop_damping(k_p, k, k_i, tau_s)  # noqa: E731
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(80):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = f(b)
    k = 0.5 * (lo + hi)
    return k, -f(k)


def fit_axis_for_lag(
    k_p: float, k_d: float, k_i: float, tau_s: float, damping: float = LAG_DAMPING
) -> tuple[float, float]:
    """``(k_p, k_d)`` of one axis fit for a lag ``tau_s``; ``k_i`` is kept.

    An axis whose poles are already damped by ``damping`` keeps its gains.  Otherwise the
    stiffness ``k_p`` is lowered to the largest value (at most the given one) for which some
    ``k_d`` damps every pole by ``damping``, and ``k_d`` is that value (bisection on ``k_p``).
    """
    if lag_loop_damping(k_p, k_d, k_i, tau_s) >= damping:
        return k_p, k_d
    k_best, z = _best_damping(k_p, k_i, tau_s)
    if z >= damping:  # a derivative gain alone suffices: the smallest one that does
        lo, hi = k_d, k_best
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if lag_loop_damping(k_p, mid, k_i, tau_s) >= damping else (mid, hi)
        return k_p, hi
    lo, hi = 0.0, k_p
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _best_damping(mid, k_i, tau_s)[1] >= damping:
            lo = mid
        else:
            hi = mid
    return lo, _best_damping(lo, k_i, tau_s)[0]


@functools.lru_cache(maxsize=64)
def fit_gc_for_lag(gains: GCGains, tau_s: float, damping: float = LAG_DAMPING) -> GCGains:
    """The geometric controller's gains with every axis fit for the lag (see
    :func:`fit_axis_for_lag`): position axes (k_p1, k_p2, k_p3) and attitude axes
    (k_r1, k_r2, k_r3)."""
    out: dict[str, list[float]] = {k: [] for k in ("k_p1", "k_p2", "k_r1", "k_r2")}
    for p, d, i in (("k_p1", "k_p2", "k_p3"), ("k_r1", "k_r2", "k_r3")):
        for axis in range(3):
            kp, kd = fit_axis_for_lag(
                getattr(gains, p)[axis], getattr(gains, d)[axis], getattr(gains, i)[axis],
                tau_s, damping,
            )  # fmt: skip
            out[p].append(round(kp, 3))
            out[d].append(round(kd, 3))
    fitted: dict[str, Any] = {k: tuple(v) for k, v in out.items()}
    return dataclasses.replace(gains, **fitted)


def lag_time_constant_s(vehicle: Any, control_hz: float) -> float:
    """The lag a controller must be fit for: the slowest rotor time constant (up or down)
    plus half a control period (the zero-order hold)."""
    taus = [max(r.time_constant_up_s, r.time_constant_down_s) for r in vehicle.rotors]
    return float(max(taus)) + 0.5 / control_hz


def fit_for_lag(gains: GainSet, tau_s: float, controller: str | None = None) -> GainSet:
    """``gains`` fit for a rotor lag ``tau_s``: the geometric controller's axes by
    :func:`fit_gc_for_lag`.  The hierarchical and flatness-based controllers keep theirs: with
    the thesis' gains every one of their flights in the actuator campaign stays stable behind
    the lag (docs/actuators.md).  ``controller``: the one that will fly; the fit (about 2 s
    of root finding, kept per process) is done only when it is the GC (or not given)."""
    if controller is not None and controller != "gc":
        return gains
    return dataclasses.replace(gains, gc=fit_gc_for_lag(gains.gc, tau_s))
