cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# tf2_msgs/msg/TFMessage of ROS 2 Jazzy (ros2/geometry2, branch jazzy, tf2_msgs 0.36.4), built from
# its definition because no wheel of tf2_msgs exists. msg/TFMessage.msg is upstream's file byte for
# byte, so the generated type (and its RIHS01 type hash) is the one a real Jazzy installation has.
# Upstream's other interfaces (TF2Error, FrameGraph, LookupTransform) serve tf2's buffer server,
# which this project does not run; they are left out.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

# The ROS wheels' Python targets point at their build machine's headers: see the included file.
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/wheel_python_targets.cmake)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
