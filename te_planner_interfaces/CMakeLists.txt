cmake_minimum_required(VERSION 3.8)
project(te_planner_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PlanResult.msg"
  "srv/PlanTrajectory.srv"
  DEPENDENCIES std_msgs trajectory_msgs
)

include(cmake/relocate_python_include.cmake)
te_planner_relocate_python_include()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
