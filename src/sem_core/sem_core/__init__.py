"""ROS-free shared library of the SEM micro-robotics graph.

Nothing in this package imports rclpy: algorithms and file formats here are usable offline,
on recorded bags, and in unit tests that run in microseconds.
"""
