"""The PX4 airframe of a fully-actuated URDF: CA_* control-allocation parameters.

PX4's ActuatorEffectivenessRotors (``src/modules/control_allocator/ActuatorEffectiveness/
ActuatorEffectivenessRotors.cpp``) builds, per rotor i with position ``p`` (CA_ROTORi_PX/PY/PZ,
m), unit thrust axis ``a`` (CA_ROTORi_AX/AY/AZ), thrust coefficient CT and moment ratio KM,
all in the FRD body frame, the columns::

    force  = CT * a
    moment = CT * (p x a) - CT * KM * a

per unit of normalised rotor thrust in [0, 1].  Our model (:mod:`dynamics.allocation`) has,
in the FLU body frame, force ``c_f a u`` and moment ``c_f (p x a) u + c_tau a u`` per command
``u = w^2`` [Hz^2] with ``u <= u_max``.  With ``x = u / u_max`` the two agree when::

    CT = c_f u_max          (N at full output; thrust = CT x, with THR_MDL_FAC = 1 the motor
                             output is sqrt(x) = w / w_max, what HIL_ACTUATOR_CONTROLS carries)
    KM = -c_tau / c_f       (positive for a rotor turning counter-clockwise about its axis)

and FLU -> FRD flips y and z of every vector (a proper rotation, so ``p x a`` maps the same
way).  PX4 numbers rotors from 0; rotor index i is the URDF's i-th rotor (``rotor_{i+1}``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.allocation import check_full_actuation
from dynamics.frames import flu_to_frd
from dynamics.model import VehicleModel

# MAV_TYPE by rotor count (MAVLink's MAV_TYPE enum); other counts are generic multirotors.
_MAV_TYPES = {
    3: mavlink2.MAV_TYPE_TRICOPTER,
    4: mavlink2.MAV_TYPE_QUADROTOR,
    6: mavlink2.MAV_TYPE_HEXAROTOR,
    8: mavlink2.MAV_TYPE_OCTOROTOR,
    12: mavlink2.MAV_TYPE_DODECAROTOR,
}


def mav_type(n_rotors: int) -> int:
    """The MAV_TYPE a PX4 multicopter with ``n_rotors`` reports (hexarotor for HR01)."""
    return _MAV_TYPES.get(n_rotors, mavlink2.MAV_TYPE_GENERIC_MULTIROTOR)


@dataclass(frozen=True)
class RotorParams:
    """One rotor's CA_ROTORn_* values (FRD body frame, PX4 units)."""

    position_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    ct_n: float
    km_m: float


def rotor_params(vehicle: VehicleModel) -> list[RotorParams]:
    """CA_ROTORn_* of every rotor of ``vehicle``; refuses an under-actuated one."""
    check_full_actuation(vehicle)
    out = []
    for r in vehicle.rotors:
        p = flu_to_frd(np.asarray(r.position_m, dtype=float))
        a = flu_to_frd(np.asarray(r.axis, dtype=float))
        a = a / float(np.linalg.norm(a))
        ct = r.thrust_coeff_n_per_hz2 * r.max_u_hz2
        km = -r.torque_coeff_nm_per_hz2 / r.thrust_coeff_n_per_hz2
        out.append(
            RotorParams(
                (float(p[0]) + 0.0, float(p[1]) + 0.0, float(p[2]) + 0.0),
                (float(a[0]) + 0.0, float(a[1]) + 0.0, float(a[2]) + 0.0),
                float(ct),
                float(km),
            )
        )
    return out


def airframe_values(vehicle: VehicleModel) -> dict[str, float | int]:
    """MAV_TYPE, CA_AIRFRAME, CA_METHOD, THR_MDL_FAC, CA_ROTOR_COUNT and CA_ROTORn_* values."""
    rotors = rotor_params(vehicle)
    if len(rotors) > 12:
        raise ValueError(f"PX4's control allocator takes at most 12 rotors, got {len(rotors)}")
    values: dict[str, float | int] = {
        "MAV_TYPE": mav_type(len(rotors)),
        "CA_AIRFRAME": 0,  # multirotor: rotors only, geometry from CA_ROTORn_*
        "CA_METHOD": 0,  # pseudo-inverse without the multirotor desaturation
        "CA_ROTOR_COUNT": len(rotors),
        "THR_MDL_FAC": 1.0,  # thrust ~ output^2: the URDF's thrust ~ w^2 with w ~ output
    }
    for i, r in enumerate(rotors):
        for name, value in zip(("PX", "PY", "PZ"), r.position_m):
            values[f"CA_ROTOR{i}_{name}"] = value
        for name, value in zip(("AX", "AY", "AZ"), r.axis):
            values[f"CA_ROTOR{i}_{name}"] = value
        values[f"CA_ROTOR{i}_CT"] = r.ct_n
        values[f"CA_ROTOR{i}_KM"] = r.km_m
    return values
