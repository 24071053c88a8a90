"""Robot backends behind the robot_driver_node: ``sim`` (default); real controllers plug in here."""

from robot_driver_node.backends.base import (
    JointLimits,
    RobotBackend,
    RobotCapabilities,
    RobotError,
    backend_names,
    create_backend,
)

__all__ = ['JointLimits', 'RobotBackend', 'RobotCapabilities', 'RobotError', 'backend_names',
           'create_backend']
