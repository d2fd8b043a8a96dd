"""Rotor actuators: ideal, or first-order lag on rotor speed, with optional speed saturation.

Commands and outputs are ``u = |w| w`` [Hz^2] (Hz = rev/s).  The lag acts on the speed
``w`` with separate up/down time constants (Gazebo/PX4 ``timeConstantUp/Down``) and is
integrated exactly for a command held over the step.  Saturation clamps the speed to
``[0, w_max]`` (unidirectional ESCs).  The thesis' numerical validation uses neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.allocation import u_to_speed_hz
from dynamics.vehicle import VehicleModel

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


@dataclass(frozen=True)
class MotorConfig:
    """Actuator switches.

    Attributes
    ----------
    lag : bool
        First-order speed lag with the URDF's time constants.
    saturate : bool
        Clamp rotor speeds to ``[0, w_max]``.
    """

    lag: bool = False
    saturate: bool = False


class Motors:
    """Stateful actuator bank of one vehicle at a fixed step ``dt_s``."""

    def __init__(self, vehicle: VehicleModel, config: MotorConfig, dt_s: float) -> None:
        self.config = config
        self.max_speed_hz = vehicle.max_speed_hz
        tau_up = np.array([r.time_constant_up_s for r in vehicle.rotors])
        tau_down = np.array([r.time_constant_down_s for r in vehicle.rotors])
        self._alpha_up = 1.0 - np.exp(-dt_s / tau_up)
        self._alpha_down = 1.0 - np.exp(-dt_s / tau_down)
        self.speed_hz = np.zeros(vehicle.n_rotors)
        self._w_max = np.array(self.max_speed_hz, dtype=float)
        self._up, self._down = self._alpha_up, self._alpha_down

    def reset(self, u_hz2: Vec) -> None:
        """Set the rotor speeds to those of ``u_hz2`` (e.g. 0 on the ground, hover in flight)."""
        self.speed_hz = self._clamp(u_to_speed_hz(np.asarray(u_hz2, dtype=float)))

    def _clamp(self, w_hz: Vec) -> Vec:
        if self.config.saturate:
            return np.clip(w_hz, 0.0, self.max_speed_hz)
        return w_hz

    def step(self, u_cmd_hz2: Vec) -> Vec:
        """Advance one step under command ``u_cmd_hz2``; returns the applied ``u`` [Hz^2]."""
        if not self.config.lag and not self.config.saturate:
            return np.asarray(u_cmd_hz2, dtype=float)
        from dynamics.kernels import motors_step

        u_out = np.empty(len(self._w_max))
        self.speed_hz = np.array(self.speed_hz, dtype=float)  # a fresh array: callers may keep one
        motors_step(
            np.asarray(u_cmd_hz2, dtype=float), self.speed_hz, self._w_max, self._up, self._down,
            self.config.saturate, self.config.lag, u_out,
        )  # fmt: skip
        return u_out
