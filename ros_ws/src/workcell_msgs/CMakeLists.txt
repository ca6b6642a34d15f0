cmake_minimum_required(VERSION 3.5)
project(workcell_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(vision_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ObjectLatents.msg"
  "srv/ResetScene.srv"
  "srv/SetGoal.srv"
  "srv/Imagine.srv"
  "action/PickPlace.action"
  "action/Rearrange.action"
  DEPENDENCIES std_msgs geometry_msgs builtin_interfaces action_msgs vision_msgs sensor_msgs shape_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

include(${CMAKE_CURRENT_SOURCE_DIR}/../../cmake_fix_wheel_includes.cmake OPTIONAL RESULT_VARIABLE _fix)
if(_fix)
  workcell_fix_wheel_include_dirs()
endif()
