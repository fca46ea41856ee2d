<?xml version='1.0'?>
<!-- A tapered flat fish: three 10 cm boxes, 1 cm thick, narrowing from 12 cm at the head to 6 cm at the tail; two hinges about y. Masses come from the body density (the fluid's by default): no <inertial> is needed. -->
<robot name="tapered_fish">
  <link name="head">
    <visual><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.12 0.01"/></geometry></visual>
    <collision><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.12 0.01"/></geometry></collision>
  </link>
  <link name="trunk">
    <visual><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.09 0.01"/></geometry></visual>
    <collision><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.09 0.01"/></geometry></collision>
  </link>
  <link name="tail">
    <visual><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.06 0.01"/></geometry></visual>
    <collision><origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.06 0.01"/></geometry></collision>
  </link>
  <joint name="head_to_trunk" type="revolute">
    <parent link="head"/><child link="trunk"/><origin xyz="-0.1 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.01" velocity="12"/>
  </joint>
  <joint name="trunk_to_tail" type="revolute">
    <parent link="trunk"/><child link="tail"/><origin xyz="-0.1 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.01" velocity="12"/>
  </joint>
</robot>
