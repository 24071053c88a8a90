"""The simulated robot as the robot driver node runs it, without ROS: its limits from
``config/robot_driver_node.yaml``, its kinematics and play from ``config/robot_true.yaml``, and
a trajectory played as the node plays one (``play_step`` at its control rate, then held at the
last point)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from robot_driver_node.backends import JointLimits
from robot_driver_node.backends.sim import SimRobot, SimRobotConfig
from robot_driver_node.commands import Trajectory, play_step
from sem_core.kinematics import KinematicModel

ROOT = Path(__file__).resolve().parents[2]
TRUE = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
NAMES = TRUE.names
PARAMS = yaml.safe_load((ROOT / 'config' / 'robot_driver_node.yaml').read_text()
                        )['/**']['ros__parameters']
LIMITS = JointLimits(np.array(PARAMS['position_min']), np.array(PARAMS['position_max']),
                     np.array(PARAMS['continuous']), np.array(PARAMS['max_velocity']),
                     np.array(PARAMS['max_acceleration']))
CONTROL_PERIOD = 1.0 / PARAMS['control_rate']


def sim_robot(initial=None, **kw) -> SimRobot:
    """The true robot of the simulation at ``initial`` (the node's configured time constant
    unless given; the play is the model file's unless given), its clock started at 0."""
    kw.setdefault('time_constant', PARAMS['time_constant'])
    if initial is not None:
        kw['initial'] = np.asarray(initial, dtype=float)
    r = SimRobot(TRUE, SimRobotConfig(LIMITS, **kw))
    r.update(0.0)
    return r


def play(robot: SimRobot, points, hold: float = 0.0) -> list[tuple[float, np.ndarray]]:
    """Plays the timed positions ``points`` (time from start, q) from the robot's present
    time, then holds the last for ``hold`` s; returns (time from start, true joints) per
    control period."""
    t0 = robot.t
    traj = Trajectory.from_points(t0, NAMES, NAMES, [(t, list(q), []) for t, q in points],
                                  LIMITS, robot.read()[0], t0)
    out = []
    t, done = t0, False
    while t < traj.end + hold:
        t += CONTROL_PERIOD
        done = done or play_step(robot, traj, t)
        robot.update(t)
        out.append((t - t0, robot.true_positions()))
    return out
