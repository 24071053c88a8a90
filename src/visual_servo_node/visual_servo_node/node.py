"""visual_servo_node: visual servoing of the robot from images, their state and the joints.

Modes (``mode``): ``center_homography`` (KLT + RANSAC homography centring, depth from
``autofocus/depth``), ``ibvs_calibrated`` / ``ibvs_uncalibrated`` (optimal controller on a
calibrated or RLS-estimated image Jacobian), ``pbvs_stereo`` (two cameras in the namespaces
``stereo_cameras``). Reads ``sem/image`` + ``sem/state`` (per camera), ``/joint_states``,
``autofocus/depth`` and ``visual_servo/target``; never ``sim/*``. Commands
``velocity_controller/commands`` while servoing and ``position_controller/commands`` while
calibrating. Services: ``visual_servo/enable``, ``set_reference``, ``calibrate``, ``cancel``.

Safety: no command from a frame older than ``stale_periods`` frame periods (and zero once
when the last command's frame becomes that old); a lost object (too few inliers, out of the
frame) sends zero once, reports ``lost`` and waits for a new reference; commands are scaled
into ``max_velocity``; disabling sends zero once.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, Range
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import repo_path
from sem_ros.background import Background
from sem_ros.conversions import JointStateError, joint_vectors, stamp_ns
from sem_ros.frames import Frame, FrameSync
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters, numbers
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher
from visual_servo_node.calibration_jobs import AffineCalibrationJob, StereoCalibrationJob
from visual_servo_node.camera_calibration import AffineCamera, StereoCalibration
from visual_servo_node.control import PlayCrossing, RlsJacobian, clamp
from visual_servo_node.loop import FrameClock, JointBuffer
from visual_servo_node.servo import (
    Command,
    HomographyCentering,
    Measurement,
    OptimalIbvs,
    StereoPbvs,
    image_to_camera,
)
from visual_servo_node.tracking import HomographyTracker

MODES = ['center_homography', 'ibvs_calibrated', 'ibvs_uncalibrated', 'pbvs_stereo']
JOINT_HISTORY_S = 5.0     # s: long enough for slow frames at a high real-time factor; a frame
                          # up to this far past the last joint_states waits for newer ones
JOINT_HOLD_S = 0.5        # s: a frame this far past the last joint_states uses them as they are


# ROS seconds without a frame after which a calibration job (affine grid, stereo) fails
JOB_FRAME_SILENCE = 5.0


class VisualServoNode(Node):
    def __init__(self):
        super().__init__('visual_servo_node')
        self.params = p = Parameters(self)
        self.mode = p.declare('mode', 'center_homography', 'servo scheme', choices=MODES,
                              read_only=True)
        p.declare('gain', 1.0, 'proportional gain λ of centring and PBVS [1/s] (the stereo '
                  'paper\'s per-frame λ is λ·frame rate)', lo=0.0, hi=100.0)
        p.declare('max_step', 0.5, 'centring: at most this fraction of the error is corrected '
                  'per frame period (caps gain × period: a loop one frame late rings near 1)',
                  lo=0.01, hi=10.0)
        p.declare('depth_gain', 1.0, 'centring: relative gain of the depth axis', lo=0.0,
                  hi=10.0)
        p.declare('use_depth', True, 'centring: drive the depth axis from autofocus/depth')
        p.declare('feed_forward', True, 'centring: compensate the TCP motion of the revolute '
                  'joints (measured velocities, kinematic model) on the stages')
        p.declare('depth_timeout', 1.0, 'autofocus/depth older than this is not used [s]',
                  lo=0.01, hi=60.0)
        p.declare('q_weights', [0.9, 0.9], 'IBVS: diagonal of Q (image error weights)',
                  validate=numbers(2, 'positive'))
        p.declare('l_weights', [0.025, 0.05], 'IBVS: diagonal of L (velocity weights), one '
                  'per driven joint', validate=numbers(None, 'positive'))
        p.declare('step_unit', 7.0 / 33.0, 'IBVS: u is in units of this many image pixels '
                  'per frame period (7/33: 7 px/s on the paper\'s 33 Hz camera)', lo=1e-4,
                  hi=1e3)
        p.declare('ibvs_joints', [0, 1], 'IBVS: driven joints (indices of j1-j3)',
                  read_only=True)
        p.declare('camera_file', 'runs/affine_camera.yaml', 'affine camera YAML (written by '
                  'calibrate in the IBVS modes, read by ibvs_calibrated)')
        p.declare('initial_jacobian', [0.0], 'ibvs_uncalibrated: initial 2 × k Jacobian, row '
                  'by row [px/m] ([0]: from camera_file)')
        p.declare('rls_forgetting', 0.95, 'ibvs_uncalibrated: RLS forgetting factor λ',
                  lo=0.5, hi=1.0)
        p.declare('rls_p0', 1e12, 'ibvs_uncalibrated: initial RLS covariance [1/m²]',
                  lo=1.0, hi=1e20)
        p.declare('play_crossing', 1.5, 'the play is crossed within this time (at least three '
                  'command periods of `rate`) once the wanted motion of an axis has reversed for '
                  '8 frames [s] (0: not compensated)', lo=0.0, hi=10.0, read_only=True)
        p.declare('object_centre', [-1.0, -1.0], 'object centre in the reference frame [px] '
                  '(negative: the image centre)')
        p.declare('feature_radius', 100.0, 'features are taken within this radius of the '
                  'object centre [px]', lo=5.0, hi=5000.0)
        p.declare('object_segmentation', True, 'features only on the object\'s region, '
                  'segmented from the reference frame (false: the whole disc of '
                  'feature_radius, static background included)')
        p.declare('max_features', 100, 'KLT features', lo=8, hi=2000)
        p.declare('min_inliers', 12, 'homography inliers below which the object is lost',
                  lo=4, hi=1000)
        p.declare('ransac_px', 1.5, 'RANSAC reprojection threshold [px]', lo=0.1, hi=50.0)
        # the robot's own limits, once its parameter service answered: ours may not exceed
        # them (the driver refuses, and so stops at, a command beyond its limit)
        self.robot_vmax: np.ndarray | None = None
        p.declare('max_velocity', [0.5e-3, 0.5e-3, 0.5e-3, 0.0, 0.0, 0.0],
                  'per-joint velocity limits [m/s, rad/s]; the command is scaled into them '
                  'and into the robot\'s own max_velocity', validate=self._check_max_velocity)
        p.declare('robot_node', 'robot_driver_node', 'the driver whose max_velocity bounds '
                  'ours (read from its parameter service)', read_only=True)
        p.declare('converge_px', 1.0, 'converged when the image error stays below [px]',
                  lo=0.0, hi=1000.0)
        p.declare('converge_frames', 5, 'for this many frames', lo=1, hi=1000)
        p.declare('stale_periods', 2.0, 'a frame older than this many frame periods is never '
                  'used', lo=1.0, hi=20.0)
        p.declare('model_file', 'config/robot_nominal.yaml', 'the robot model (nominal or '
                  'calibrated): its chain and joint names, its drives\' play (backlash: every '
                  'mode takes it up when its motion reverses, and the Jacobian estimate of '
                  'ibvs_uncalibrated follows the axes behind it) and base_camera_rpy (camera 1 '
                  'in the robot base)', read_only=True)
        p.declare('stereo_cameras', ['cam1', 'cam2'], 'pbvs_stereo: camera namespaces',
                  read_only=True)
        p.declare('stereo_file', 'runs/stereo_calibration.yaml', 'pbvs_stereo: camera-to-world '
                  'transforms (written by calibrate, read at enable)')
        p.declare('calibration_pattern', 'circles', 'affine calibration target points',
                  choices=['circles', 'squares'])
        p.declare('calibration_grid', 7, 'affine calibration: n × n serpentine', lo=2, hi=50)
        p.declare('calibration_step', 1e-6, 'affine calibration: step [m]', lo=1e-9, hi=1e-3)
        p.declare('calibration_approach', 5e-6, 'set-points approached from below by [m] '
                  '(more than the backlash)', lo=0.0, hi=1e-3)
        p.declare('calibration_settle', 0.2, 'calibration: a frame is taken once it starts '
                  'this long after the robot arrived [s]', lo=0.0, hi=10.0)
        p.declare('calibration_speed', 0.2e-3, 'calibration moves at this speed [m/s]',
                  lo=1e-7, hi=1e-2)
        p.declare('stereo_points', 30, 'stereo calibration: points on the 3-D path', lo=6,
                  hi=1000)
        p.declare('stereo_range', 150e-6, 'stereo calibration: path half range [m]', lo=1e-7,
                  hi=5e-3)
        p.declare('stereo_starts', 20, 'stereo calibration: random LM starts', lo=1, hi=200)
        p.declare('rate', 20.0, 'command keep-alive and status rate [1/s]', lo=1.0, hi=200.0,
                  read_only=True)

        try:
            self.model = KinematicModel.load(repo_path(p['model_file']))
        except (OSError, ModelError, ValueError, KeyError) as exc:
            raise StartupError(f'model_file {p["model_file"]}: {exc}') from None
        self._warn = RateLimitedLog(self.get_logger().warning)

        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        cams = list(p['stereo_cameras']) if self.mode == 'pbvs_stereo' else ['']
        if self.mode == 'pbvs_stereo' and len(cams) != 2:
            raise StartupError('stereo_cameras must name two camera namespaces')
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
        self._robot_params = AsyncParameterClient(self, p['robot_node'])
        self._limits_pending = None
        self._limits_timer = self.create_timer(1.0, self._ask_robot_limits)

        n = len(cams)
        self.joint_buffer = JointBuffer(JOINT_HISTORY_S, JOINT_HOLD_S)
        self.depth: tuple[float, float] | None = None         # (range, stamp s)
        self.last: list[Frame | None] = [None] * n             # last frame per camera
        self.clocks = [FrameClock() for _ in range(n)]        # frame timing per camera
        self.trackers: list[HomographyTracker | None] = [None] * n
        self.tracked: list[tuple[float, np.ndarray] | None] = [None] * n   # (stamp, centre)
        self.target: np.ndarray | None = None                  # px (and z offset in pbvs)
        self.target_t: float | None = None
        self.target_v = np.zeros(3)
        self.reference: dict | None = None
        self.law = None
        self.enabled = False
        self.state = 'idle'
        self.detail: dict = {}
        self.last_cmd: tuple[np.ndarray, float, int] | None = None   # (qdot, frame t, cam)
        # a servoed frame newer than the joint_states: commanded once they reach its time
        self.pending: tuple[Frame, float] | None = None
        self.converged_frames = 0
        self.job = None
        self.job_cmd = np.zeros(6)
        self.fitting = Background('fit')               # the fit of a finished walk
        # A velocity is held until the next one is sent: crossing slower than three sends, a
        # late one cannot carry the drive past the play and push the stage (at 10 Hz sends on
        # simulated time, a crossing of one send period made 7 of 18 configurations of the
        # calibration test oscillate and time out).
        crossing = p['play_crossing'] and max(p['play_crossing'], 3.0 / p['rate'])
        self.play = PlayCrossing(self.model.play, crossing)
        self.job_sent = -math.inf
        self.frames = 0
        self.create_timer(1.0 / p['rate'], self._tick)
        self._report()

    # -- inputs ----------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _joints(self, msg: JointState) -> None:
        try:
            q, qd = joint_vectors(msg, self.model.names)
        except JointStateError as exc:
            self._warn('joints', f'ignoring {exc}')
            return
        if qd is None:
            qd = np.zeros(len(q))
        t = stamp_ns(msg.header.stamp) * 1e-9
        problem = self.joint_buffer.add(t, q, qd)      # (a much older one: a new sim clock)
        if problem is not None:
            self._warn('joints', f'ignoring {problem}')
            return
        self.play.joints(q, t)
        if self.job is not None:
            self.job.walk.joints(q, qd, t)
        if self.pending is not None and t >= self.pending[0].t:
            frame, T = self.pending
            self.pending = None
            self._servo_pending(frame, T)

    def _depth(self, msg: Range) -> None:
        if not math.isfinite(msg.range) or msg.range <= 0:
            self._warn('depth', f'ignoring autofocus/depth {msg.range!r}')
            return
        self.depth = (float(msg.range), stamp_ns(msg.header.stamp) * 1e-9)

    def _target(self, msg: PointStamped) -> None:
        x, y, z = msg.point.x, msg.point.y, msg.point.z
        if not all(math.isfinite(v) for v in (x, y, z)):
            self._warn('target', f'refusing target ({x}, {y}, {z}): not finite; keeping the '
                                 'previous one')
            return
        frame = self.last[0]
        if frame is not None:
            h, w = frame.image.shape
            if not (0 <= x <= w - 1 and 0 <= y <= h - 1):
                self._warn('target_outside', f'refusing target ({x:.1f}, {y:.1f}) px: outside '
                                             f'the {w}×{h} frame; keeping the previous one')
                return
        t = stamp_ns(msg.header.stamp) * 1e-9 or self._now()
        if self.target is not None and self.target_t is not None and t > self.target_t:
            self.target_v = (np.array([x, y, z]) - self.target) / (t - self.target_t)
        else:
            self.target_v = np.zeros(3)
        self.target, self.target_t = np.array([x, y, z]), t

    def next_target(self, tgt: np.ndarray, T: float) -> np.ndarray:
        """f*(k+1): the target one frame period ahead, from its recent velocity (a target
        not updated for 0.5 s is taken as still)."""
        if self.target_t is None or self._now() - self.target_t > 0.5:
            return tgt
        return tgt + self.target_v * T

    # -- frames ----------------------------------------------------------------------------

    def _frame(self, cam: int, frame: Frame) -> None:
        now = self._now()
        if not self.clocks[cam].add(frame.t, now):
            self._warn('order', 'skipping a frame not newer than the last one')
            return
        self.last[cam] = frame
        if cam == 0:
            self.frames += 1
        # Every frame is tracked, in order (KLT needs small steps); only fresh ones command.
        if self.trackers[cam] is not None:
            res = self.trackers[cam].update(frame.image)
            self.detail['inliers'] = res.inliers
            if not res.ok:
                self._lose(f'camera {cam + 1}: {res.reason}' if len(self.trackers) > 1
                           else res.reason)
                return
            self.tracked[cam] = (frame.t, np.array(res.centre))
            if cam == 0:
                obj = PointStamped()
                obj.header = frame.msg.header
                obj.point.x, obj.point.y = float(res.centre[0]), float(res.centre[1])
                self.pub_obj.publish(obj)
        clock = self.clocks[cam]
        T, stale = clock.period, clock.stale(frame.t, now, self.params['stale_periods'])
        if stale is not None:
            age, limit = stale
            self._warn('stale', f'a frame {age:.3f} s old (more than {limit:.3f} s after its '
                                'end): tracked, but no command from stale frames')
            self._zero_once()
            return
        if self.job is not None:
            self._job_frame(cam, frame)
            return
        if cam == 0 and self.enabled and self.law is not None and T is not None and \
                self.tracked[0] is not None and self.reference is not None:
            self._servo(frame, T)

    def _servo(self, frame: Frame, T: float) -> None:
        q = self.joint_buffer.at(frame.t)
        if q is None and self.joint_buffer.lags(frame.t):
            # The drive's joint_states lag the frame (a loaded machine, a high real-time
            # factor): the frame waits for them (_joints) rather than being dropped; a newer
            # frame replaces it, and one gone stale meanwhile commands nothing.
            self.pending = (frame, T)
            return
        self.pending = None
        if q is None:
            self._warn('joints', 'no joint_states near the frame time: no command')
            self._zero_once()
            return
        centre = self.tracked[0][1]
        px = frame.state['pixel_size']
        tgt = self.target if self.target is not None else self.reference['target']
        try:
            cmd = self._command(frame, centre, tgt, q, T, px)
        except (np.linalg.LinAlgError, ValueError) as exc:
            self._fail(f'control law: {exc}')
            return
        if cmd is None:
            return
        if not np.all(np.isfinite(cmd.qdot)):
            self._fail('the control law gave a non-finite velocity')
            return
        self.play.wanted(cmd.qdot if cmd.qdot_image is None else cmd.qdot_image)
        self._send_servo(cmd.qdot)
        self.last_cmd = (cmd.qdot, frame.t, 0)
        err = Vector3Stamped()
        err.header.stamp = frame.msg.header.stamp
        err.header.frame_id = frame.msg.header.frame_id
        err.vector.x, err.vector.y, err.vector.z = (float(v) for v in cmd.error)
        self.pub_err.publish(err)
        self.detail['error_px'] = cmd.error_px
        self.detail['error_z'] = float(cmd.error[2]) if self.detail.get('depth_input') \
            in (None, 'driven') else math.nan      # not measured: no depth error to show
        if cmd.error_px <= self.params['converge_px']:
            self.converged_frames += 1
        else:
            self.converged_frames = 0
        self.state = 'converged' if self.converged_frames >= self.params['converge_frames'] \
            else 'servoing'

    def _servo_pending(self, frame: Frame, T: float) -> None:
        """The waiting frame, now that joint_states cover its time: commanded unless it went
        stale meanwhile, or servoing stopped or lost the object."""
        if not (self.enabled and self.job is None and self.law is not None and
                self.reference is not None and self.tracked[0] is not None):
            return
        limit = self.clocks[0].max_age(self.params['stale_periods'])
        age = self.clocks[0].age(frame.t, self._now())
        if limit is not None and age > limit:
            self._warn('stale', f'a frame {age:.3f} s old when its joint_states came (more '
                                f'than {limit:.3f} s after its end): no command')
            self._zero_once()
            return
        self._servo(frame, T)

    def _command(self, frame: Frame, centre, tgt, q, T, px) -> Command | None:
        """The frame's measurement, with what this mode's law needs besides, through the
        law; None when an input it needs is missing (the reason is logged)."""
        m = Measurement(np.asarray(centre, dtype=float), tgt[:2], q, px, frame.t, T)
        if self.mode == 'center_homography':
            m.depth_error = self._depth_error(frame.t)
            if self.params['feed_forward']:
                m.qdot = self.joint_buffer.velocities_at(frame.t)
        elif self.mode.startswith('ibvs'):
            m.next_target = self.next_target(tgt, T)[:2]
        else:                       # pbvs_stereo: both cameras' tracks of about the same time
            other = self.tracked[1]
            T2 = self.clocks[1].period or T
            if other is None or \
                    abs(other[0] - frame.t) > max(T, T2) * self.params['stale_periods']:
                self._warn('stereo', 'no recent frame of camera 2: no command')
                self._zero_once()
                return None
            m.cameras_xy = (self._camera_xy(0, centre), self._camera_xy(1, other[1]))
            m.target_3d = np.array([*self._camera_xy(0, tgt[:2]),
                                    self.reference['z1'] + tgt[2]])
        return self.law.command(m)

    def _depth_error(self, t: float) -> float | None:
        """Centring: the depth from focus against the reference's, None (the depth axis
        held) when not used or when autofocus/depth is missing or stale (said in
        ``depth_input``)."""
        ref_depth = self.reference.get('depth')
        self.detail['depth_input'] = 'off'
        if not self.params['use_depth'] or ref_depth is None:
            return None
        if self.depth is not None and abs(self.depth[1] - t) <= self.params['depth_timeout']:
            self.detail['depth_input'] = 'driven'
            return self.depth[0] - ref_depth
        gone = 'missing' if self.depth is None else f'stale ({t - self.depth[1]:.1f} s old)'
        self.detail['depth_input'] = f'lost: autofocus/depth {gone}'
        self._warn('depth', f'autofocus/depth is {gone}: the depth axis is held until it '
                            'comes back')
        return None

    # -- services --------------------------------------------------------------------------

    def _on_set_reference(self, request, response):
        if self.job is not None:
            response.success, response.message = False, 'calibrating; cancel first'
            return response
        try:
            self._set_reference()
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().error(f'set_reference refused: {exc}')
            return response
        response.success = True
        response.message = (f'reference at ({self.reference["centre"][0]:.1f}, '
                            f'{self.reference["centre"][1]:.1f}) px with '
                            f'{[len(t.ref_pts) for t in self.trackers]} features on the '
                            f'object ({", ".join(t.segmentation for t in self.trackers)})')
        self.get_logger().info(response.message)
        return response

    def _set_reference(self) -> None:
        p = self.params
        if any(f is None for f in self.last):
            raise ValueError('no frame yet from ' + ('both cameras' if len(self.last) > 1
                                                     else 'the camera'))
        # The reference is the object as it is now: not a frame from before a gap (a camera
        # stopped or replaced: a new camera's frames can reach this node seconds after they
        # reach other subscribers), which the next frame may not resemble.
        now = self._now()
        for cam, f in enumerate(self.last):
            stale = self.clocks[cam].stale(f.t, now, self.params['stale_periods'])
            if stale is not None:
                age, limit = stale
                which = f'camera {cam + 1}' if len(self.last) > 1 else 'the camera'
                raise ValueError(f'the last frame from {which} is {age:.3f} s old (stale: more '
                                 f'than {limit:.3f} s); no reference on it')
        trackers = []
        for f in self.last:
            h, w = f.image.shape
            oc = list(p['object_centre'])
            centre = ((w - 1) / 2, (h - 1) / 2) if min(oc) < 0 else (oc[0], oc[1])
            trackers.append(HomographyTracker(f.image, centre, p['feature_radius'],
                                              p['max_features'], p['min_inliers'],
                                              ransac_px=p['ransac_px'],
                                              segment=p['object_segmentation']))
        f0 = self.last[0]
        h, w = f0.image.shape
        ref = {'centre': trackers[0].centre, 'target': np.array([(w - 1) / 2, (h - 1) / 2, 0.0])}
        if self.mode == 'center_homography' and p['use_depth']:
            if self.depth is not None and abs(self.depth[1] - f0.t) <= p['depth_timeout']:
                ref['depth'] = self.depth[0]
            else:
                self.get_logger().warning('no recent autofocus/depth at the reference: the '
                                          'depth axis will not be driven')
        self.trackers = trackers
        self.tracked = [(f.t, np.array(t.centre)) for f, t in zip(self.last, trackers,
                                                                   strict=True)]
        if self.mode == 'pbvs_stereo':
            ref['cams'] = [self._camera_xy(i, t.centre) for i, t in enumerate(trackers)]
        self.reference = ref
        self._reference_depth()
        self.converged_frames = 0
        if self.state == 'lost' or self.state.startswith('failed'):
            self.state = 'servoing' if self.enabled else 'idle'

    def _camera_xy(self, cam: int, uv) -> np.ndarray:
        """An image position of camera ``cam`` in its camera frame [m] (its last frame's
        size and pixel size)."""
        f = self.last[cam]
        return image_to_camera(uv, (f.image.shape[1], f.image.shape[0]), f.state['pixel_size'])

    def _reference_depth(self) -> None:
        """pbvs_stereo: camera 1's depth of the reference, once the calibration is known."""
        ref = self.reference
        if self.mode == 'pbvs_stereo' and ref is not None and self.law is not None:
            ref['z1'] = self.law.calib.depth(*ref['cams'])

    def _build_law(self):
        p = self.params
        mode = self.mode
        if mode == 'center_homography':
            return HomographyCentering(self.model, self.model.R_base_cam(), p['gain'],
                                       p['depth_gain'], p['max_step'])
        if mode == 'pbvs_stereo':
            calib = StereoCalibration.load(repo_path(p['stereo_file']))
            return StereoPbvs(self.model, calib, p['gain'])
        joints = [int(j) for j in p['ibvs_joints']]
        if not joints or any(j not in (0, 1, 2) for j in joints):
            raise ValueError('ibvs_joints must be indices among 0, 1, 2')
        L = np.diag(np.array(p['l_weights'], dtype=float)[:len(joints)])
        if L.shape != (len(joints), len(joints)):
            raise ValueError(f'l_weights needs {len(joints)} values')
        Q = np.diag(np.array(p['q_weights'], dtype=float))
        init = list(p['initial_jacobian'])
        if mode == 'ibvs_uncalibrated' and any(init):
            J0 = np.array(init, dtype=float)
            if J0.size != 2 * len(joints) or not np.all(np.isfinite(J0)):
                raise ValueError(f'initial_jacobian needs 2 × {len(joints)} finite values')
            J0 = J0.reshape(2, len(joints))
        else:
            J0 = AffineCamera.load(repo_path(p['camera_file'])).J[:, joints]
        rls = None
        if mode == 'ibvs_uncalibrated':
            rls = RlsJacobian(J0, p['rls_forgetting'], p['rls_p0'], self.model.play[joints])
        return OptimalIbvs(J0, joints, Q, L, p['step_unit'], rls)

    def _on_enable(self, request, response):
        if not request.data:
            was = self.enabled
            self.enabled = False
            self._send(np.zeros(6))
            self.last_cmd = None
            if self.job is None and self.state == 'servoing':
                self.state = 'idle'          # an outcome (converged, lost, failed) stays
            response.success, response.message = True, 'disabled' if was else 'already disabled'
            return response
        if self.job is not None or self.fitting.busy:
            response.success, response.message = False, 'calibrating; cancel first'
            return response
        try:
            self.law = self._build_law()
        except (OSError, ValueError, KeyError, TypeError) as exc:
            response.success, response.message = False, f'cannot build the {self.mode} law: {exc}'
            self.get_logger().error(response.message)
            return response
        self._reference_depth()
        self.enabled = True
        self.converged_frames = 0
        self.state = 'servoing' if self.reference is not None else 'idle'
        response.success = True
        response.message = f'{self.mode} enabled' + (
            '' if self.reference is not None else '; waiting for set_reference')
        self.get_logger().info(response.message)
        return response

    def _on_cancel(self, request, response):
        what = 'calibration' if self.job is not None or self.fitting.busy else 'servoing'
        self.job = None
        self.fitting.drop()                      # a running fit finishes unused
        self.enabled = False
        self._send(np.zeros(6))
        self.last_cmd = None
        self.state = 'cancelled'
        response.success, response.message = True, f'{what} cancelled'
        self.get_logger().info(response.message)
        return response

    def _on_calibrate(self, request, response):
        p = self.params
        if self.enabled or self.job is not None or self.fitting.busy:
            response.success, response.message = False, 'busy: disable or cancel first'
            return response
        newest = self.joint_buffer.newest
        q = newest[1] if newest is not None else None
        if q is None or self.last[0] is None:
            response.success, response.message = False, 'no joint_states or frames yet'
            return response
        if self.mode == 'pbvs_stereo':
            if any(t is None for t in self.trackers):
                response.success = False
                response.message = 'set_reference first: both cameras must track the object'
                return response
            self.job = StereoCalibrationJob(q, self.model, p['stereo_points'], p['stereo_range'],
                                            p['calibration_approach'], starts=p['stereo_starts'],
                                            settle=p['calibration_settle'])
        else:
            self.job = AffineCalibrationJob(q, p['calibration_grid'], p['calibration_step'],
                                            p['calibration_approach'],
                                            p['calibration_pattern'],
                                            settle=p['calibration_settle'])
        self.job_q0 = q
        self.job_cmd = np.array(q, dtype=float)
        self.state = 'calibrating'
        self.job_sent = self._now()
        total = self.job.walk.progress[1]
        response.success = True
        response.message = f'calibration started: {total} set-points'
        self.get_logger().info(response.message)
        self._drive_job()
        return response

    # -- calibration -------------------------------------------------------------------------

    def _drive_job(self) -> None:
        """Move the position set-point toward the walk's next set-point at
        ``calibration_speed`` (so that the trackers follow), then hold it there."""
        sp = self.job.walk.setpoint()
        if sp is None:
            return
        now = self._now()
        dt = min(max(now - self.job_sent, 0.0), 0.2)
        step = self.params['calibration_speed'] * dt
        d = sp - self.job_cmd
        dist = float(np.linalg.norm(d[:3]))
        if dist > step:
            self.job_cmd = self.job_cmd + d * (step / dist)
        else:
            self.job_cmd = sp.copy()
        self.pub_pos.publish(Float64MultiArray(data=[float(v) for v in self.job_cmd]))
        self.job_sent = now

    def _job_frame(self, cam: int, frame: Frame) -> None:
        job = self.job
        T = self.clocks[cam].period or 0.0
        start = frame.t
        if isinstance(job, AffineCalibrationJob):
            if cam == 0:
                taken = job.frame(start, frame.image, frame.state['pixel_size'])
            else:
                taken = False
        else:
            other = self.tracked[1]
            taken = False
            if cam == 0 and other is not None and abs(other[0] - frame.t) <= max(T, 1e-3) * 2:
                # the camera-2 frame must also be taken after arrival: its stamp is close
                taken = job.frame(min(start, other[0]), self._camera_xy(0, self.tracked[0][1]),
                                  self._camera_xy(1, other[1]))
        if taken:
            done, total = job.walk.progress
            self.detail['calibration'] = f'{done}/{total}'
            if done % 5 == 0 or done == total:
                self.get_logger().info(f'calibration: {done}/{total} set-points')
        if job.walk.done:
            self._finish_job()

    def _finish_job(self) -> None:
        """All set-points visited: back to the start, and fit in a worker thread (the stereo
        fit takes seconds; frames, joints and services keep being served meanwhile)."""
        job, self.job = self.job, None
        self.pub_pos.publish(Float64MultiArray(data=[float(v) for v in self.job_q0]))
        self.detail['calibration'] = 'fitting'
        self.get_logger().info(f'calibration: fitting {len(job.walk.samples)} samples')
        self.fitting.start(job.finish, tag=job)

    def _fit_done(self, job, result, error: BaseException | None) -> None:
        p = self.params
        if error is not None:
            self.state = f'failed: calibration: {error}'
            self.get_logger().error(self.state)
            return
        if isinstance(result, AffineCamera):
            path = repo_path(p['camera_file'])
            path.parent.mkdir(parents=True, exist_ok=True)
            result.save(path)
            self.get_logger().info(
                f'affine camera: pixel size {result.pixel_size * 1e6:.4f} µm, axis rotation '
                f'{math.degrees(result.rotation):.3f}°, residual {result.residual_px:.3f} px '
                f'({result.points} points × {result.frames} frames) -> {path}')
            self.detail.update(pixel_size=result.pixel_size, residual_px=result.residual_px)
        else:
            path = repo_path(p['stereo_file'])
            path.parent.mkdir(parents=True, exist_ok=True)
            result.save(path, len(job.walk.samples))
            np.savez(path.with_suffix('.npz'), **job.data)
            self.get_logger().info(
                f'stereo calibration: residuals {result.residual[0] * 1e6:.3f} / '
                f'{result.residual[1] * 1e6:.3f} µm r.m.s. over {len(job.walk.samples)} '
                f'points -> {path}')
            self.detail.update(residual_m=max(result.residual))
        self.state = 'calibrated'
        self.detail['calibration'] = 'done'
        self.trackers = [None] * len(self.trackers)      # the walk moved the object
        self.reference = None

    # -- outputs -----------------------------------------------------------------------------

    def _send(self, qdot: np.ndarray) -> None:
        self.pub_vel.publish(Float64MultiArray(data=[float(v) for v in qdot]))
        self.play.sent(self._now(), qdot)

    def _send_servo(self, qdot: np.ndarray) -> None:
        """A servo law's velocity, with the play crossing of the newest joints, scaled into
        ``max_velocity`` and the robot's limits."""
        limit = np.array(self.params['max_velocity'])
        if self.robot_vmax is not None:
            limit = np.minimum(limit, self.robot_vmax)
        self._send(clamp(self.play.command(qdot, self._now()), limit))

    def _check_max_velocity(self, value) -> str | None:
        problem = numbers(6, 'non-negative')(value)
        if problem is None and self.robot_vmax is not None:
            over = [i for i in range(6) if value[i] > self.robot_vmax[i]]
            if over:
                i = over[0]
                problem = (f'index {i} (j{i + 1}) {value[i]!r} is above the robot\'s own '
                           f'limit {float(self.robot_vmax[i])!r}')
        return problem

    def _ask_robot_limits(self) -> None:
        """Until the driver answered: ask it for its max_velocity (a 1 s timer)."""
        if self.robot_vmax is not None or self._limits_pending is not None:
            return
        if not self._robot_params.services_are_ready():
            return
        self._limits_pending = self._robot_params.get_parameters(['max_velocity'])
        self._limits_pending.add_done_callback(self._robot_limits)

    def _robot_limits(self, future) -> None:
        self._limits_pending = None
        try:
            values = list(future.result().values[0].double_array_value)
        except Exception as exc:        # no answer, or no such parameter: asked again
            self._warn('robot_limits', f'the robot\'s max_velocity is not known yet: {exc}')
            return
        if len(values) != 6 or not all(math.isfinite(v) and v >= 0 for v in values):
            self._warn('robot_limits', f'the robot answered max_velocity {values}: ignored')
            return
        self.robot_vmax = np.array(values)
        self._limits_timer.cancel()
        own = np.array(self.params['max_velocity'])
        over = [f'j{i + 1} {own[i]:g} > {values[i]:g}' for i in range(6) if own[i] > values[i]]
        if over:
            self.get_logger().warning(f'max_velocity above the robot\'s own ({", ".join(over)}):'
                                      ' commands are scaled into the robot\'s')
        else:
            self.get_logger().info('the robot\'s max_velocity is known; ours is within it')

    def _zero_once(self) -> None:
        if self.last_cmd is not None:
            self._send(np.zeros(6))
            self.last_cmd = None

    def _lose(self, reason: str) -> None:
        was_moving = self.last_cmd is not None
        if self.enabled or self.job is not None or was_moving:
            self._send(np.zeros(6))       # (disabled, it commands nothing: others may move)
        self.last_cmd = None
        self.trackers = [None] * len(self.trackers)
        self.tracked = [None] * len(self.tracked)
        self.reference = None
        if self.job is not None:
            self.job = None
            self.state = f'failed: calibration: object lost ({reason})'
        else:
            self.state = 'lost'
        self.detail['reason'] = reason
        self.get_logger().warning(f'object lost: {reason}; zero velocity sent'
                                  f'{" (was moving)" if was_moving else ""}; waiting for a new '
                                  'reference')

    def _fail(self, reason: str) -> None:
        self._send(np.zeros(6))
        self.last_cmd = None
        self.enabled = False
        self.state = f'failed: {reason}'
        self.get_logger().error(self.state)

    def _tick(self) -> None:
        if self.last_cmd is not None:
            qdot, t, cam = self.last_cmd
            limit = self.clocks[cam].max_age(self.params['stale_periods'])
            if limit is None or self.clocks[cam].age(t, self._now()) > limit:
                self._warn('stale_cmd', 'no fresh frame: zero velocity sent')
                self._send(np.zeros(6))
                self.last_cmd = None
            else:
                self._send_servo(qdot)               # keep the watchdog fed between frames
        if self.job is not None:
            silent = self._job_silence()
            if silent is not None:
                self.job = None
                self.fitting.drop()
                self._fail(f'calibration: no frame for {silent:.1f} s (the camera stopped?)')
            else:
                self._drive_job()
        done = self.fitting.poll()
        if done is not None:
            self._fit_done(*done)
        self._report()

    def _frame_ages(self):
        """(camera, age of its newest frame or None, its staleness limit or None) each."""
        now = self._now()
        for cam, clock in enumerate(self.clocks):
            yield cam, clock.silence(now), clock.max_age(self.params['stale_periods'])

    def _job_silence(self) -> float | None:
        """The age of the newest frame when a calibration job has gone without frames for
        JOB_FRAME_SILENCE s (or ten staleness limits, when longer): the job cannot end."""
        for _, age, limit in self._frame_ages():
            if age is not None and age > max(JOB_FRAME_SILENCE, 10 * (limit or 0.0)):
                return age
        return None

    def frame_input(self) -> str:
        """'ok', 'waiting' (no frames yet) or 'lost: …' when a camera's newest frame came
        longer ago than its staleness limit (a camera stopped or killed)."""
        for cam, age, limit in self._frame_ages():
            if age is None:
                return 'waiting'
            if limit is not None and age > limit:
                which = f'camera {cam + 1} ' if len(self.clocks) > 1 else ''
                return f'lost: {which}no frame for {age:.1f} s'
        return 'ok'

    def _report(self) -> None:
        d = self.detail
        depth_input = d.get('depth_input', 'off')
        frame_input = self.frame_input()
        level = 'warn' if (self.state == 'lost' or depth_input.startswith('lost')
                           or frame_input.startswith('lost')) else (
            'error' if self.state.startswith('failed') else 'ok')
        self.status.publish(self.state, level, mode=self.mode, enabled=self.enabled,
                            depth_input=depth_input, frame_input=frame_input,
                            inliers=d.get('inliers', 0), error_px=d.get('error_px', math.nan),
                            error_z=d.get('error_z', math.nan), frames=self.frames,
                            calibration=d.get('calibration', ''),
                            reference=self.reference is not None,
                            joints=bool(self.joint_buffer))


    def shutdown(self) -> None:
        """SIGINT/SIGTERM: zero velocity once when servoing or calibrating moved the robot
        (the driver's watchdog would stop it too, command_timeout later)."""
        if self.enabled or self.job is not None or self.last_cmd is not None:
            self._send(np.zeros(6))
            self.get_logger().info('stopping: zero velocity sent')


def main() -> int:
    return run_node(VisualServoNode)


if __name__ == '__main__':
    sys.exit(main())
