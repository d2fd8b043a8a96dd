"""Controller gains: frozen, validated, with the thesis presets and a TOML loader.

Presets
-------
``numerical``
    Thesis Table 4.2 (HC) and Table 4.9 (GC gains, FC weights): the Simulink validation.
``physics``
    Thesis Table 4.17 (HC, FC) for the physics-based flight NT03.  Table 4.17 gives no GC
    gains, so the GC keeps Table 4.9's.

A gains file is TOML with optional ``base = "numerical"|"physics"`` and tables ``[hc]``,
``[fc]``, ``[gc]`` holding any subset of the fields below; unknown keys and negative values
are errors that name the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
