from __future__ import annotations

from pathlib import Path

import pytest

from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def hr01_path() -> Path:
    return default_urdf_path()


@pytest.fixture(scope="session")
def hr01(hr01_path: Path) -> VehicleModel:
    return load_vehicle(hr01_path)


@pytest.fixture(scope="session")
def erd_robots() -> Path:
    """example-robot-data's robots folder, from the installed package (not a copy)."""
    from dynamics.foreign import example_robot_data_robots

    return example_robot_data_robots()
