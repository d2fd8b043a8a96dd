"""The vehicle model: frozen rotor and rigid-body data, and the errors of a bad vehicle.

Pure data with no parsing: :mod:`dynamics.vehicle` builds a :class:`VehicleModel` from a URDF,
:mod:`dynamics.allocation` derives the allocation matrices from it.  Keeping the model apart
from the loader lets both import it without importing each other.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


class VehicleModelError(ValueError):
    """A vehicle description that cannot be flown; the message says what and how to fix it."""


class UrdfError(VehicleModelError):
    """A malformed or incomplete URDF (or rotor side file)."""


class UnderActuatedError(VehicleModelError):
    """The rotor geometry cannot assign force and moment independently."""


@dataclass(frozen=True, eq=False)
class Rotor:
    """One fixed rotor, in the body frame ``B``.

    Attributes
    ----------
    name : str
        URDF link name.
    position_m : ndarray (3,)
        Rotor centre ``p_Pi`` in ``B`` [m].
    R_BP : ndarray (3, 3)
        Rotor frame orientation ``R_Pi`` in ``B``.
    axis : ndarray (3,)
        Spin axis ``z_Pi = R_Pi e3`` in ``B`` (unit).
    thrust_coeff_n_per_hz2 : float
        ``c_f``: thrust along ``axis`` per unit ``u = |w| w`` [N/Hz^2], Hz = rev/s.
    torque_coeff_nm_per_hz2 : float
        Signed ``c_tau``: reaction torque along ``axis`` per unit ``u`` [N m/Hz^2].  Positive
        for a ``cw`` rotor (it spins about ``-axis``; its drag torque points along ``+axis``).
    turning_direction : str
        ``"cw"`` or ``"ccw"`` about ``+axis`` (Gazebo/PX4 motor-model convention).
    max_speed_hz : float
        Speed limit ``w_max`` [rev/s].
    time_constant_up_s, time_constant_down_s : float
        First-order motor lag time constants [s].
    rotor_drag_coeff : float
        Gazebo's ``rotorDragCoefficient``: drag force ``-|w| c v_perp`` [N per (rad/s)(m/s)]
        against the rotor's air-relative velocity across its axis (0 when the URDF has none).
    rolling_moment_coeff : float
        Gazebo's ``rollingMomentCoefficient``: moment ``-|w| c v_perp`` [N m per (rad/s)(m/s)].
    """

    name: str
    position_m: Vec
    R_BP: Vec
    axis: Vec
    thrust_coeff_n_per_hz2: float
    torque_coeff_nm_per_hz2: float
    turning_direction: str
    max_speed_hz: float
    time_constant_up_s: float
    time_constant_down_s: float
    rotor_drag_coeff: float = 0.0
    rolling_moment_coeff: float = 0.0

    @property
    def max_u_hz2(self) -> float:
        """Largest command ``u_max = w_max^2`` [Hz^2]."""
        return self.max_speed_hz**2


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """Rigid multirotor with fixed rotors, read from a URDF.

    Attributes
    ----------
    name : str
        Robot name from the URDF.
    source : str
        Path of the URDF it came from.
    base_link : str
        Name of the body link (the free-flyer body).
    mass_kg : float
        Total mass [kg].
    inertia_kg_m2 : ndarray (3, 3)
        Inertia about the centre of mass, in ``B`` [kg m^2].
    rotors : tuple of Rotor
        Rotors sorted by their number.
    """

    name: str
    source: str
    base_link: str
    mass_kg: float
    inertia_kg_m2: Vec
    rotors: tuple[Rotor, ...]

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def max_speed_hz(self) -> Vec:
        """Per-rotor speed limits [rev/s] (a fresh array: callers may change it)."""
        return self._max_speed_hz.copy()

    @functools.cached_property
    def _max_speed_hz(self) -> Vec:
        return np.array([r.max_speed_hz for r in self.rotors])

    def with_turning_directions_flipped(self) -> VehicleModel:
        """The same vehicle with every rotor's spin reversed (the other spin pairing)."""
        flipped = tuple(
            dataclasses.replace(
                r,
                turning_direction="ccw" if r.turning_direction == "cw" else "cw",
                torque_coeff_nm_per_hz2=-r.torque_coeff_nm_per_hz2,
            )
            for r in self.rotors
        )
        return dataclasses.replace(self, rotors=flipped)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> VehicleModel:
        """The same geometry with mass and inertia scaled (plant-vs-model mismatch)."""
        for label, s in (("mass_scale", mass_scale), ("inertia_scale", inertia_scale)):
            if not (math.isfinite(s) and s > 0.0):
                raise VehicleModelError(f"{label} must be a positive number, got {s!r}")
        return dataclasses.replace(
            self,
            mass_kg=self.mass_kg * mass_scale,
            inertia_kg_m2=frozen_array(self.inertia_kg_m2 * inertia_scale),
        )


def frozen_array(a: Vec) -> Vec:
    """A read-only float copy of ``a``."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
