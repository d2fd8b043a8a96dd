from __future__ import annotations

from pathlib import Path

import pytest

from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle

DATA = Path(__file__).parent / "data"


def _heavy_seconds(item: pytest.Item) -> float:
    mark = item.get_closest_marker("heavy")
    return 0.0 if mark is None else float(mark.kwargs["seconds"])


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The heavy tests first, the longest first (a stable sort: the rest keep their order).
    pytest-xdist hands the first items out to its workers in turn, so the long ones share out
    over both workers at the start instead of one worker running a minute-long test at the
    end while the other idles."""
    items.sort(key=lambda item: -_heavy_seconds(item))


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
