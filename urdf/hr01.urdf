<?xml version="1.0"?>
<!-- HR01: fully-actuated star hexarotor with six fixed tilted rotors.
     Source: thesis Table 4.1 (mass, inertia, arm length, tilt, c_f, c_tau, u_max).
     Conventions (SPEC section 1): base_link carries the whole inertial; rotor_i is on a fixed
     joint whose origin is p_Pi = Rz(gamma_i)[L,0,0] and rpy = (alpha_i, beta, gamma_i), so
     R_Pi = Rz(gamma_i) Ry(beta) Rx(alpha_i); the spin axis is the rotor link +z.
     Rotor coefficients use the Gazebo/PX4 motor-model vocabulary in SI units:
     motorConstant = c_f/(2 pi)^2 N/(rad/s)^2, momentConstant = c_tau/c_f m, maxRotVelocity rad/s.
     Spin pairing: rotor_1 cw (reaction torque along +z_P1), alternating. -->
<robot name="hr01">
  <material name="carbon"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="prop_cw"><color rgba="0.9 0.9 0.9 0.6"/></material>
  <material name="prop_ccw"><color rgba="0.4 0.4 0.4 0.6"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.155" ixy="0" ixz="0" iyy="0.147" iyz="0" izz="0.251"/>
    </inertial>
    <visual name="hub">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.06"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="hub_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.06"/></geometry>
    </collision>
    <visual name="arm_1">
      <origin xyz="0.179000 0.000000 0" rpy="0 0 0.000000000000"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm_2">
      <origin xyz="0.089500 0.155019 0" rpy="0 0 1.047197551197"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm_3">
      <origin xyz="-0.089500 0.155019 0" rpy="0 0 2.094395102393"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm_4">
      <origin xyz="-0.179000 0.000000 0" rpy="0 0 3.141592653590"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm_5">
      <origin xyz="-0.089500 -0.155019 0" rpy="0 0 4.188790204786"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm_6">
      <origin xyz="0.089500 -0.155019 0" rpy="0 0 5.235987755983"/>
      <geometry><box size="0.358 0.025 0.025"/></geometry>
      <material name="carbon"/>
    </visual>
  </link>
  <link name="rotor_1">
    <visual name="rotor_1_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_cw"/>
    </visual>
    <visual name="rotor_1_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_1_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_1_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_1"/>
    <origin xyz="0.358 0 0" rpy="-0.436332312998582 0.174532925199433 0"/>
  </joint>
  <link name="rotor_2">
    <visual name="rotor_2_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_ccw"/>
    </visual>
    <visual name="rotor_2_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_2_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_2_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_2"/>
    <origin xyz="0.179 0.310037094555 0" rpy="0.436332312998582 0.174532925199433 1.0471975511966"/>
  </joint>
  <link name="rotor_3">
    <visual name="rotor_3_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_cw"/>
    </visual>
    <visual name="rotor_3_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_3_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_3_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_3"/>
    <origin xyz="-0.179 0.310037094555 0" rpy="-0.436332312998582 0.174532925199433 2.0943951023932"/>
  </joint>
  <link name="rotor_4">
    <visual name="rotor_4_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_ccw"/>
    </visual>
    <visual name="rotor_4_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_4_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_4_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_4"/>
    <origin xyz="-0.358 4.38423554095e-17 0" rpy="0.436332312998582 0.174532925199433 3.14159265358979"/>
  </joint>
  <link name="rotor_5">
    <visual name="rotor_5_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_cw"/>
    </visual>
    <visual name="rotor_5_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_5_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_5_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_5"/>
    <origin xyz="-0.179 -0.310037094555 0" rpy="-0.436332312998582 0.174532925199433 4.18879020478639"/>
  </joint>
  <link name="rotor_6">
    <visual name="rotor_6_disc">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
      <material name="prop_ccw"/>
    </visual>
    <visual name="rotor_6_motor">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.035"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="rotor_6_collision">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.165" length="0.005"/></geometry>
    </collision>
  </link>
  <joint name="rotor_6_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_6"/>
    <origin xyz="0.179 -0.310037094555 0" rpy="0.436332312998582 0.174532925199433 5.23598775598299"/>
  </joint>
  <gazebo>
    <plugin name="rotor_1_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_1_joint</jointName>
      <linkName>rotor_1</linkName>
      <turningDirection>cw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>0</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/0</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
  <gazebo>
    <plugin name="rotor_2_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_2_joint</jointName>
      <linkName>rotor_2</linkName>
      <turningDirection>ccw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>1</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/1</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
  <gazebo>
    <plugin name="rotor_3_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_3_joint</jointName>
      <linkName>rotor_3</linkName>
      <turningDirection>cw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>2</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/2</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
  <gazebo>
    <plugin name="rotor_4_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_4_joint</jointName>
      <linkName>rotor_4</linkName>
      <turningDirection>ccw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>3</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/3</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
  <gazebo>
    <plugin name="rotor_5_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_5_joint</jointName>
      <linkName>rotor_5</linkName>
      <turningDirection>cw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>4</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/4</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
  <gazebo>
    <plugin name="rotor_6_model" filename="libgazebo_motor_model.so">
      <jointName>rotor_6_joint</jointName>
      <linkName>rotor_6</linkName>
      <turningDirection>ccw</turningDirection>
      <timeConstantUp>0.0125</timeConstantUp>
      <timeConstantDown>0.025</timeConstantDown>
      <maxRotVelocity>678.584</maxRotVelocity>
      <motorConstant>3.7995444e-05</motorConstant>
      <momentConstant>0.0306</momentConstant>
      <motorNumber>5</motorNumber>
      <rotorDragCoefficient>8.06428e-05</rotorDragCoefficient>
      <rollingMomentCoefficient>1e-06</rollingMomentCoefficient>
      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>
      <motorSpeedPubTopic>/motor_speed/5</motorSpeedPubTopic>
      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>
    </plugin>
  </gazebo>
</robot>
