"""Driver of the 3P3R micro-robot (x, y, z stages, goniometer, rotation stage).

Simulated by default, ros2_control-style command topics, watchdog.
"""
