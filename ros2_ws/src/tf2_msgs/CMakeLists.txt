# tf2_msgs: the standard ROS 2 interface package (ros2/geometry2, Jazzy 0.36.4), declared here
# because the PyPI wheels of ROS 2 Jazzy ship no tf2_msgs. Same package name, same interface
# names and definitions, so the type hashes match and every ROS 2 tool (Foxglove, rosbags,
# a tf2 listener on a full ROS install) reads /tf and /tf_static as its own.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
