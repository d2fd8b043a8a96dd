"""Gaussian measurement noise on the controller's feedback (thesis Table 4.12, SPEC 9).

Noise is zero mean, drawn from an injected ``numpy.random.Generator`` (seeded, reproducible),
added to position, ZYX Euler angles, velocity and angular velocity.  Every channel can be off
(variance 0) and the whole source is off when no :class:`MeasurementNoise` is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.state import State

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


@dataclass(frozen=True)
class NoiseConfig:
    """Per-axis variances; the defaults are the thesis' Table 4.12 (a MoCap system).

    Attributes
    ----------
    p_var_m2 : tuple
        Position variances [m^2].
    rpy_var_deg2 : tuple
        Roll, pitch, yaw variances [deg^2].
    v_var_m2_s2 : tuple
        Velocity variances [(m/s)^2].
    w_var_deg2_s2 : tuple
        Angular-velocity variances [(deg/s)^2].
    """

    p_var_m2: tuple[float, float, float] = (4.099e-7, 2.838e-7, 2.105e-8)
    rpy_var_deg2: tuple[float, float, float] = (0.0012, 0.0011, 0.0011)
    v_var_m2_s2: tuple[float, float, float] = (2.050e-6, 1.419e-6, 1.050e-7)
    w_var_deg2_s2: tuple[float, float, float] = (0.0024, 0.0022, 0.0022)

    def __post_init__(self) -> None:
        for name in ("p_var_m2", "rpy_var_deg2", "v_var_m2_s2", "w_var_deg2_s2"):
            vals = getattr(self, name)
            if len(vals) != 3 or not all(math.isfinite(x) and x >= 0 for x in vals):
                raise ValueError(f"{name} must be three non-negative variances, got {vals!r}")

    def std_devs(self) -> tuple[Vec, Vec, Vec, Vec]:
        """Standard deviations in SI units (m, rad, m/s, rad/s)."""
        deg = math.pi / 180.0
        return (
            np.sqrt(self.p_var_m2),
            np.sqrt(self.rpy_var_deg2) * deg,
            np.sqrt(self.v_var_m2_s2),
            np.sqrt(self.w_var_deg2_s2) * deg,
        )


class MeasurementNoise:
    """Adds seeded Gaussian noise to a :class:`~dynamics.state.State`."""

    def __init__(self, config: NoiseConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self._std = np.concatenate(config.std_devs())

    @property
    def std(self) -> Vec:
        """The 12 standard deviations in draw order: position, ZYX angles, velocity, rate."""
        return self._std.copy()

    def apply(self, state: State) -> State:
        """One draw of 12 standard normals, scaled; the compiled kernel
        :func:`dynamics.kernels.noisy_state` adds them (the attitude through its Euler angles)."""
        from dynamics.kernels import noisy_state

        n = self.rng.standard_normal(12) * self._std
        return State(
            *noisy_state(
                np.asarray(state.p_W, dtype=float), np.asarray(state.v_W, dtype=float),
                np.asarray(state.q_WB, dtype=float), np.asarray(state.w_B, dtype=float), n,
            )
        )  # fmt: skip
