cmake_minimum_required(VERSION 3.16)
project(wipe_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(action_msgs REQUIRED)

# The ROS wheels' Python targets point at their build machine's headers: see the included file.
include(${CMAKE_CURRENT_SOURCE_DIR}/../interfaces/cmake/wheel_python_targets.cmake)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/WipeAction.msg"
  "msg/ObstacleBox.msg"
  "msg/ObstacleArray.msg"
  "srv/PlanWipe.srv"
  "srv/PlanTrajectory.srv"
  "action/ExecuteTrajectory.action"
  "action/WipeTable.action"
  DEPENDENCIES std_msgs geometry_msgs sensor_msgs trajectory_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
