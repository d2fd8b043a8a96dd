"""Controllers: one protocol (:class:`~flightstack.control.base.Controller`), one file each."""

from __future__ import annotations

from typing import Any

import numpy as np

from dynamics.allocation import Allocation, BoundedAllocation, shared_allocation
from dynamics.vehicle import VehicleModel
from flightstack.control.base import Controller, ControllerError
from flightstack.control.fc import FlatnessController
from flightstack.control.gains import GainSet
from flightstack.control.gc import GeometricController
from flightstack.control.hc import HC_VARIANTS, HCOptions, HierarchicalController

CONTROLLERS = ("hc", "hc-revised", "hc-original", "fc", "gc")


def make_controller(
    name: str,
    vehicle: VehicleModel,
    gains: GainSet,
    dt_s: float,
    allocation: Allocation | None = None,
    **options: Any,
) -> Controller:
    """Build controller ``name`` for ``vehicle``; unknown options are errors.

    Options: for the HC family those of :class:`~flightstack.control.hc.HCOptions` (except
    ``variant``); for ``fc``: ``schedule``.  ``g_m_s2`` is accepted by all.  ``allocation``
    is the vehicle's shared :class:`~dynamics.allocation.Allocation` (built when omitted).
    """
    g = options.pop("g_m_s2", None)
    protect = bool(options.pop("protection", False))
    allocation = shared_allocation(vehicle, allocation)
    extra: dict[str, Any] = {"allocation": allocation}
    if protect:
        u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
        extra["bounded"] = BoundedAllocation(allocation, u_max)
    if g is not None:
        extra["g_m_s2"] = g
    if name in HC_VARIANTS:
        try:
            opts = HCOptions(variant=name, **options)
        except TypeError as exc:
            raise ControllerError(f"{name}: {exc}") from exc
        return HierarchicalController(vehicle, gains.hc, dt_s, opts, **extra)
    if name == "fc":
        schedule = bool(options.pop("schedule", False))
        if options:
            raise ControllerError(f"fc: unknown options {sorted(options)}; fc takes schedule")
        return FlatnessController(vehicle, gains.fc, dt_s, schedule=schedule, **extra)
    if name == "gc":
        if options:
            raise ControllerError(f"gc: unknown options {sorted(options)}")
        return GeometricController(vehicle, gains.gc, dt_s, **extra)
    raise ControllerError(f"unknown controller {name!r}; choose one of {CONTROLLERS}")


__all__ = ["CONTROLLERS", "Controller", "ControllerError", "make_controller"]
