"""The flight computer's install: the package as a wheel (not editable), and the flight
commands without the optional dependencies (pyproject.toml's extras).

Without the extras is stood in for by a ``sitecustomize`` on ``PYTHONPATH`` that refuses to
import them, in every process of the run (the two of a MAVLink flight included): what the
commands need beyond the core dependencies shows up as a failure, and what needs an extra
must say which.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LEFT_OUT = ("matplotlib", "tqdm", "dask", "distributed", "pyarrow", "optuna", "meshcat")

SITECUSTOMIZE = f'''
import sys


class _LeftOut:
    """The optional dependencies, as the flight computer's install lacks them."""

    names = {set(LEFT_OUT)!r}

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None


sys.meta_path.insert(0, _LeftOut())
'''

# a lockstep NT03 flight of the installed package, its two processes started by the package
FLIGHT = """
import json, sys, tempfile
from pathlib import Path
import flightstack
from flightstack.runtime.two_process import mavlink_flight
with tempfile.TemporaryDirectory() as d:
    result, events, wall = mavlink_flight(Path(d), duration_s=float(sys.argv[1]))
print(json.dumps({"kpi": result["kpi"], "package": flightstack.__file__}))
"""


def _env(*path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in path)
    return env


def _run(args: list[str], env: dict[str, str], cwd: Path, timeout_s: float = 600.0):
    return subprocess.run(
        [sys.executable, *args], env=env, cwd=cwd, capture_output=True, text=True,
        timeout=timeout_s,
    )  # fmt: skip


def _pip(cwd: Path, *args: str) -> None:
    p = _run(["-m", "pip", *args], dict(os.environ), cwd)
    assert p.returncode == 0, p.stderr[-2000:]


def test_the_flight_commands_need_no_extra_and_the_others_name_theirs(tmp_path):
    blocker = tmp_path / "without_extras"
    blocker.mkdir()
    (blocker / "sitecustomize.py").write_text(SITECUSTOMIZE)
    env = _env(blocker, ROOT)
    probe = _run(["-c", "import matplotlib"], env, tmp_path)
    assert probe.returncode != 0 and "No module named 'matplotlib'" in probe.stderr
    for cmd in (
        ["inspect", "--json"],
        ["px4-params", "--format", "airframe"],
        ["sim", "--task", "nt01", "--duration-s", "1", "--csv", str(tmp_path / "run.csv")],
    ):
        p = _run(["-m", "flightstack", *cmd], env, tmp_path)
        assert p.returncode == 0, (cmd, p.stderr[-2000:])
    flight = _run(["-c", FLIGHT, "8"], env, tmp_path)
    assert flight.returncode == 0, flight.stderr[-3000:]
    assert json.loads(flight.stdout.splitlines()[-1])["kpi"]["ep_norm_m"] < 0.1
    for cmd, extra in (
        (["experiments", "thesis", "--quick", "--out", str(tmp_path / "t")], "campaign"),
        (
            ["sim", "--task", "nt01", "--duration-s", "1", "--plot", str(tmp_path / "a.png")],
            "plots",
        ),
        (["replay", str(tmp_path / "run.csv")], "view"),
    ):
        p = _run(["-m", "flightstack", *cmd], env, tmp_path)
        assert p.returncode == 2, (cmd, p.stderr[-2000:])
        assert f"pip install 'hr01-flightstack[{extra}]'" in p.stderr, (cmd, p.stderr[-2000:])


@pytest.mark.heavy(seconds=57)
def test_a_wheel_installed_as_on_a_flight_computer_finds_its_files_and_flies(tmp_path):
    """``pip install`` of the wheel (no editable link to this checkout): the URDF comes from
    the package's data, and inspect, sim and a lockstep flight run from the installed copy,
    whose kernels compile on their first run (before any link opens)."""
    wheels, site = tmp_path / "wheels", tmp_path / "site"
    _pip(tmp_path, "wheel", "--no-deps", "--quiet", "-w", str(wheels), str(ROOT))
    (wheel,) = wheels.glob("hr01_flightstack-*.whl")
    _pip(tmp_path, "install", "--no-deps", "--quiet", "--target", str(site), str(wheel))
    assert (site / "dynamics" / "data" / "hr01.urdf").is_file()
    assert not (site / "dynamics" / "data" / "hr01.urdf").is_symlink()  # a copy, not a link
    env = _env(site)
    where = _run(
        ["-c", "import dynamics.vehicle as v; print(v.default_urdf_path())"], env, tmp_path
    )
    assert where.returncode == 0 and where.stdout.strip().startswith(str(site)), where
    inspect = _run(["-m", "flightstack", "inspect", "--json"], env, tmp_path)
    assert inspect.returncode == 0, inspect.stderr[-2000:]
    hover = json.loads(inspect.stdout)
    assert hover  # the allocation of the URDF the wheel carries
    sim = _run(["-m", "flightstack", "sim", "--duration-s", "1"], env, tmp_path)
    assert sim.returncode == 0, sim.stderr[-2000:]
    flight = _run(["-c", FLIGHT, "8"], env, tmp_path)
    assert flight.returncode == 0, flight.stderr[-3000:]
    out = json.loads(flight.stdout.splitlines()[-1])
    assert out["package"].startswith(str(site)) and out["kpi"]["ep_norm_m"] < 0.1
