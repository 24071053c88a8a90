"""depth_control: bring the tracked object onto the depth of field of a reference, by focus.

The autofocus paper's execution phase (Sec. III-B.2) as a node, in ROS time: the ROS-free
``DepthControl`` procedure fed with ``autofocus/depth_fit`` (the autofocus node tracking the
moving object) and asked at ``rate`` Hz for the speed along the beam, sent to the robot as
joint velocities through the robot model (camera +z, deeper, in the base by its
``base_camera_rpy``, onto the prismatic stages by the model's prismatic map at the current
joints). The reference depth (the in-focus WD of the object to reach, measured before by the
autofocus) and the depth of field are parameters; ``depth_control/approach`` starts a job
with them, ``depth_control/cancel`` or a stop signal ends it with a zero velocity.

``depth_control/status`` (latched): ``idle``, ``measuring`` / ``lowering`` (a job), then
``done: …`` or ``failed: …`` until the next job; values ``job``, ``estimate`` [m] (the last
still estimate), ``target`` [m], ``passes``, ``pass_estimates`` [m] (the still estimate after
each pass, comma-separated), ``speed`` [m/s], ``fits`` (depth fits received).
It never starts or stops the tracking: whoever asks for the approach turns it on.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from autofocus_node.depth_control import DepthControl
from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import shipped
from sem_ros.conversions import JointStateError, joint_vectors, stamp_ns
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher


class DepthControlNode(Node):
    def __init__(self):
        super().__init__('depth_control')
        self.params = p = Parameters(self)
        p.declare('reference_depth', 0.0, 'in-focus working distance of the object to reach '
                  '[m] (0: not set; approach is refused)', lo=0.0, hi=0.1)
        p.declare('dof', 0.0, 'depth of field at the imaging conditions [m] (0: not set)',
                  lo=0.0, hi=1e-2)
        p.declare('gain', 0.5, 'approach speed per distance left [1/s]', lo=1e-3, hi=100.0)
        p.declare('max_speed', 5e-6, 'fastest approach along the beam [m/s] (later passes: '
                  'a fifth of it)', lo=1e-9, hi=1e-3)
        p.declare('tolerance', 1e-6, 'done once the still estimate is this close to the near '
                  'edge of the reference\'s DOF [m]', lo=1e-9, hi=1e-3)
        p.declare('settle_fits', 8, 'a still estimate is the median of this many depth fits '
                  'after as many to settle', lo=1, hi=1000)
        p.declare('stale', 1.5, 'the robot holds when the newest depth fit is older [s]',
                  lo=0.01, hi=60.0)
        p.declare('silence', 30.0, 'a job fails after this long without a depth fit [s]',
                  lo=0.1, hi=3600.0)
        p.declare('timeout', 1800.0, 'a job fails when not done within this [s]', lo=1.0,
                  hi=1e5)
        p.declare('model_file', 'config/robot_nominal.yaml', 'the robot model: its joint '
                  'names, prismatic stages and base_camera_rpy', read_only=True)
        p.declare('rate', 10.0, 'velocity commands and status [1/s of ROS time]', lo=1.0,
                  hi=200.0, read_only=True)
        try:
            self.model = KinematicModel.load(shipped(p['model_file'], 'sem_core'))
            self.R_base_cam = self.model.R_base_cam()
        except ModelError as exc:
            raise StartupError(f'model_file {p["model_file"]}: {exc}') from None
        self._warn = RateLimitedLog(self.get_logger().warning)
        self.status = StatusPublisher(self, 'depth_control/status')
        self.pub_vel = self.create_publisher(Float64MultiArray, 'velocity_controller/commands',
                                             10)
        self.create_subscription(Range, 'autofocus/depth_fit', self._fit, 10)
        self.create_subscription(JointState, 'joint_states', self._joints, 10)
        self.create_service(Trigger, 'depth_control/approach', self._on_approach)
        self.create_service(Trigger, 'depth_control/cancel', self._on_cancel)
        self.q: np.ndarray | None = None
        self.control: DepthControl | None = None
        self.jobs = 0
        self.fits = 0
        self.moving = False
        self.create_timer(1.0 / p['rate'], self._tick)
        self.status.publish('idle', 'ok', job=0, fits=0)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- inputs ----------------------------------------------------------------------------

    def _joints(self, msg: JointState) -> None:
        try:
            self.q, _ = joint_vectors(msg, self.model.names)
        except JointStateError as exc:
            self._warn('joints', f'ignoring {exc}')

    def _fit(self, msg: Range) -> None:
        if not math.isfinite(msg.range) or msg.range <= 0:
            self._warn('fit', f'ignoring autofocus/depth_fit {msg.range!r}')
            return
        self.fits += 1
        if self.control is not None:
            self.control.depth(float(msg.range), stamp_ns(msg.header.stamp) * 1e-9)

    def _on_approach(self, request, response):
        p = self.params
        if self.control is not None:
            response.success, response.message = False, 'an approach is running'
        elif p['reference_depth'] <= 0 or p['dof'] <= 0:
            response.success = False
            response.message = 'set reference_depth and dof first (both > 0)'
        elif self.q is None:
            response.success, response.message = False, 'no joint_states yet'
        else:
            self.control = DepthControl(p['reference_depth'], p['dof'], p['gain'],
                                        p['max_speed'], p['tolerance'], p['settle_fits'],
                                        p['stale'], p['silence'], p['timeout'])
            self.jobs += 1
            response.success = True
            response.message = (f'approach {self.jobs}: to {self.control.target * 1e3:.4f} mm '
                                f'(the near edge of the DOF of {p["reference_depth"] * 1e3:.4f}'
                                ' mm)')
            self.get_logger().info(response.message)
            self._report(0.0)
        if not response.success:
            self.get_logger().warning(f'approach refused: {response.message}')
        return response

    def _on_cancel(self, request, response):
        running = self.control is not None
        self._cancel('cancelled')
        response.success = True
        response.message = 'approach cancelled' if running else 'nothing to cancel'
        return response

    # -- control ---------------------------------------------------------------------------

    def _velocity(self, speed: float) -> np.ndarray | None:
        """Joint velocities moving the TCP along the beam (camera +z) at ``speed`` [m/s]."""
        if self.q is None:
            return None
        _, A = self.model.prismatic_map(self.q)
        qdot = np.zeros(self.model.nq)
        qdot[self.model.prismatic] = np.linalg.solve(A, self.R_base_cam @ [0.0, 0.0, speed])
        return qdot

    def _send(self, qdot: np.ndarray) -> None:
        self.pub_vel.publish(Float64MultiArray(data=[float(v) for v in qdot]))

    def _tick(self) -> None:
        c = self.control
        if c is None:
            return
        speed = c.speed(self._now())
        qdot = self._velocity(speed) if speed > 0 else None
        if qdot is not None:
            self._send(qdot)
            self.moving = True
        elif self.moving:                      # one zero at each stop (others may command)
            self._send(np.zeros(self.model.nq))
            self.moving = False
        if c.done:
            self._end()
        else:
            self._report(speed)

    def _cancel(self, reason: str) -> None:
        if self.control is not None:
            self.control.cancel(reason)
            self._end()

    def _end(self) -> None:
        c = self.control
        assert c is not None
        self._send(np.zeros(self.model.nq))
        self.moving = False
        self.control = None
        if c.phase == 'done':
            message = (f'done: still estimate {c.estimate * 1e3:.4f} mm, target '
                       f'{c.target * 1e3:.4f} mm, {len(c.passes)} passes')
            self.get_logger().info(message)
        else:
            message = f'failed: {c.failure}'
            self.get_logger().error(message)
        self.status.publish(message, 'ok' if c.phase == 'done' else 'error',
                            **self._values(c, 0.0))

    def _report(self, speed: float) -> None:
        c = self.control
        if c is None:
            return
        self.status.publish('lowering' if c.phase == 'lower' else 'measuring', 'ok',
                            **self._values(c, speed))

    def _values(self, c: DepthControl, speed: float) -> dict:
        return dict(job=self.jobs, estimate=c.estimate, target=c.target, passes=len(c.passes),
                    pass_estimates=[float(e) for _, e in c.passes], speed=speed,
                    fits=self.fits)

    def shutdown(self) -> None:
        """SIGINT/SIGTERM: a running approach ends as cancelled, with a zero velocity."""
        self._cancel('cancelled: the node was stopped')


def main() -> int:
    return run_node(DepthControlNode)


if __name__ == '__main__':
    sys.exit(main())
