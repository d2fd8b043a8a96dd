from __future__ import annotations

from pathlib import Path

import pytest

from dynamics.vehicle import VehicleModel, default_urdf_path, load_vehicle

DATA = Path(__file__).parent / "data"


def _heavy_seconds(item: pytest.Item) -> float:
    mark = item.get_closest_marker("heavy")
    return 0.0 if mark is None else float(mark.kwargs["seconds"])


def _workers(config: pytest.Config) -> int:
    """How many pytest-xdist workers share the run (1 without xdist): a worker is told in its
    ``workerinput``; the controller has the ``-n`` option."""
    worker = getattr(config, "workerinput", None)
    n = worker.get("workercount") if worker else getattr(config.option, "numprocesses", None)
    return n if isinstance(n, int) and n > 1 else 1


@pytest.hookimpl(trylast=True)  # after -m and -k have deselected: the blocks are of what runs
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The heavy tests at the start of each worker's share, the rest in their order.

    pytest-xdist's worksteal scheduling (the Makefile's) hands each of the k workers a
    contiguous block of the tests at the start (``len // k`` of what is left, in turn) and
    lets an idle worker take the second half of another's queue. So the heavy tests are
    shared out over the k blocks, longest first to the lightest block, and each block begins
    with its own: no worker runs them one after another, none is left with one at the end."""
    heavy = sorted((it for it in items if _heavy_seconds(it) > 0), key=_heavy_seconds, reverse=True)
    if not heavy:
        return
    rest = [it for it in items if _heavy_seconds(it) == 0]
    k = min(_workers(config), len(heavy))
    groups: list[list[pytest.Item]] = [[] for _ in range(k)]
    for it in heavy:
        min(groups, key=lambda g: sum(map(_heavy_seconds, g))).append(it)
    ordered: list[pytest.Item] = []
    left, todo = len(items), iter(rest)
    for i, group in enumerate(groups):
        size = left // (k - i)  # the block xdist will hand worker i
        ordered += group + [next(todo) for _ in range(max(0, size - len(group)))]
        left -= size
    ordered += list(todo)
    items[:] = ordered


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
