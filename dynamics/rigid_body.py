"""Free-flyer rigid-body dynamics on Pinocchio.

The Pinocchio model has one free-flyer joint carrying the vehicle's spatial inertia.  Its
configuration is ``q = [p_W, quat_xyzw]`` and its velocity ``v = [v_B, w_B]`` is expressed in the
body frame.  The rotor wrench ``[f_B; tau_B]`` acts on the free-flyer joint; for a free-flyer
joint the generalized force *is* the spatial force in the joint (body) frame, so it is passed as
``tau`` to ``pin.aba`` -- the same result as ``fext`` on joint 1 (a test checks both), at a
third of the call cost.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from dynamics.vehicle import VehicleModel

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

STANDARD_GRAVITY_M_S2 = 9.81
"""The thesis' g (Table 4.1)."""


def build_pinocchio_model(
    vehicle: VehicleModel, g_m_s2: float = STANDARD_GRAVITY_M_S2
) -> pin.Model:
    """A one-body free-flyer model with the vehicle's mass and inertia, gravity ``-g e3``."""
    model = pin.Model()
    model.name = vehicle.name
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root_joint")
    inertia = pin.Inertia(vehicle.mass_kg, np.zeros(3), np.array(vehicle.inertia_kg_m2))
    model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([0.0, 0.0, -g_m_s2]), np.zeros(3))
    return model


class RigidBody:
    """Forward dynamics of the free-flyer: ``a = aba(q, v, wrench_B)``.

    Parameters
    ----------
    vehicle : VehicleModel
        Mass and inertia of the plant (already scaled for a mismatch study).
    g_m_s2 : float
        Gravity [m/s^2].
    force_W_n : ndarray (3,), optional
        Constant world-frame force at the centre of mass [N].  For a single body it is a
        uniform acceleration ``f_W / m``, so it is folded into Pinocchio's gravity vector.
    """

    def __init__(
        self,
        vehicle: VehicleModel,
        g_m_s2: float = STANDARD_GRAVITY_M_S2,
        force_W_n: Vec | None = None,
    ) -> None:
        self.model = build_pinocchio_model(vehicle, g_m_s2)
        if force_W_n is not None:
            extra = np.asarray(force_W_n, dtype=float) / vehicle.mass_kg
            self.model.gravity = pin.Motion(self.model.gravity.linear + extra, np.zeros(3))
        self.data = self.model.createData()

    def acceleration(self, q: Vec, v: Vec, wrench_B: Vec) -> Vec:
        """Spatial acceleration ``dv/dt`` (body frame, 6) under the body wrench ``[f; tau]``."""
        return pin.aba(self.model, self.data, q, v, wrench_B).copy()

    def integrate(self, q: Vec, dq: Vec) -> Vec:
        """``q (+) dq`` on SE(3)."""
        return pin.integrate(self.model, q, dq)
