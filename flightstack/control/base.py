"""The controller protocol every controller follows, and the shared helpers."""

from __future__ import annotations

from typing import Any, Protocol

from numpy.typing import NDArray

from dynamics.state import State
from flightstack.reference import Reference

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


class Controller(Protocol):
    """``reset`` once, then ``update`` at the control rate.

    ``update(t_s, state, ref)`` returns the rotor command ``u`` [Hz^2] (``u_i = |w_i| w_i``)
    and advances the controller's own states to ``t_s + dt_s``.
    """

    name: str
    dt_s: float

    def reset(self, t_s: float, state: State, ref: Reference) -> None: ...

    def update(self, t_s: float, state: State, ref: Reference) -> Vec: ...


class ControllerError(ValueError):
    """A controller that cannot be built as asked (bad gains, bad option)."""


def check_option(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ControllerError(f"{name} must be one of {allowed}, got {value!r}")
    return value
