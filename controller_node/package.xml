<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>controller_node</name>
  <version>0.1.0</version>
  <description>Fluid Fish controller node: the evolved three-layer networks, one joint command per joint state.</description>
  <maintainer email="dev@fluidfish.invalid">Fluid Fish developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>msgs_spec</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>fluid_sim_node</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
