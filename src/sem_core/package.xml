<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sem_core</name>
  <version>0.2.0</version>
  <description>
    ROS-free shared library of the SEM micro-robotics graph: kinematic model, SEM optics
    relations, image conversion, rosbag2 (MCAP) I/O and process management. Never imports rclpy.
  </description>
  <maintainer email="dev@sem-robotics.invalid">SEM robotics developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
