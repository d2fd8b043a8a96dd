"""Numeric option types: every number on the command line is checked where it is parsed.

An option declared with ``type=Number(...)`` answers a value it cannot take (not a number,
NaN, ±inf, or out of its range) with argparse's usage error, exit code 2, and a message that
names the option and the range, e.g. ``argument --mass-scale: must be > 0, got -1``.  No
option uses a bare ``float`` or ``int`` (a test walks the whole parser to keep it so).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Number:
    """A finite ``kind`` (``int`` or ``float``) in ``[low, high]``, either end open or absent."""

    kind: type = float
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    @property
    def __name__(self) -> str:  # argparse names the type in some of its messages
        return "integer" if self.kind is int else "number"

    def describe(self) -> str:
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return (
                f"in {'(' if self.low_open else '['}{lo:g}, {hi:g}{')' if self.high_open else ']'}"
            )
        if lo is not None:
            return f"{'>' if self.low_open else '>='} {lo:g}"
        if hi is not None:
            return f"{'<' if self.high_open else '<='} {hi:g}"
        return "finite"

    def __call__(self, text: str) -> int | float:
        try:
            value = self.kind(text)
        except (TypeError, ValueError):
            what = "an integer" if self.kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"must be {self.describe()}, got {text}")
        return value

    def accepts(self, value: float) -> bool:
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return not (
            self.high is not None and (value > self.high or (self.high_open and value == self.high))
        )

    def invalid_examples(self) -> list[str]:
        """Values this option must refuse: non-numbers, non-finite values, each broken bound."""
        out = ["abc", "nan", "inf", "-inf", ""]
        if self.kind is int:
            out.append("1.5")
        for bound, is_open, step in (
            (self.low, self.low_open, -1.0),
            (self.high, self.high_open, 1.0),
        ):
            if bound is None:
                continue
            out.append(f"{bound + step:g}")
            if is_open:
                out.append(f"{bound:g}")
        return out


@dataclass(frozen=True)
class Triple:
    """``X,Y,Z``: three finite numbers (a position in metres)."""

    unit: str = "metres"

    @property
    def __name__(self) -> str:
        return "X,Y,Z"

    def __call__(self, text: str) -> tuple[float, float, float]:
        parts = text.split(",")
        try:
            x, y, z = (float(v) for v in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected X,Y,Z in {self.unit}, got {text!r}"
            ) from None
        if not all(math.isfinite(v) for v in (x, y, z)):
            raise argparse.ArgumentTypeError(f"X,Y,Z must be finite, got {text!r}")
        return (x, y, z)

    def invalid_examples(self) -> list[str]:
        return ["abc", "1,2", "1,2,3,4", "nan,0,0", "0,inf,0", ""]


@dataclass(frozen=True)
class GeoPoint:
    """``LAT,LON,ALT_M``: a home position (degrees, degrees, metres AMSL), checked."""

    @property
    def __name__(self) -> str:
        return "LAT,LON,ALT_M"

    def __call__(self, text: str) -> tuple[float, float, float]:
        from mavlink_bridge.px4.telemetry import parse_home

        try:
            return parse_home(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    def invalid_examples(self) -> list[str]:
        return ["abc", "47,8", "91,8,400", "47,181,400", "nan,8,400", "0,0,0", ""]


@dataclass(frozen=True)
class SystemIds:
    """``ID[,ID...]``: MAVLink system ids (1-255)."""

    @property
    def __name__(self) -> str:
        return "ID,ID,..."

    def __call__(self, text: str) -> tuple[int, ...]:
        try:
            ids = tuple(int(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected system ids like 1,255, got {text!r}"
            ) from None
        bad = [i for i in ids if not (1 <= i <= 255)]
        if bad:
            raise argparse.ArgumentTypeError(f"system ids are 1-255, got {bad}")
        return ids

    def invalid_examples(self) -> list[str]:
        return ["abc", "1,,2", "0", "256", "1.5", ""]


FINITE = Number(float)
POSITIVE = Number(float, low=0.0, low_open=True)
NON_NEGATIVE = Number(float, low=0.0)
PROBABILITY = Number(float, low=0.0, high=1.0, high_open=True)
RATE_HZ = Number(float, low=1.0, high=1000.0)  # the MAVLink loops' range
SIM_RATE_HZ = Number(float, low=1.0, high=20000.0)  # RunConfig's range
SEED = Number(int, low=0)
COUNT = Number(int, low=1)
RT_PRIORITY = Number(int, low=0, high=99)
SPIN_WAIT_MS = Number(float, low=0.0, high=10.0)  # offboard --spin-wait-ms
PRESTREAM_S = Number(float, low=0.05, high=10.0)  # offboard --prestream-s
AGE_MS = Number(float, low=0.0, high=5000.0)  # offboard --max-odometry-age-ms
