"""Rotor failures injected into the plant: a rotor that stops, one stuck at its speed, one that
gives only a share of its thrust.

A failure acts where the real one would: ``off`` cuts the rotor's command (with the motor lag on,
the rotor spins down with its URDF time constant), ``stuck`` holds the rotor at the speed it had
when it failed whatever it is commanded, and ``efficiency`` k leaves the speed as commanded but
scales the rotor's thrust and drag torque (and, with the rotor aerodynamics, its drag and rolling
moment) by k, a damaged propeller.  The controller is not told: detecting the failure is its own
business (``docs`` and issue 27's items 3 and 4).

Text form, for the command line: ``N@T`` or ``N@T:KIND``, N the rotor's number (1-based, as the
URDF's ``rotor_N`` and PX4's motor instances count), T the time [s], KIND ``off`` (the default),
``stuck`` or a number in [0, 1) for the efficiency left (``3@5:0.5``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]

KINDS = ("off", "stuck", "efficiency")


@dataclass(frozen=True)
class RotorFailure:
    """One rotor's failure: ``rotor`` (0-based index), from time ``t_s``, of ``kind``;
    ``efficiency`` is the share of thrust left for the kind ``efficiency``."""

    rotor: int
    t_s: float
    kind: str = "off"
    efficiency: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.rotor, bool) or not isinstance(self.rotor, int) or self.rotor < 0:
            raise ValueError(f"rotor must be an index >= 0, got {self.rotor!r}")
        if not (math.isfinite(self.t_s) and self.t_s >= 0.0):
            raise ValueError(f"the failure time must be a time >= 0 s, got {self.t_s!r}")
        if self.kind not in KINDS:
            raise ValueError(f"failure kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "efficiency" and not 0.0 <= self.efficiency < 1.0:
            raise ValueError(
                f"the efficiency left must be in [0, 1) (1 is no failure), got {self.efficiency!r}"
            )

    def text(self) -> str:
        """The command-line form (``N@T[:KIND]``)."""
        kind = f"{self.efficiency:g}" if self.kind == "efficiency" else self.kind
        return f"{self.rotor + 1}@{self.t_s:g}:{kind}"


def parse_rotor_failure(text: str, n_rotors: int | None = None) -> RotorFailure:
    """``N@T[:KIND]`` as a :class:`RotorFailure`; a ValueError names what is wrong."""
    usage = (
        "expected N@T or N@T:KIND (rotor number from 1, time in s, KIND off, stuck or the "
        "efficiency left in [0, 1)), e.g. 2@5, 2@5:stuck, 2@5:0.5"
    )
    head, _, kind = str(text).strip().partition(":")
    number, at, time_text = head.partition("@")
    if not at:
        raise ValueError(f"rotor failure {text!r}: {usage}")
    try:
        rotor = int(number)
        t_s = float(time_text)
    except ValueError:
        raise ValueError(f"rotor failure {text!r}: {usage}") from None
    if rotor < 1 or (n_rotors is not None and rotor > n_rotors):
        have = f" (the vehicle has rotors 1 to {n_rotors})" if n_rotors is not None else ""
        raise ValueError(f"rotor failure {text!r}: no rotor {rotor}{have}")
    kind = kind.strip() or "off"
    efficiency = 0.0
    if kind not in ("off", "stuck"):
        try:
            efficiency = float(kind)
        except ValueError:
            raise ValueError(f"rotor failure {text!r}: unknown kind {kind!r}; {usage}") from None
        kind = "efficiency"
    return RotorFailure(rotor - 1, t_s, kind, efficiency)


class RotorFailures:
    """The failures of one plant as they happen: which have begun, the speeds the stuck ones hold
    and the thrust share each rotor has left (pure bookkeeping;
    :class:`~dynamics.simulator.Simulator` applies it)."""

    def __init__(self, n_rotors: int, planned: tuple[RotorFailure, ...] = ()) -> None:
        for f in planned:
            if f.rotor >= n_rotors:
                raise ValueError(
                    f"rotor failure {f.text()}: no rotor {f.rotor + 1} (the vehicle has rotors 1 "
                    f"to {n_rotors})"
                )
        self.n = n_rotors
        self.pending = sorted(planned, key=lambda f: f.t_s)
        self.active: dict[int, RotorFailure] = {}
        self.held_u = np.zeros(n_rotors)  # a stuck rotor's command [Hz^2], from its speed
        self.began_at: dict[int, float] = {}

    @property
    def any(self) -> bool:
        """Whether a failure is planned or active (the plant then steps one step at a time)."""
        return bool(self.pending or self.active)

    def due(self, t_s: float) -> list[RotorFailure]:
        """The planned failures that begin at or before ``t_s``, taken off the plan."""
        out = []
        while self.pending and self.pending[0].t_s <= t_s + 1e-9:
            out.append(self.pending.pop(0))
        return out

    def begin(self, f: RotorFailure, t_s: float, speed_hz: float) -> None:
        """``f`` happens now; a stuck rotor keeps ``speed_hz``."""
        self.active[f.rotor] = f
        self.began_at[f.rotor] = t_s
        self.held_u[f.rotor] = abs(speed_hz) * speed_hz

    def clear(self, rotor: int | None = None) -> None:
        """The rotor (every rotor with ``None``) works again."""
        for i in [rotor] if rotor is not None else list(self.active):
            self.active.pop(i, None)
            self.began_at.pop(i, None)

    def command(self, u_cmd_hz2: Vec) -> Vec:
        """What reaches the motors of a command: 0 for a stopped rotor, the held speed for a
        stuck one (``u_cmd_hz2`` itself when no rotor has failed)."""
        if not self.active:
            return u_cmd_hz2
        u = np.array(u_cmd_hz2, dtype=float)
        for i, f in self.active.items():
            if f.kind == "off":
                u[i] = 0.0
            elif f.kind == "stuck":
                u[i] = self.held_u[i]
        return u

    def efficiency(self) -> Vec:
        """Each rotor's share of its thrust left (1 for a working or stopped one: a stopped
        rotor's loss is in its command)."""
        eff = np.ones(self.n)
        for i, f in self.active.items():
            if f.kind == "efficiency":
                eff[i] = f.efficiency
        return eff

    def mask(self) -> int:
        """Bit i set for each failed rotor i (PX4's motor failure mask)."""
        return sum(1 << i for i in self.active)
