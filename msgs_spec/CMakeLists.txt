cmake_minimum_required(VERSION 3.8)
project(msgs_spec)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Genome.msg"
  "msg/Population.msg"
  "msg/GenerationStats.msg"
  "msg/EpisodeResult.msg"
  "msg/FluidForces.msg"
  "msg/JointCommands.msg"
  "srv/SetGenomes.srv"
  "srv/ResetEpisode.srv"
  "action/RunEpisode.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
