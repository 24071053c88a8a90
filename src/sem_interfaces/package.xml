<?xml version="1.0"?>
<package format="3">
  <name>sem_interfaces</name>
  <version>0.2.0</version>
  <description>The project's own interfaces: actions for the long jobs of the SEM micro-robotics graph (autofocus, topography, point-link acquisition, solve and open-loop validation, the visual servo's camera calibrations).</description>
  <maintainer email="dev@sem-robotics.invalid">sem-robotics developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
