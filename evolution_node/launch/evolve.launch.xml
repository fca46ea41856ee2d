<?xml version="1.0"?>
<!-- The three Fluid Fish nodes with one parameters file, as `fluidfish evolve` starts them:
     ros2 launch evolution_node evolve.launch.xml params_file:=my_params.yaml
     The launch ends when the run ends (the evolution node's on_exit), and Ctrl-C stops all three.
     Every parameter the file sets must be declared by its node, and the command lines launch_ros
     builds from this file run a whole evolution (tests/test_packaging.py). -->
<launch>
  <arg name="params_file" default="$(find-pkg-share evolution_node)/config/evolve.yaml"
       description="ROS 2 parameters file for the three nodes"/>
  <arg name="namespace" default="" description="namespace of the worker pair and the evolution node"/>
  <node pkg="fluid_sim_node" exec="fluid_sim_node" name="fluid_sim" namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
  </node>
  <node pkg="controller_node" exec="controller_node" name="ann_controller" namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
  </node>
  <node pkg="evolution_node" exec="evolution_node" name="evolution" namespace="$(var namespace)" output="screen"
        on_exit="shutdown">
    <param from="$(var params_file)"/>
  </node>
</launch>
