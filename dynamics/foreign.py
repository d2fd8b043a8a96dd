"""Locating foreign vehicle descriptions shipped by installed packages."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from dynamics.vehicle import UrdfError


def example_robot_data_robots() -> Path:
    """The ``robots`` folder of the installed, data-only ``example-robot-data`` package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise UrdfError(
            "example-robot-data is not installed (pip install example-robot-data)"
        ) from exc
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not path.is_dir():
        raise UrdfError(f"example-robot-data is installed but {path} does not exist")
    return path
