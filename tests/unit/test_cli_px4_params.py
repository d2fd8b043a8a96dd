"""``flightstack px4-params`` as a user runs it, and its file read back by the vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.allocation import Allocation
from dynamics.vehicle import load_vehicle
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.param_files import ParamFileError, apply_param_file, read_param_file
from mavlink_bridge.px4.params import INT32, REAL32, vehicle_params
from tests.helpers import multirotor_urdf, write
from tests.unit.test_cli_inspect import run
from tests.unit.test_px4 import _px4_effectiveness  # PX4's formula, written once


@pytest.mark.parametrize(
    ("urdf", "n"),
    [(None, 6), ("tilt30", 6), ("octo", 8)],
    ids=["hr01", "tilt30", "octorotor"],
)
@pytest.mark.parametrize("fmt", ["qgc", "airframe"])
def test_the_written_file_rebuilds_the_allocation_in_frd(tmp_path, urdf, n, fmt):
    args = ["px4-params", "--format", fmt, "--out", str(tmp_path / f"p.{fmt}")]
    if urdf == "tilt30":
        args.insert(1, str(write(tmp_path, multirotor_urdf(alpha_deg=30.0, beta_deg=0.0))))
    elif urdf == "octo":
        args.insert(1, str(write(tmp_path, multirotor_urdf(n=8, alpha_deg=20.0, beta_deg=5.0))))
    out = run(*args)
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stderr
    text = (tmp_path / f"p.{fmt}").read_text()
    if fmt == "qgc":
        assert text.startswith("# Onboard parameters")
        assert "1\t1\tCA_ROTOR0_PX\t" in text and "1\t1\tCA_AIRFRAME\t0\t6" in text
    else:
        assert text.startswith("#!/bin/sh") and "param set-default CA_METHOD 0" in text
    assert "HRV_" not in text  # the simulator's own knobs are not PX4 parameters
    values = {k: v for k, (v, _) in read_param_file(tmp_path / f"p.{fmt}").items()}
    assert values["CA_ROTOR_COUNT"] == n and values["CA_AIRFRAME"] == 0
    assert values["COM_OF_LOSS_T"] == pytest.approx(0.5) and values["COM_OBL_RC_ACT"] == 4
    vehicle = load_vehicle(args[1] if urdf else _hr01())
    A = Allocation(vehicle).A * np.array([r.max_u_hz2 for r in vehicle.rotors])
    D = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])  # FLU -> FRD on force and moment
    np.testing.assert_allclose(_px4_effectiveness(values), D @ A, rtol=2e-8, atol=1e-8)


def _hr01():
    from dynamics.vehicle import default_urdf_path

    return default_urdf_path()


def test_an_under_actuated_urdf_is_refused_as_inspect_refuses_it(tmp_path):
    flat = write(tmp_path, multirotor_urdf(alpha_deg=0, beta_deg=0))
    out = run("px4-params", str(flat), "--out", str(tmp_path / "x.params"))
    assert out.returncode == 2 and "under-actuated" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "x.params").exists()


def test_the_file_carries_the_inner_loop_gains_the_vehicle_flies(tmp_path, hr01):
    from mavlink_bridge.px4.inner_loop import tuned_gains
    from mavlink_bridge.vehicle import SimulatedVehicle, VehicleConfig

    out = run("px4-params", "--out", str(tmp_path / "hr01.params"))
    assert out.returncode == 0
    values = {k: v for k, (v, _) in read_param_file(tmp_path / "hr01.params").items()}
    att, rate = tuned_gains(airframe_values(hr01), hr01.inertia_kg_m2)
    assert values["MC_ROLL_P"] == pytest.approx(att.roll_p)
    assert values["MC_PITCHRATE_P"] == pytest.approx(rate.p[1])
    assert values["MC_ROLLRATE_P"] != pytest.approx(0.15)  # not PX4's quadrotor default
    # the vehicle reading the file flies exactly these numbers; a changed gain is taken
    path = tmp_path / "hr01.params"
    path.write_text(path.read_text().replace("MC_YAW_WEIGHT\t0.4\t", "MC_YAW_WEIGHT\t0.5\t"))
    v = SimulatedVehicle(VehicleConfig(link="udpout:127.0.0.1:9", params_file=str(path)), hr01)
    assert v.chain.inner.att.yaw_w == pytest.approx(0.5)
    assert v.chain.inner.rate.p[1] == pytest.approx(rate.p[1], rel=1e-6)


def test_stdout_by_default_and_types_in_the_qgc_file():
    out = run("px4-params")
    assert out.returncode == 0, out.stderr
    rows = [line.split("\t") for line in out.stdout.splitlines() if not line.startswith("#")]
    types = {r[2]: int(r[4]) for r in rows}
    assert types["MAV_TYPE"] == INT32 and types["CA_ROTOR0_CT"] == REAL32
    assert {"MAV_TYPE", "CA_METHOD", "THR_MDL_FAC", "COM_OF_LOSS_T", "COM_OBL_RC_ACT"} <= set(types)


def test_the_vehicle_flies_the_file_and_refuses_one_for_another_airframe(tmp_path, hr01):
    out = run("px4-params", "--out", str(tmp_path / "hr01.params"))
    assert out.returncode == 0
    path = tmp_path / "hr01.params"
    path.write_text(path.read_text().replace("COM_OF_LOSS_T\t0.5\t", "COM_OF_LOSS_T\t0.8\t"))
    table = vehicle_params(airframe_values(hr01), rate_hz=100, physics_hz=1000)
    changed = apply_param_file(table, read_param_file(path), str(path))
    assert "COM_OF_LOSS_T" in changed and table["COM_OF_LOSS_T"] == pytest.approx(0.8)
    other = write(tmp_path, multirotor_urdf(alpha_deg=30.0, beta_deg=0.0), "other.urdf")
    assert run("px4-params", str(other), "--out", str(tmp_path / "other.params")).returncode == 0
    with pytest.raises(ParamFileError, match=r"CA_ROTOR0_A[XYZ] is .* in the file but"):
        apply_param_file(table, read_param_file(tmp_path / "other.params"), "other.params")
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tCOM_OF_LOSS_T\tfast\t9\n")
    with pytest.raises(ParamFileError, match="bad.params:1"):
        read_param_file(bad)
    veh = run("vehicle", "--params", str(tmp_path / "other.params"), "--max-sim-s", "0.1")
    assert veh.returncode == 2 and "in the file but" in veh.stderr and "Traceback" not in veh.stderr


def test_every_parameter_written_carries_its_reason():
    """The guide's parameter reference prints these reasons: none may be empty or generic."""
    from dynamics.vehicle import default_urdf_path
    from mavlink_bridge.px4.param_files import px4_names, px4_param_table

    table = px4_param_table(load_vehicle(default_urdf_path()), 250.0, 10.0)
    docs = {n: table.param(n).doc for n in px4_names(table)}
    assert len(docs) > 100
    vague = [n for n, d in docs.items() if len(d) < 8 or d == "from the URDF"]
    assert not vague, f"parameters written without a reason: {vague}"
    assert "rotor_3" in docs["CA_ROTOR2_CT"] and "maxRotVelocity" in docs["CA_ROTOR2_CT"]
