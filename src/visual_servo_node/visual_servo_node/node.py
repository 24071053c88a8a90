"""visual_servo_node: visual servoing of the robot from images, their state and the joints.

Modes (``mode``): ``center_homography`` (KLT + RANSAC homography centring, depth from
``autofocus/depth``), ``ibvs_calibrated`` / ``ibvs_uncalibrated`` (optimal controller on a
calibrated or RLS-estimated image Jacobian), ``pbvs_stereo`` (two cameras in the namespaces
``stereo_cameras``). Reads ``sem/image`` + ``sem/state`` (per camera), ``/joint_states``,
``autofocus/depth`` and ``visual_servo/target``; never ``sim/*``. Commands
``velocity_controller/commands`` while servoing and ``position_controller/commands`` while
calibrating. Services: ``visual_servo/enable``, ``set_reference``, ``calibrate``, ``cancel``.

A thin adapter: the loop is ``servo_loop.ServoLoop`` (ROS-free; its safety rules are there),
the laws ``servo``, the camera calibrations ``calibration_jobs``, the parameters the table in
``parameters``. This node converts messages, calls them and publishes what they give.
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, Range
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import output_path, shipped
from sem_interfaces.action import CameraCalibration
from sem_ros.actions import JobAction, Refused, from_status, serve_trigger
from sem_ros.background import Background
from sem_ros.conversions import JointStateError, joint_vectors, stamp_ns
from sem_ros.frames import Frame, FrameSync
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.robot_limits import RobotLimits
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher
from visual_servo_node.acquisition import SetpointRamp
from visual_servo_node.calibration_jobs import AffineCalibrationJob, StereoCalibrationJob
from visual_servo_node.loop import ServoState
from visual_servo_node.parameters import PARAMETERS
from visual_servo_node.servo import build_law
from visual_servo_node.servo_loop import ServoLoop


class VisualServoNode(Node):
    def __init__(self):
        super().__init__('visual_servo_node')
        self.params = p = Parameters(self)
        p.declare_all(PARAMETERS)
        self.mode = p['mode']
        p.add_validator('max_velocity', lambda v: self.robot.over(v))
        try:
            self.model = KinematicModel.load(shipped(p['model_file'], 'sem_core'))
        except (OSError, ModelError, ValueError, KeyError) as exc:
            raise StartupError(f'model_file {p["model_file"]}: {exc}') from None
        self._warn = RateLimitedLog(self.get_logger().warning)
        cams = list(p['stereo_cameras']) if self.mode == 'pbvs_stereo' else ['']
        if self.mode == 'pbvs_stereo' and len(cams) != 2:
            raise StartupError('stereo_cameras must name two camera namespaces')
        # A velocity is held until the next one is sent: crossing slower than three sends, a
        # late one cannot carry the drive past the play and push the stage (at 10 Hz sends on
        # simulated time, a crossing of one send period made 7 of 18 configurations of the
        # calibration test oscillate and time out).
        crossing = p['play_crossing'] and max(p['play_crossing'], 3.0 / p['rate'])
        self.loop = ServoLoop(self.mode, len(cams), self.model, p, self, self._now,
                              lambda: self.robot.clamp(p['max_velocity']), crossing)

        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.syncs = []
        for i, ns in enumerate(cams):
            prefix = f'{ns.strip("/")}/' if ns else ''
            sync = FrameSync(lambda f, i=i: self._frame(i, f), self._warn,
                             required=('pixel_size', 'width', 'height'))
            self.create_subscription(Image, f'{prefix}sem/image', sync.image, qos)
            self.create_subscription(JointState, f'{prefix}sem/state', sync.state, qos)
            self.syncs.append(sync)
        self.create_subscription(JointState, 'joint_states', self._joints, 20)
        self.create_subscription(Range, 'autofocus/depth', self._depth, 10)
        self.create_subscription(PointStamped, 'visual_servo/target', self._target, 10)
        self.pub_vel = self.create_publisher(Float64MultiArray, 'velocity_controller/commands',
                                             10)
        self.pub_pos = self.create_publisher(Float64MultiArray, 'position_controller/commands',
                                             10)
        self.pub_err = self.create_publisher(Vector3Stamped, 'visual_servo/error', 10)
        # every tracked frame of camera 1, servoing or not: the object's image position [px]
        self.pub_obj = self.create_publisher(PointStamped, 'visual_servo/object', 10)
        self.status = StatusPublisher(self, 'visual_servo/status')
        self.create_service(SetBool, 'visual_servo/enable', self._on_enable)
        self.create_service(Trigger, 'visual_servo/set_reference', self._on_set_reference)
        self.create_service(Trigger, 'visual_servo/calibrate', self._on_calibrate)
        self.create_service(Trigger, 'visual_servo/cancel', self._on_cancel)
        self.robot = RobotLimits(self, p['robot_node'], self._warn, self._robot_limits)
        self.ramp: SetpointRamp | None = None          # a calibration job's set-point
        self.job_q0 = np.zeros(6)
        self.fitting = Background('fit')               # the fit of a finished walk
        self.calibration_result: tuple[str, dict] = ('', {})    # (file, figures) of the last
        # the calibration as an action (goal, feedback with each status, result, cancel)
        self.action = JobAction(self, CameraCalibration, 'visual_servo/calibrate', self.status,
                                start=lambda goal: self._start_calibrate(),
                                cancel=self._cancel, running=('calibrating',),
                                succeeded=('calibrated',), feedback=self._calibration_feedback,
                                result=self._calibration_result)
        self.create_timer(1.0 / p['rate'], self._tick)
        self._report()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- the loop's outputs (servo_loop.Outputs) --------------------------------------------

    def send(self, qdot: np.ndarray) -> None:
        self.pub_vel.publish(Float64MultiArray(data=[float(v) for v in qdot]))

    def tracked(self, frame: Frame, centre: np.ndarray) -> None:
        obj = PointStamped()
        obj.header = frame.msg.header
        obj.point.x, obj.point.y = float(centre[0]), float(centre[1])
        self.pub_obj.publish(obj)

    def error(self, frame: Frame, error: np.ndarray) -> None:
        err = Vector3Stamped()
        err.header.stamp = frame.msg.header.stamp
        err.header.frame_id = frame.msg.header.frame_id
        err.vector.x, err.vector.y, err.vector.z = (float(v) for v in error)
        self.pub_err.publish(err)

    def warn(self, key: str, text: str) -> None:
        self._warn(key, text)

    def info(self, text: str) -> None:
        self.get_logger().info(text)

    def warning(self, text: str) -> None:
        self.get_logger().warning(text)

    def failure(self, text: str) -> None:
        self.get_logger().error(text)

    # -- inputs ----------------------------------------------------------------------------

    def _joints(self, msg: JointState) -> None:
        try:
            q, qd = joint_vectors(msg, self.model.names)
        except JointStateError as exc:
            self._warn('joints', f'ignoring {exc}')
            return
        self.loop.joints(stamp_ns(msg.header.stamp) * 1e-9, q,
                         np.zeros(len(q)) if qd is None else qd)

    def _depth(self, msg: Range) -> None:
        self.loop.depth_input(msg.range, stamp_ns(msg.header.stamp) * 1e-9)

    def _target(self, msg: PointStamped) -> None:
        self.loop.set_target(msg.point.x, msg.point.y, msg.point.z,
                             stamp_ns(msg.header.stamp) * 1e-9)

    def _frame(self, cam: int, frame: Frame) -> None:
        if not self.loop.frame(cam, frame):
            return
        if self.loop.job is not None:
            self._job_frame(cam, frame)
        else:
            self.loop.servo(cam, frame)

    # -- services --------------------------------------------------------------------------

    def _on_set_reference(self, request, response):
        if self.loop.job is not None:
            response.success, response.message = False, 'calibrating; cancel first'
            return response
        try:
            response.message = self.loop.set_reference()
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().error(f'set_reference refused: {exc}')
            return response
        response.success = True
        self.get_logger().info(response.message)
        return response

    def _on_enable(self, request, response):
        loop = self.loop
        if not request.data:
            was = loop.disable()
            response.success, response.message = True, 'disabled' if was else 'already disabled'
            return response
        if loop.job is not None or self.fitting.busy:
            response.success, response.message = False, 'calibrating; cancel first'
            return response
        p = self.params
        try:
            law = build_law(self.mode, p, self.model, output_path(p['camera_file']),
                            output_path(p['stereo_file']))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            response.success, response.message = False, f'cannot build the {self.mode} law: {exc}'
            self.get_logger().error(response.message)
            return response
        response.success, response.message = True, loop.enable(law)
        self.get_logger().info(response.message)
        return response

    def _cancel(self) -> str:
        """Stop servoing or a calibration (zero velocity once); a calibration's walk also
        sends the robot back to where it started."""
        calibrating = self.loop.job is not None or self.fitting.busy
        what = 'calibration' if calibrating else 'servoing'
        self.fitting.drop()                      # a running fit finishes unused
        self.loop.cancel()
        if calibrating:
            self.pub_pos.publish(Float64MultiArray(data=[float(v) for v in self.job_q0]))
        self._report()
        message = f'{what} cancelled' + ('; the robot sent back to where it started'
                                         if calibrating else '')
        self.get_logger().info(message)
        return message

    def _on_cancel(self, request, response):
        response.success, response.message = True, self._cancel()
        return response

    def _start_calibrate(self) -> str:
        p, loop = self.params, self.loop
        if loop.enabled or loop.job is not None or self.fitting.busy:
            raise Refused('busy: disable or cancel first')
        newest = loop.joint_buffer.newest
        if newest is None or loop.last[0] is None:
            raise Refused('no joint_states or frames yet')
        q = newest[1]
        if self.mode == 'pbvs_stereo':
            if any(t is None for t in loop.trackers):
                raise Refused('set_reference first: both cameras must track the object')
            loop.job = StereoCalibrationJob(q, self.model, p['stereo_points'], p['stereo_range'],
                                            p['calibration_approach'], starts=p['stereo_starts'],
                                            settle=p['calibration_settle'])
        else:
            loop.job = AffineCalibrationJob(q, p['calibration_grid'], p['calibration_step'],
                                            p['calibration_approach'],
                                            p['calibration_pattern'],
                                            settle=p['calibration_settle'])
        self.job_q0 = q
        self.calibration_result = ('', {})
        self.ramp = SetpointRamp(q, p['calibration_speed'], self._now())
        loop.state = ServoState.CALIBRATING
        total = loop.job.walk.progress[1]
        loop.detail['calibration'] = f'0/{total}'
        message = f'calibration started: {total} set-points'
        self.get_logger().info(message)
        self._drive_job()
        self._report()
        return message

    def _on_calibrate(self, request, response):
        return serve_trigger(self._start_calibrate, response, self, 'visual_servo/calibrate')

    def _calibration_feedback(self, values: dict):
        progress = str(values.get('calibration', ''))
        done, _, total = progress.partition('/')
        fb = CameraCalibration.Feedback(phase='walking' if total else progress)
        if total:
            fb.done, fb.total = int(done), int(total)
        return fb

    def _calibration_result(self, outcome: str, values: dict):
        path, figures = self.calibration_result if outcome == 'calibrated' else ('', {})
        return from_status(CameraCalibration.Result, {**figures, 'outcome': outcome, 'file': path})

    # -- calibration -------------------------------------------------------------------------

    def _drive_job(self) -> None:
        """The position set-point toward the walk's next set-point at ``calibration_speed``
        (so that the trackers follow), then held there."""
        sp = self.loop.job.walk.setpoint()
        if sp is None or self.ramp is None:
            return
        cmd = self.ramp.step(sp, self._now())
        self.pub_pos.publish(Float64MultiArray(data=[float(v) for v in cmd]))

    def _job_frame(self, cam: int, frame: Frame) -> None:
        loop, job = self.loop, self.loop.job
        taken = False
        if isinstance(job, AffineCalibrationJob):
            if cam == 0:
                taken = job.frame(frame.t, frame.image, frame.state['pixel_size'])
        else:
            T = loop.clocks[cam].period or 0.0
            first, other = loop.tracked[0], loop.tracked[1]
            if cam == 0 and first is not None and other is not None and \
                    abs(other[0] - frame.t) <= max(T, 1e-3) * 2:
                # the camera-2 frame must also be taken after arrival: its stamp is close
                taken = job.frame(min(frame.t, other[0]), loop.camera_xy(0, first[1]),
                                  loop.camera_xy(1, other[1]))
        if taken:
            done, total = job.walk.progress
            loop.detail['calibration'] = f'{done}/{total}'
            if done % 5 == 0 or done == total:
                self.get_logger().info(f'calibration: {done}/{total} set-points')
        if job.walk.done:
            self._finish_job()

    def _finish_job(self) -> None:
        """All set-points visited: back to the start, and fit in a worker thread (the stereo
        fit takes seconds; frames, joints and services keep being served meanwhile)."""
        job, self.loop.job = self.loop.job, None
        self.pub_pos.publish(Float64MultiArray(data=[float(v) for v in self.job_q0]))
        self.loop.detail['calibration'] = 'fitting'
        self.get_logger().info(f'calibration: fitting {len(job.walk.samples)} samples')
        self.fitting.start(job.finish, tag=job)

    def _fit_done(self, job, result, error: BaseException | None) -> None:
        loop, p = self.loop, self.params
        if error is not None:
            loop.failed(f'calibration: {error}')
            return
        path = output_path(p['camera_file'] if isinstance(job, AffineCalibrationJob)
                         else p['stereo_file'])
        message, values = job.save(result, path)
        self.calibration_result = (str(path), values)
        self.get_logger().info(message)
        loop.detail.update(values, calibration='done')
        loop.state = ServoState.CALIBRATED
        loop.trackers = [None] * len(loop.trackers)      # the walk moved the object
        loop.reference = None

    # -- timer, robot limits, status -------------------------------------------------------

    def _tick(self) -> None:
        loop = self.loop
        loop.tick()
        if loop.job is not None:
            silent = loop.job_silence()
            if silent is not None:
                loop.job = None
                self.fitting.drop()
                loop.fail(f'calibration: no frame for {silent:.1f} s (the camera stopped?)')
            else:
                self._drive_job()
        done = self.fitting.poll()
        if done is not None:
            self._fit_done(*done)
        self._report()

    def _robot_limits(self, vmax: np.ndarray) -> None:
        own = np.array(self.params['max_velocity'])
        over = [f'j{i + 1} {own[i]:g} > {vmax[i]:g}' for i in range(6) if own[i] > vmax[i]]
        if over:
            self.get_logger().warning(f'max_velocity above the robot\'s own ({", ".join(over)}):'
                                      ' commands are scaled into the robot\'s')
        else:
            self.get_logger().info('the robot\'s max_velocity is known; ours is within it')

    def _report(self) -> None:
        message, level, values = self.loop.status()
        self.status.publish(message, level, **values)

    def shutdown(self) -> None:
        """SIGINT/SIGTERM: zero velocity once when servoing or calibrating moved the robot
        (the driver's watchdog would stop it too, command_timeout later)."""
        if self.loop.stop():
            self.get_logger().info('stopping: zero velocity sent')


def main() -> int:
    return run_node(VisualServoNode)


if __name__ == '__main__':
    sys.exit(main())
