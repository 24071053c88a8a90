<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sem_ros</name>
  <version>0.2.0</version>
  <description>
    ROS 2 glue shared by every node of the SEM micro-robotics graph: the node runner, parameter
    descriptors, status publishing, message conversions, the simulation clock, the rosbag2
    recorder and player, and the graph runner used by experiments and tests. It imports no node
    package (the experiments are in sem_experiments, on top of them).
  </description>
  <maintainer email="dev@sem-robotics.invalid">SEM robotics developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sem_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
