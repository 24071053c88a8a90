"""ROS 2 glue shared by every node of the SEM micro-robotics graph."""
