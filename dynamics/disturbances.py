"""Plant-vs-model mismatch and constant external disturbances (thesis section 4.3, SPEC 9)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


def _vec3(value: object, label: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{label} must be three finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class PlantMismatch:
    """Scale factors applied to the plant only; the controller keeps the URDF values.

    Attributes
    ----------
    mass_scale : float
        Plant mass = URDF mass x ``mass_scale`` (thesis: 1.10, 1.15, 1.20).
    inertia_scale : float
        Plant inertia = URDF inertia x ``inertia_scale``.
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("mass_scale", "inertia_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class ConstantWrench:
    """Constant disturbance: a world-frame force at the CoM and a body-frame torque.

    Attributes
    ----------
    force_W_n : tuple of 3 floats
        Force in the world frame [N] (thesis: ``[a, a, 0]``, a = 0.1 ... 0.5).
    torque_B_nm : tuple of 3 floats
        Torque in the body frame [N m] (thesis: ``[b, b, b]``, b = 0.5, 0.75, 1).
    """

    force_W_n: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    torque_B_nm: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_W_n", _vec3(self.force_W_n, "force_W_n"))
        object.__setattr__(self, "torque_B_nm", _vec3(self.torque_B_nm, "torque_B_nm"))

    @classmethod
    def thesis(cls, force_n: float = 0.0, torque_nm: float = 0.0) -> ConstantWrench:
        """The thesis' pattern: force ``[a, a, 0]`` N and torque ``[b, b, b]`` N m."""
        return cls((force_n, force_n, 0.0), (torque_nm, torque_nm, torque_nm))
