# One rosidl interface package from message files alone, for the test peer's type support
# (tests/ros2/setup.sh copies this beside each package's msg/ and package.xml).
cmake_minimum_required(VERSION 3.8)
project(${EVOX_ROS_PACKAGE})
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
foreach(dep ${EVOX_ROS_DEPENDS})
  find_package(${dep} REQUIRED)
endforeach()
file(GLOB msgs RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} msg/*.msg)
rosidl_generate_interfaces(${PROJECT_NAME} ${msgs} DEPENDENCIES ${EVOX_ROS_DEPENDS})
ament_export_dependencies(rosidl_default_runtime)
ament_package()
