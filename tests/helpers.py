"""URDF writers for test vehicles (a flat hexarotor, a quadrotor, an octorotor, broken files)."""

from __future__ import annotations

import math
from pathlib import Path

MOTOR_BLOCK = """  <gazebo>
    <plugin name="{name}_model" filename="libgazebo_motor_model.so">
      <linkName>{name}</linkName>
      <turningDirection>{direction}</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>{max_rot}</maxRotVelocity>
      <motorConstant>{motor_constant}</motorConstant>
      <momentConstant>{moment_constant}</momentConstant>
    </plugin>
  </gazebo>
"""


def multirotor_urdf(
    n: int = 6,
    arm_m: float = 0.358,
    alpha_deg: float = 25.0,
    beta_deg: float = 10.0,
    mass_kg: float = 3.5,
    inertia: tuple[float, float, float] = (0.155, 0.147, 0.251),
    motor_constant: float = 3.7995444e-05,
    moment_constant: float = 0.0306,
    max_rot: float = 678.584,
    first_direction: str = "cw",
    with_motors: bool = True,
    name: str = "test_multirotor",
) -> str:
    """A URDF following SPEC section 1 with ``n`` rotors tilted by (+-alpha, beta)."""
    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">\n  <link name="base_link">\n']
    parts.append(
        f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass_kg}"/>'
        f'<inertia ixx="{inertia[0]}" ixy="0" ixz="0" iyy="{inertia[1]}" iyz="0" '
        f'izz="{inertia[2]}"/></inertial>\n  </link>\n'
    )
    other = "ccw" if first_direction == "cw" else "cw"
    for i in range(1, n + 1):
        g = 2 * math.pi * (i - 1) / n
        a = math.radians((-1) ** i * alpha_deg)
        b = math.radians(beta_deg)
        parts.append(f'  <link name="rotor_{i}"/>\n')
        parts.append(
            f'  <joint name="rotor_{i}_joint" type="fixed"><parent link="base_link"/>'
            f'<child link="rotor_{i}"/><origin xyz="{arm_m * math.cos(g)} {arm_m * math.sin(g)} 0" '
            f'rpy="{a} {b} {g}"/></joint>\n'
        )
    if with_motors:
        for i in range(1, n + 1):
            parts.append(
                MOTOR_BLOCK.format(
                    name=f"rotor_{i}",
                    direction=first_direction if i % 2 else other,
                    max_rot=max_rot,
                    motor_constant=motor_constant,
                    moment_constant=moment_constant,
                )
            )
    parts.append("</robot>\n")
    return "".join(parts)


def write(tmp_path: Path, text: str, name: str = "vehicle.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path
