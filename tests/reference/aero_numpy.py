"""The rotor aerodynamics in NumPy vector form, as dynamics/aero.py computed them before the
compiled kernel: an independent implementation the kernel is checked against."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.aero import ZERO_THRUST_AIRSPEED_M_S, RotorAero
from dynamics.model import VehicleModel

Vec = NDArray[Any]


class ReferenceRotorAero(RotorAero):
    """The same terms in NumPy vector form (the arrays built on top of RotorAero's data)."""

    def __init__(self, vehicle: VehicleModel) -> None:
        super().__init__(vehicle)
        c_f, c_tau = self._c_f, self._c_tau
        self.F_thrust = (c_f[:, None] * self.Z).T  # (3, n): force per unit u
        self.M_thrust = np.cross(self.P, c_f[:, None] * self.Z).T  # (3, n)
        self.M_react = (c_tau[:, None] * self.Z).T  # (3, n)
        skew = np.zeros((len(vehicle.rotors), 3, 3))
        for i, (x, y, z) in enumerate(self.P):
            skew[i] = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
        self._rate_to_v = -skew.reshape(-1, 3)  # (3n, 3): stacked w x p_i
        self._skew = skew

    def wrench(self, u_hz2: Vec, v_B: Vec, w_B: Vec, wind_B: Vec) -> Vec:
        """Body wrench ``[f_B; tau_B]`` [N, N m] of rotors at ``u`` [Hz^2] moving through air.

        ``v_B``, ``w_B``: body velocity [m/s] and rate [rad/s]; ``wind_B``: wind [m/s], all in B.
        With no airspeed it equals the ideal allocation ``A u``.
        """
        # (n, 3): air-relative velocity at each rotor
        v_a = (self._rate_to_v @ w_B).reshape(-1, 3) + (v_B - wind_B)
        axial = np.einsum("ij,ij->i", v_a, self.Z)
        scale = np.clip(1.0 - np.abs(axial) / ZERO_THRUST_AIRSPEED_M_S, 0.0, 1.0)
        v_perp = v_a - axial[:, None] * self.Z
        speed_rad_s = 2.0 * math.pi * np.sqrt(np.abs(u_hz2))
        drag = -(speed_rad_s * self.c_drag)[:, None] * v_perp  # (n, 3)
        rolling = -(speed_rad_s * self.c_roll)[:, None] * v_perp
        us = u_hz2 * scale
        f = self.F_thrust @ us + drag.sum(axis=0)
        tau = (
            self.M_thrust @ us
            + self.M_react @ u_hz2
            + np.einsum("ijk,ik->j", self._skew, drag)
            + rolling.sum(axis=0)
        )
        return np.concatenate([f, tau])
