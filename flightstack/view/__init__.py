"""Seeing a flight: a self-contained 3-D replay (meshcat in one HTML file) and a live view.

:mod:`~flightstack.view.flight` reads a flight from any log we write, :mod:`~.scene` turns it
into meshcat commands, :mod:`~.html` writes the page, :mod:`~.live` serves a running flight.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flightstack.view.flight import Flight, FlightError, read_flight


def write_replay(
    flight: Flight, out: str | Path, vehicle: Any = None, urdf: str | Path | None = None
) -> Path:
    """``out``: an HTML replay of ``flight`` for the vehicle of ``urdf`` (default HR01)."""
    from dynamics.vehicle import default_urdf_path, load_vehicle
    from flightstack.view.html import write_html
    from flightstack.view.scene import flight_scene

    urdf = Path(urdf) if urdf else default_urdf_path()
    vehicle = vehicle or load_vehicle(urdf)
    commands = flight_scene(flight, vehicle, urdf)
    title = f"{Path(flight.source).name}  ({vehicle.name})"
    for i, t_s in flight.failure_onsets():
        title += f"\nrotor {i + 1} failed at {t_s:.2f} s (black disc)"
    return write_html(out, commands, title)


__all__ = ["Flight", "FlightError", "read_flight", "write_replay"]
