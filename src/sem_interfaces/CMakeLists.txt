cmake_minimum_required(VERSION 3.21)
project(sem_interfaces)

# Python3_EXECUTABLE: the interpreter the nodes run with (scripts/setup.sh passes the venv's).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
include(cmake/wheel_includes.cmake)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
# The graph is Python: by default only what rclpy uses is generated (the C code, its C type
# supports and the Python bindings), about half the build time of the whole set
# rosidl_default_generators registers. -DSEM_INTERFACES_CPP=ON keeps the C++ code and type
# supports too, for C++ (rclcpp) clients.
option(SEM_INTERFACES_CPP "also generate the C++ interfaces (rclcpp clients)" OFF)
if(NOT SEM_INTERFACES_CPP)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX "_cpp:")
endif()
message(STATUS "sem_interfaces generators: ${AMENT_EXTENSIONS_rosidl_generate_idl_interfaces}")

rosidl_generate_interfaces(${PROJECT_NAME}
  "action/Autofocus.action"
  "action/Topography.action"
  "action/Stigmate.action"
  "action/PointLinkAcquisition.action"
  "action/PointLinkSolve.action"
  "action/OpenLoopValidation.action"
  "action/CameraCalibration.action"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
