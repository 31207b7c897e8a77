cmake_minimum_required(VERSION 3.8)
project(teleop_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Coordination.msg"
  "msg/CoordinationTick.msg"
  "msg/GraspTick.msg"
  "msg/ContinuumTick.msg"
  "msg/ContinuumGraspTick.msg"
  "msg/Teleop3Tick.msg"
  "srv/Reconfigure.srv"
  DEPENDENCIES std_msgs geometry_msgs builtin_interfaces
)

ament_package()
