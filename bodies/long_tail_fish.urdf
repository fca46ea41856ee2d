<?xml version='1.0'?>
<!-- A long-tailed flat fish: three 8 cm boxes, 10 cm wide, and a 16 cm tail as wide, 1 cm thick; three hinges about y. Masses come from the body density. -->
<robot name="long_tail_fish">
  <link name="head">
    <visual><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></visual>
    <collision><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></collision>
  </link>
  <link name="front">
    <visual><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></visual>
    <collision><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></collision>
  </link>
  <link name="back">
    <visual><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></visual>
    <collision><origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.1 0.01"/></geometry></collision>
  </link>
  <link name="tail">
    <visual><origin xyz="-0.08 0 0"/><geometry><box size="0.16 0.1 0.01"/></geometry></visual>
    <collision><origin xyz="-0.08 0 0"/><geometry><box size="0.16 0.1 0.01"/></geometry></collision>
  </link>
  <joint name="head_to_front" type="revolute">
    <parent link="head"/><child link="front"/><origin xyz="-0.08 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.01" velocity="12"/>
  </joint>
  <joint name="front_to_back" type="revolute">
    <parent link="front"/><child link="back"/><origin xyz="-0.08 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.01" velocity="12"/>
  </joint>
  <joint name="back_to_tail" type="revolute">
    <parent link="back"/><child link="tail"/><origin xyz="-0.08 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.01" velocity="12"/>
  </joint>
</robot>
