"""URDF loading: HR01 values, foreign URDFs and every refusal the loader promises."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from dynamics.vehicle import UnderActuatedError, UrdfError, load_vehicle
from tests.conftest import DATA
from tests.helpers import multirotor_urdf, write


def test_hr01_values_come_from_the_urdf(hr01):
    assert hr01.mass_kg == pytest.approx(3.5)
    np.testing.assert_allclose(np.diag(hr01.inertia_kg_m2), [0.155, 0.147, 0.251])
    assert [r.name for r in hr01.rotors] == [f"rotor_{i}" for i in range(1, 7)]
    for i, r in enumerate(hr01.rotors, start=1):
        g = math.radians(60 * (i - 1))
        np.testing.assert_allclose(
            r.position_m, [0.358 * math.cos(g), 0.358 * math.sin(g), 0], atol=1e-12
        )
        # R_Pi = Rz(g) Ry(beta) Rx(alpha_i), alpha_i = (-1)^i 25 deg, beta = 10 deg
        a, b = math.radians((-1) ** i * 25), math.radians(10)
        Rz = pin.utils.rotate("z", g)
        R = Rz @ pin.utils.rotate("y", b) @ pin.utils.rotate("x", a)
        np.testing.assert_allclose(r.R_BP, R, atol=1e-12)
        np.testing.assert_allclose(r.axis, R[:, 2], atol=1e-12)
        assert r.thrust_coeff_n_per_hz2 == pytest.approx(0.0015, rel=1e-6)
        assert abs(r.torque_coeff_nm_per_hz2) == pytest.approx(4.59e-5, rel=1e-4)
        assert r.max_speed_hz == pytest.approx(108.0, rel=1e-6)
    # default pairing: rotor 1's reaction torque along +z_P1, alternating
    signs = [np.sign(r.torque_coeff_nm_per_hz2) for r in hr01.rotors]
    assert signs == [1, -1, 1, -1, 1, -1]


def test_hr01_loads_in_pinocchio_with_a_free_flyer(hr01_path, hr01):
    model = pin.buildModelFromUrdf(str(hr01_path), pin.JointModelFreeFlyer())
    assert model.nq == 7 and model.nv == 6
    data = model.createData()
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    assert pin.computeTotalMass(model) == pytest.approx(hr01.mass_kg)
    np.testing.assert_allclose(model.inertias[1].inertia, hr01.inertia_kg_m2, atol=1e-12)
    for r in hr01.rotors:
        frame = data.oMf[model.getFrameId(r.name)]
        np.testing.assert_allclose(frame.translation, r.position_m, atol=1e-12)
        np.testing.assert_allclose(frame.rotation, r.R_BP, atol=1e-12)


def test_hr01_loads_in_yourdfpy(hr01_path, hr01):
    robot = yourdfpy.URDF.load(str(hr01_path), build_scene_graph=True, load_meshes=False)
    assert robot.scene is not None
    for r in hr01.rotors:
        assert r.name in robot.link_map
        T = robot.get_transform(r.name, "base_link")
        np.testing.assert_allclose(T[:3, 3], r.position_m, atol=1e-12)
        np.testing.assert_allclose(T[:3, :3], r.R_BP, atol=1e-12)


def test_eight_rotors_load_with_no_code_change(tmp_path):
    v = load_vehicle(write(tmp_path, multirotor_urdf(n=8, arm_m=0.4)))
    assert v.n_rotors == 8


def test_flat_hexarotor_is_refused_with_the_rank_message(tmp_path):
    with pytest.raises(UnderActuatedError, match=r"rank \[F; M\] = 4 < 6"):
        load_vehicle(write(tmp_path, multirotor_urdf(alpha_deg=0, beta_deg=0)))


def test_quadrotor_is_refused(tmp_path):
    with pytest.raises(UnderActuatedError, match=r"rank \[F; M\] = 4 < 6"):
        load_vehicle(write(tmp_path, multirotor_urdf(n=4, alpha_deg=0, beta_deg=0)))


def test_iris_is_recognised_by_name_and_refused_as_under_actuated(erd_robots):
    iris = erd_robots / "iris_description/robots/iris.urdf"
    with pytest.raises(UrdfError, match="iris__rotor_0.*no motor parameters"):
        load_vehicle(iris)
    v = load_vehicle(iris, DATA / "iris_rotors.toml", check_actuation=False)
    assert [r.name for r in v.rotors] == [f"iris__rotor_{i}" for i in range(4)]
    assert v.mass_kg == pytest.approx(1.5 + 0.015 + 4 * 0.005)
    with pytest.raises(UnderActuatedError, match=r"rank \[F; M\] = 4 < 6"):
        load_vehicle(iris, DATA / "iris_rotors.toml")


def test_hextilt_with_arm_has_no_rotor_links(erd_robots):
    path = erd_robots / "hextilt_description/urdf/hextilt_flying_arm_5.urdf"
    with pytest.raises(UrdfError, match="no rotors found"):
        load_vehicle(path)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace("</robot>", ""), "not well-formed XML"),
        (lambda s: s.replace("<robot", "<robit").replace("</robot>", "</robit>"), "needs <robot>"),
        (
            lambda s: s[: s.index("<inertial>")] + s[s.index("</inertial>") + 11 :],
            "missing inertial",
        ),
        (lambda s: s.replace('<mass value="3.5"/>', '<mass value="nan"/>'), "non-finite"),
        (lambda s: s.replace('<mass value="3.5"/>', '<mass value="0"/>'), "missing inertial"),
        (
            lambda s: s.replace("<motorConstant>3.7995444e-05", "<motorConstant>-1", 1),
            "motorConstant must be a positive",
        ),
        (
            lambda s: s.replace("<maxRotVelocity>678.584", "<maxRotVelocity>inf", 1),
            "maxRotVelocity must be a positive finite",
        ),
        (lambda s: s.replace("<turningDirection>cw", "<turningDirection>left", 1), "cw or ccw"),
        (
            lambda s: s.replace("<linkName>rotor_3</linkName>", "<linkName>x</linkName>"),
            "'rotor_3' has no motor parameters",
        ),
        (lambda s: s.replace('rpy="', 'rpy="1 ', 1), "expected 3 numbers"),
        (lambda s: s.replace('ixx="0.155"', 'ixx="-1"'), "not positive definite"),
    ],
)
def test_bad_files_name_the_problem(tmp_path, edit, message):
    text = edit(multirotor_urdf())
    with pytest.raises(UrdfError, match=message):
        load_vehicle(write(tmp_path, text))


def test_missing_file_and_bad_side_file(tmp_path):
    with pytest.raises(UrdfError, match="not found"):
        load_vehicle(tmp_path / "nope.urdf")
    side = tmp_path / "bad.toml"
    side.write_text("[rotors]\nx = 1\n")
    with pytest.raises(UrdfError, match="unknown tables"):
        load_vehicle(write(tmp_path, multirotor_urdf()), side)


def test_side_file_overrides_the_urdf(tmp_path):
    side = tmp_path / "side.toml"
    side.write_text("[rotor.rotor_2]\nmaxRotVelocity = 314.159265\n")
    v = load_vehicle(write(tmp_path, multirotor_urdf()), side)
    assert v.rotors[1].max_speed_hz == pytest.approx(50.0, rel=1e-6)
    assert v.rotors[0].max_speed_hz == pytest.approx(108.0, rel=1e-6)
