cmake_minimum_required(VERSION 3.8)
project(rpl_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/LocomotionCommand.msg"
  "msg/UpperBodyCommand.msg"
  "msg/JointTargets.msg"
  "msg/WirelessRemote.msg"
  "msg/RobotState.msg"
  "msg/DepthObservation.msg"
  "msg/BridgeStatus.msg"
  "msg/BridgeRequest.msg"
  "msg/NodeHealth.msg"
  "msg/HeightScan.msg"
  "msg/TaskStatus.msg"
  "msg/PolicyOutput.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
