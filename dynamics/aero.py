"""Rotor aerodynamics of Gazebo's multirotor motor model, as PX4's SITL plugin computes them.

Source: ``src/gazebo_motor_model.cpp`` of PX4-SITL_gazebo-classic,
``GazeboMotorModel::UpdateForcesAndMoments``.  Per rotor, with ``w`` its speed [rad/s],
``z`` its spin axis and ``v_a`` the air-relative velocity of the rotor's centre (the body's
velocity there, ``v + w_B x p``, minus the wind):

* thrust ``c_f u z`` scaled by ``clamp(1 - |v_a . z| / 25 m/s, 0, 1)`` (the plugin's linear
  loss of thrust with axial airspeed; the reaction torque is not scaled, as in the plugin);
* rotor drag ``F = -|w| rotorDragCoefficient v_perp``, applied at the rotor (so it also
  gives the moment ``p x F`` about the centre of mass), ``v_perp = v_a - (v_a . z) z``;
* rolling moment ``-|w| rollingMomentCoefficient v_perp`` (the plugin applies it without the
  turning-direction sign).

Everything here is in the body frame ``B`` and pure; :class:`~dynamics.simulator.Simulator`
evaluates it once per physics step from the state at the step's start, as Gazebo does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.model import VehicleModel

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

ZERO_THRUST_AIRSPEED_M_S = (
    25.0  # gazebo_motor_model.cpp: "at 25 m/s the rotor will not produce any force"
)


class RotorAero:
    """The motor model's aerodynamic terms for one vehicle (arrays built once)."""

    def __init__(self, vehicle: VehicleModel) -> None:
        rotors = vehicle.rotors
        self.P = np.array([r.position_m for r in rotors])  # (n, 3)
        self.Z = np.array([r.axis for r in rotors])  # (n, 3)
        self._c_f = np.array([r.thrust_coeff_n_per_hz2 for r in rotors])
        self._c_tau = np.array([r.torque_coeff_nm_per_hz2 for r in rotors])
        self.c_drag = np.array([r.rotor_drag_coeff for r in rotors])
        self.c_roll = np.array([r.rolling_moment_coeff for r in rotors])

    def wrench(self, u_hz2: Vec, v_B: Vec, w_B: Vec, wind_B: Vec) -> Vec:
        """Body wrench ``[f_B; tau_B]`` [N, N m] of rotors at ``u`` [Hz^2] moving through air.

        ``v_B``, ``w_B``: body velocity [m/s] and rate [rad/s]; ``wind_B``: wind [m/s], all in B.
        With no airspeed it equals the ideal allocation ``A u``.  Computed by the compiled
        kernel :func:`dynamics.kernels.rotor_aero_wrench` (tests/reference/aero_numpy.py holds
        the same terms in NumPy form, and a test checks both agree).
        """
        from dynamics.kernels import rotor_aero_wrench

        return rotor_aero_wrench(
            np.asarray(u_hz2, dtype=float), v_B, w_B, wind_B, self.P, self.Z, self._c_f,
            self._c_tau, self.c_drag, self.c_roll, ZERO_THRUST_AIRSPEED_M_S,
        )  # fmt: skip
