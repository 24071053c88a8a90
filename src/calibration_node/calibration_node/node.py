"""calibration_node: point-link calibration over ROS.

- ``/calibration/acquire`` runs the point-link acquisition of ``calibration_node.acquisition``
  on the live graph: autofocus tracking on (``/autofocus/track``), the visual servo's reference
  taken (``/visual_servo/set_reference``, the depth from ``/autofocus/depth``), then for each
  configuration legs of the revolute joints as timed trajectories
  (``/joint_trajectory_controller/joint_trajectory``, servo off) and re-centring by the servo
  (``/visual_servo/enable``); converged configurations are averaged and written to
  ``dataset_file`` (the CSV of INTERFACES.md) as they come, and the whole acquisition is
  recorded as a bag into ``bag_dir`` (``sem_ros.recorder``); each recorded configuration is
  also published on ``/calibration/configuration``. With ``acquire_from: topic`` the acquire
  collects those from others (a replayed acquisition) instead of driving the robot.
- ``/calibration/solve`` calibrates from ``dataset_file`` with ``calibration_node.point_link``
  in a worker thread, writes ``model_file`` and a report into ``report_dir``.
- ``/calibration/validate`` drives the open-loop sinusoidal rotation for the nominal and the
  calibrated model (servo and autofocus off, re-centred before each), measures the object's
  drift in the image (``/visual_servo/object``) and, in simulation, the true TCP's
  (``/sim/tcp_pose``), and writes the Fig. 6-style plot into ``report_dir``.
- ``/calibration/cancel`` stops the running job: the robot is halted and held, what was
  collected is kept.

Jobs are generators advanced by a wall-clock timer, so that services and topics keep being
served; progress on ``/calibration/status``.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState, Range
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from calibration_node.acquisition import (
    AcquisitionSettings,
    Convergence,
    PointLinkAcquisition,
    sinusoid_trajectory,
    take_up_play,
)
from calibration_node.point_link import (
    WEIGHTINGS,
    DatasetError,
    PointLinkSolver,
    calibrated_model,
    load_dataset,
    parse_known_length,
    save_dataset,
)
from calibration_node.procedure import ProcedureFailed, Step
from calibration_node.report import write_solve_report, write_validation
from calibration_node.state import CalibrationState
from calibration_node.validation import (
    ValidationRun,
    ValidationSettings,
    open_loop_validation,
)
from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import output_path, shipped
from sem_core.processes import ManagedProcess
from sem_core.transmission import follow_play
from sem_interfaces.action import OpenLoopValidation, PointLinkSolve
from sem_interfaces.action import PointLinkAcquisition as Acquisition
from sem_ros.actions import JobAction, Refused, serve_trigger
from sem_ros.background import Background
from sem_ros.conversions import JointStateError, joint_vectors, stamp_ns
from sem_ros.params import Parameters, numbers
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher
from visual_servo_node.loop import ServoState


def _close_recorder(rec: ManagedProcess, bag: Path) -> int:
    """SIGINT to the recorder once it takes signals, then its exit code (in a worker thread).

    A recorder still importing would die of the SIGINT and leave no bag: it takes signals from
    when its bag directory exists (a cancel right after acquire)."""
    t_end = time.monotonic() + 10.0
    while rec.running() and not bag.is_dir() and time.monotonic() < t_end:
        time.sleep(0.05)
    rec.signal(signal.SIGINT)
    code = rec.wait(10.0)
    if code != 0:
        rec.stop()
    return -1 if code is None else code


def _use_depth(on: bool) -> SetParameters.Request:
    """The request that sets the visual servo's use_depth parameter."""
    return SetParameters.Request(parameters=[Parameter('use_depth', value=on).to_parameter_msg()])


class JobFailed(Exception):
    """A job cannot go on; the message says why."""


# ROS seconds without a visual_servo/status in a job that drives the servo: it is gone
SERVO_SILENCE = 3.0


class CalibrationNode(Node):
    def __init__(self):
        super().__init__('calibration_node')
        self.params = p = Parameters(self)
        p.declare('n_configurations', 50, 'configurations to acquire', lo=1, hi=100000)
        p.declare('seed', 0, 'seed of the acquisition design', lo=0, hi=2 ** 31 - 1)
        p.declare('ranges', np.radians([6.0, 7.5, 75.0]).tolist(), 'peak-to-peak ranges of '
                  'j4, j5, j6 about the start, acquisition and validation [rad]',
                  validate=numbers(3, 'non-negative'))
        p.declare('max_leg', math.radians(0.5), 'largest revolute motion between two '
                  're-centrings [rad]', lo=1e-4, hi=1.0)
        p.declare('max_leg_refined', math.radians(3.0), 'the same once the legs\' model is '
                  'refined from the first configurations [rad]', lo=1e-4, hi=1.0)
        p.declare('refine_after', 3, 'configurations recorded before the legs\' model is '
                  'refined (0: never)', lo=0, hi=100000)
        p.declare('leg_speed', math.radians(1.0), 'revolute speed of a leg [rad/s]',
                  lo=1e-4, hi=0.5)
        p.declare('leg_speed_refined', math.radians(1.0), 'the largest revolute speed of a '
                  'leg once the legs\' model is refined [rad/s]', lo=1e-4, hi=0.5)
        p.declare('leg_drift', 2e-6, 'legs of a refined model run as fast as keeps the '
                  'object\'s drift in the image (measured per radian over the last legs) '
                  'within this, between leg_speed and leg_speed_refined [m/s] (0: leg_speed)',
                  lo=0.0, hi=1e-3)
        p.declare('recentre_px', 3.0, 'between legs: the servo re-centres within [px]',
                  lo=0.1, hi=100.0)
        p.declare('converge_px', 0.5, 'a configuration is converged within [px] …',
                  lo=0.01, hi=100.0)
        p.declare('depth_tolerance', 3e-6, '… and within this of the reference depth [m] …',
                  lo=1e-8, hi=1e-3)
        p.declare('converge_frames', 5, '… on this many consecutive servo frames', lo=1,
                  hi=1000)
        p.declare('average_frames', 10, 'joints averaged over this many frames', lo=1,
                  hi=10000)
        p.declare('configuration_timeout', 60.0, 'a configuration not converged within '
                  'this is skipped [s]', lo=1.0, hi=3600.0)
        p.declare('hold_depth', False, 'acquisition: hold the servo\'s depth axis '
                  '(visual_servo use_depth false) while the joints are averaged, so that '
                  'autofocus/depth_fit measures a still object (needs depth_fit, and the '
                  'servo\'s use_depth true)')
        p.declare('servo_node', 'visual_servo_node', 'the visual servo\'s node name (in this '
                  'namespace): hold_depth sets its parameter through its set_parameters',
                  read_only=True)
        p.declare('depth_age', 3.0, 'a servo frame\'s depth error counts only when an '
                  'autofocus/depth this recent exists [s]', lo=0.01, hi=60.0)
        p.declare('use_autofocus', True, 'acquisition: autofocus tracking holds the depth')
        p.declare('settle_depths', 20, 'autofocus depths to wait for after tracking starts, '
                  'before the reference depth is taken', lo=1, hi=10000)
        p.declare('acquire_from', 'robot', 'acquire: drive the robot (robot), or collect the '
                  'configurations others publish on calibration/configuration, e.g. a '
                  'replayed acquisition (topic)', choices=['robot', 'topic'])
        p.declare('set_reference', True, 'acquisition: take the servo reference at the start')
        p.declare('bag_dir', '', 'acquisition: record the graph into this bag directory '
                  '(empty: no bag)')
        p.declare('validate_nominal', True, 'validation: also run the nominal model (after '
                  'the calibrated one)')
        p.declare('validate_period', 60.0, 'validation: period of the sinusoids [s]',
                  lo=1.0, hi=3600.0)
        p.declare('step_timeout', 60.0, 'a step of a job (service answer, re-centring, '
                  'first depth) that takes longer fails the job [s]', lo=1.0, hi=3600.0)
        p.declare('nominal_model', 'config/robot_nominal.yaml', 'the nominal robot model: its '
                  'chain and joint names, its drives\' play (backlash: the axes\' true '
                  'positions are estimated from joint_states by this dead band for the records, '
                  'and the open-loop runs lead by half of it) and base_camera_rpy (the camera '
                  'in the robot base: the residual centring error is removed from the recorded '
                  'joints through it)', read_only=True)
        p.declare('dataset_file', 'runs/point_link.csv', 'point-link data set (CSV j1..j6): '
                  'written by acquire, read by solve')
        p.declare('model_file', 'runs/robot_calibrated.yaml', 'calibrated model written by '
                  'solve, validated by validate')
        p.declare('report_dir', 'runs/calibration_report', 'report of solve and validate '
                  '(Markdown, PNG); empty: none')
        p.declare('folds', 5, 'k-fold validation of solve (0: none)', lo=0, hi=50)
        p.declare('weighting', 'estimated', 'solve: residual weighting (estimated: by the '
                  'residuals\' own 3 × 3 covariance, depth from focus being the noisiest; '
                  'none: plain least squares)', choices=WEIGHTINGS)
        p.declare('free_gains', False, 'solve: calibrate the stage gains too (needs '
                  'known_length)')
        p.declare('known_length', '', 'solve: NAME=VALUE, a length parameter of the model '
                  'known from elsewhere [m] (e.g. tool.y=-6.3e-3), kept at that value; it '
                  'fixes the scale when the gains are free (empty: none)')
        try:
            self.nominal = KinematicModel.load(shipped(p['nominal_model'], 'sem_core'))
            self.R_base_cam = self.nominal.R_base_cam()
        except ModelError as exc:
            raise StartupError(f'nominal_model {p["nominal_model"]}: {exc}') from None
        self.joint_names = self.nominal.names
        self.status = StatusPublisher(self, 'calibration/status')
        self.create_service(Trigger, 'calibration/solve', self._on_solve)
        self.create_service(Trigger, 'calibration/acquire', self._on_acquire)
        self.create_service(Trigger, 'calibration/validate', self._on_validate)
        self.create_service(Trigger, 'calibration/cancel', self._on_cancel)
        # the same jobs as actions (goal, feedback with each status, result, cancel)
        self.solve_started = time.monotonic()
        self.actions = [
            JobAction(self, Acquisition, 'calibration/acquire', self.status,
                      start=lambda goal: self._start_acquire(), cancel=self._cancel_job,
                      running=('acquiring',), succeeded=('acquired',)),
            JobAction(self, PointLinkSolve, 'calibration/solve', self.status,
                      start=lambda goal: self._start_solve(), cancel=self._cancel_job,
                      running=('solving',), succeeded=('solved',),
                      feedback=lambda v: PointLinkSolve.Feedback(
                          elapsed=time.monotonic() - self.solve_started),
                      result_renames={'configurations_used': 'configurations_done'}),
            JobAction(self, OpenLoopValidation, 'calibration/validate', self.status,
                      start=lambda goal: self._start_validate(), cancel=self._cancel_job,
                      running=('validating',), succeeded=('validated',)),
        ]
        self.create_subscription(JointState, 'joint_states', self._joints, 50)
        self.create_subscription(JointState, 'sem/state', self._sem_state, 10)
        self.create_subscription(Vector3Stamped, 'visual_servo/error', self._servo_error, 50)
        self.create_subscription(PointStamped, 'visual_servo/object', self._object, 50)
        latched = QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(DiagnosticStatus, 'visual_servo/status', self._servo_status,
                                 latched)
        self.create_subscription(DiagnosticStatus, 'robot/status', self._robot_status, latched)
        self.create_subscription(Range, 'autofocus/depth', self._depth, 10)
        self.create_subscription(Range, 'autofocus/depth_fit', self._depth_fit, 10)
        self.create_subscription(JointState, 'calibration/configuration', self._configuration,
                                 50)
        self.pub_config = self.create_publisher(JointState, 'calibration/configuration', 10)
        self.sub_truth = None                  # sim/tcp_pose, while validating only
        self.pub_traj = self.create_publisher(
            JointTrajectory, 'joint_trajectory_controller/joint_trajectory', 10)
        self.cli_enable = self.create_client(SetBool, 'visual_servo/enable')
        self.cli_reference = self.create_client(Trigger, 'visual_servo/set_reference')
        self.cli_track = self.create_client(SetBool, 'autofocus/track')
        self.cli_stop = self.create_client(Trigger, 'robot/stop')
        self.cli_servo_params = self.create_client(
            SetParameters, f'{self.params["servo_node"]}/set_parameters')
        self.cli_servo_get = self.create_client(
            GetParameters, f'{self.params["servo_node"]}/get_parameters')
        self.solving = Background('solve')
        self.closing = Background('recorder')  # a recorder closing its bag (never in a callback)
        self.state, self.state_detail = CalibrationState.IDLE, ''
        self.q: np.ndarray | None = None          # joint_states (the drives' encoders)
        self.stage: np.ndarray | None = None      # the axes behind their play (estimated)
        self.pixel_size = math.nan
        self.servo_said = 'nothing yet'               # its last status, for the logs
        self.servo_state: ServoState | None = None     # the servo's last status word …
        self.servo_detail = ''                            # … and what it said after it
        self.servo_status_t: float | None = None     # ROS time of its last status
        self.servo_reference = False
        self.robot_refused = 0                 # the robot's count of refused commands …
        self.refused_before: int | None = None  # … when our last trajectory was sent
        self.depths = 0
        self.depth_t = -math.inf
        self.fit: tuple[float, float] | None = None       # autofocus/depth_fit (m, stamp s)
        self.fit_ref: float | None = None                  # … at the servo reference
        self.collected: list[np.ndarray] | None = None     # acquire_from topic: received
        self.job: Iterator | None = None
        self.job_state = self.job_done = CalibrationState.IDLE
        self.acq: PointLinkAcquisition | None = None
        self.dataset_out: Path | None = None        # the acquisition's data set
        self.acquisition_start: np.ndarray | None = None
        self.convergence: Convergence | None = None
        self.run: ValidationRun | None = None
        self.recorder: ManagedProcess | None = None
        self.recorder_bag: Path | None = None
        self.values = dict(configurations_done=0, configurations_total=p['n_configurations'],
                           skipped=0, residual_px=math.nan, depth_error=math.nan,
                           rms_residual=math.nan, max_open_loop_error=math.nan,
                           model_file='', bag='')
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.05, self._tick, clock=wall)
        self.create_timer(0.5, self._report, clock=wall)
        self._report()

    # -- inputs ----------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _joints(self, msg: JointState) -> None:
        try:
            q, _ = joint_vectors(msg, self.joint_names)
        except JointStateError as exc:
            self.get_logger().error(f'ignoring {exc}', throttle_duration_sec=5.0)
            return
        self.q = q
        self.stage = q.copy() if self.stage is None else \
            follow_play(self.stage, q, self.nominal.play)
        if self.run is not None:
            self.run.joints(q)

    def _sem_state(self, msg: JointState) -> None:
        s = dict(zip(msg.name, msg.position, strict=False))
        px = s.get('pixel_size', math.nan)
        if math.isfinite(px) and px > 0:
            self.pixel_size = px

    def _robot_status(self, msg: DiagnosticStatus) -> None:
        for kv in msg.values:
            if kv.key == 'refused':
                try:
                    count = float(kv.value)
                except ValueError:
                    count = math.nan
                if math.isfinite(count) and count >= 0:
                    self.robot_refused = int(count)
                else:
                    self.get_logger().warning(
                        f'ignoring a /robot/status whose refused count is {kv.value!r}',
                        throttle_duration_sec=5.0)

    def _servo_status(self, msg: DiagnosticStatus) -> None:
        self.servo_status_t = self._now()
        self.servo_said = msg.message + ''.join(
            f', {kv.key} {kv.value}' for kv in msg.values
            if kv.key in ('frames', 'error_px', 'inliers', 'keyframes', 'depth_input'))
        self.servo_state, self.servo_detail = ServoState.parse(msg.message)
        self.servo_reference = any(kv.key == 'reference' and kv.value == 'True'
                                   for kv in msg.values)

    def _depth(self, msg: Range) -> None:
        self.depths += 1
        self.depth_t = max(self.depth_t, stamp_ns(msg.header.stamp) * 1e-9)

    def _configuration(self, msg: JointState) -> None:
        if self.collected is None:               # not collecting (or our own, from robot)
            return
        try:
            q, _ = joint_vectors(msg, self.joint_names)
        except JointStateError as exc:
            self.get_logger().error(f'calibration/configuration ignored: {exc}')
            return
        self.collected.append(q)

    def _depth_fit(self, msg: Range) -> None:
        if math.isfinite(msg.range):
            self.fit = (float(msg.range), stamp_ns(msg.header.stamp) * 1e-9)

    def _measured_depth(self, t: float) -> float | None:
        """The depth error to record: autofocus/depth_fit against its value at the
        reference (the servo's own error, from the noisier tracking estimate, decides when a
        configuration has converged); None when the graph publishes no fit (then z is
        recorded), NaN when the last one is too old (that frame's depth is not averaged)."""
        if self.fit_ref is None:
            return None
        if self.fit is None or t - self.fit[1] > self.params['depth_age']:
            return math.nan
        return self.fit[0] - self.fit_ref

    def _servo_error(self, msg: Vector3Stamped) -> None:
        e = msg.vector
        if self.q is None or not math.isfinite(self.pixel_size):
            return
        err_px = math.hypot(e.x, e.y) / self.pixel_size
        t = stamp_ns(msg.header.stamp) * 1e-9
        fresh = self.params['use_autofocus'] and t - self.depth_t <= self.params['depth_age']
        err = np.array([e.x, e.y, e.z if fresh else math.nan])
        depth = self._measured_depth(t) if fresh else None
        if self.acq is not None:
            self.acq.servo_frame(err_px, err, self.stage, depth)
        if self.convergence is not None:
            self.convergence.frame(err_px, err, self.stage, depth)
        shown = float(err[2])
        if self.acq is not None and not self.acq.depth_axis:
            # the servo's depth axis is held (its error then reads 0): show the depth measured
            # for the record instead, NaN when there is none
            shown = math.nan if depth is None else float(depth)
        self.values.update(residual_px=err_px, depth_error=shown)

    def _object(self, msg: PointStamped) -> None:
        if self.run is not None and math.isfinite(self.pixel_size):
            self.run.image(stamp_ns(msg.header.stamp) * 1e-9,
                           np.array([msg.point.x, msg.point.y]) * self.pixel_size)

    def _truth(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        if self.run is not None:
            self.run.truth(stamp_ns(msg.header.stamp) * 1e-9, np.array([p.x, p.y, p.z]))

    # -- services --------------------------------------------------------------------------

    def _refuse_busy(self) -> None:
        if self.job is not None or self.solving.busy:
            what = self.job_state.value if self.job is not None else 'solving'
            raise Refused(f'busy ({what}); cancel first')

    def _launch(self, working: CalibrationState, done: CalibrationState, job: Iterator,
                message: str, need_joints: bool = True) -> str:
        if need_joints and self.q is None:
            job.close()
            raise Refused('no joint_states yet')
        self._start_job(working, done, job)
        self.get_logger().info(message)
        return message

    def _start_acquire(self) -> str:
        self._refuse_busy()
        if self.closing.busy:
            raise Refused('the last acquisition\'s bag is still closing')
        n = self.params['n_configurations']
        if self.params['acquire_from'] == 'topic' or self.q is not None:
            # the status counts this acquisition from its start, not the last job's figures
            self.values.update(configurations_total=n, configurations_done=0, skipped=0,
                               phase='prepare', bag='',
                               dataset_file=str(output_path(self.params['dataset_file'])))
        if self.params['acquire_from'] == 'topic':
            self.collected = []         # from now on: the job's first tick is 50 ms away
            return self._launch(CalibrationState.ACQUIRING, CalibrationState.ACQUIRED,
                                self._collect_job(), f'collecting {n} configurations from '
                                'calibration/configuration', need_joints=False)
        message = self._launch(CalibrationState.ACQUIRING, CalibrationState.ACQUIRED,
                               self._acquire_job(), f'acquiring {n} configurations')
        # started here, not in the job's first tick: a cancel before that tick (within 50 ms
        # of the acquire) still has a bag to close (and a new acquire waits for it)
        try:
            self._start_recorder()
        except OSError as exc:
            self._end_job(CalibrationState.FAILED, f'the recorder did not start: {exc}')
            raise Refused(f'the recorder did not start: {exc}') from None
        return message

    def _start_validate(self) -> str:
        self._refuse_busy()
        try:
            # the calibrated model first: the nominal one loses the object in open loop
            # no calibrated model, no validation: the nominal model alone would swing the
            # object a millimetre off in open loop (0.83 mm in 20 s) for nothing to compare
            path = output_path(self.params['model_file'])
            if not path.exists():
                raise Refused(f'no calibrated model {path}: run /calibration/solve first (or '
                              'set model_file)')
            models = [('calibrated', KinematicModel.load(path))]
            if self.params['validate_nominal']:
                models.append(('nominal', self.nominal))
        except ModelError as exc:
            raise Refused(str(exc)) from None
        for key in ('open_loop_error_calibrated', 'open_loop_error_nominal',
                    'max_open_loop_error'):
            self.values[key] = math.nan
        return self._launch(CalibrationState.VALIDATING, CalibrationState.VALIDATED,
                            self._validate_job(models),
                            'validating ' + ' and '.join(n for n, _ in models))

    def _start_solve(self) -> str:
        self._refuse_busy()
        p = self.params
        try:
            q = load_dataset(output_path(p['dataset_file']), self.joint_names)
            solver = PointLinkSolver(self.nominal, weighting=p['weighting'],
                                     free_gains=p['free_gains'],
                                     known_length=parse_known_length(p['known_length']))
        except (DatasetError, ModelError, ValueError, OSError) as exc:
            raise Refused(str(exc)) from None
        self.values['configurations_total'] = len(q)
        self.solve_started = time.monotonic()
        self._set_state(CalibrationState.SOLVING)
        self.solving.start(solver.solve, q, p['folds'])
        self._report()
        message = f'solving {len(q)} configurations from {p["dataset_file"]}'
        self.get_logger().info(message)
        return message

    def _cancel_job(self) -> str:
        what = self.job_state.value if self.job is not None else ('solve' if self.solving.busy
                                                                else '')
        if self.job is not None:
            self._end_job(CalibrationState.CANCELLED)
        self.solving.drop()                    # a running solve finishes unused
        if what == 'solve':
            self._set_state(CalibrationState.CANCELLED)
            self._report()
        message = f'{what} cancelled' if what else 'nothing to cancel'
        self.get_logger().info(message)
        return message

    def _on_acquire(self, request, response):
        return serve_trigger(self._start_acquire, response, self, 'calibration/acquire')

    def _on_validate(self, request, response):
        return serve_trigger(self._start_validate, response, self, 'calibration/validate')

    def _on_solve(self, request, response):
        return serve_trigger(self._start_solve, response, self, 'calibration/solve')

    def _on_cancel(self, request, response):
        response.success, response.message = True, self._cancel_job()
        return response

    # -- jobs ------------------------------------------------------------------------------

    def _set_state(self, state: CalibrationState, detail: str = '') -> None:
        self.state, self.state_detail = state, detail

    def _start_job(self, working: CalibrationState, done: CalibrationState,
                   job: Iterator) -> None:
        """``job`` runs in ``working``; it returns the detail of ``done`` (the outcome)."""
        self.job, self.job_state, self.job_done = job, working, done
        self._set_state(working)
        self._report()

    def _tick(self) -> None:
        done = self.solving.poll()
        if done is not None:
            self._solved(*done[1:])
        closed = self.closing.poll()
        if closed is not None:
            self._bag_closed(*closed[1:])
        if self.job is None:
            return
        try:
            next(self.job)
        except StopIteration as stop:
            self._end_job(self.job_done, stop.value or '')
        except JobFailed as exc:
            self._end_job(CalibrationState.FAILED, str(exc))

    def _end_job(self, state: CalibrationState, detail: str = '') -> None:
        job, self.job = self.job, None
        if job is not None:
            job.close()                        # its finally: robot held, files closed
        self._stop_recorder()                  # the acquisition's, started with its call
        self.collected = None                  # (also when the job never ran its first tick)
        self._set_state(state, detail)
        line = f'{self.job_state.value}: {state.message(detail)}'
        if state is CalibrationState.FAILED:    # (rclpy: one severity per call site)
            self.get_logger().error(line)
        else:
            self.get_logger().info(line)
        self._report()

    def _call(self, client, request, what: str,
              verdict: Callable[[object], tuple[bool, str]] | None = None) -> Iterator:
        """Call a service and yield until it answers; JobFailed unless it succeeds (by
        ``verdict`` of the response: (accepted, reason), else its success and message)."""
        t_end = time.monotonic() + 10.0
        while not client.service_is_ready():
            if time.monotonic() > t_end:
                raise JobFailed(f'{what}: service {client.srv_name} is not available')
            yield
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > t_end + self.params['step_timeout']:
                raise JobFailed(f'{what}: no answer from {client.srv_name}')
            yield
        res = future.result()
        ok, why = ((False, 'no response') if res is None else verdict(res) if verdict
                   else (res.success, res.message))
        if not ok:
            raise JobFailed(f'{what}: {client.srv_name} refused: {why}')
        return res

    def _servo(self, on: bool) -> Iterator:
        yield from self._call(self.cli_enable, SetBool.Request(data=on),
                              'servo on' if on else 'servo off')

    def _servo_depth(self, on: bool) -> Iterator:
        """The servo's depth axis driven (on) or held (its use_depth parameter)."""
        yield from self._call(self.cli_servo_params, _use_depth(on),
                              'servo depth axis ' + ('on' if on else 'held'),
                              lambda r: (bool(r.results) and r.results[0].successful,
                                         r.results[0].reason if r.results else 'no result'))

    def _servo_drives_depth(self) -> Iterator:
        """Whether the servo drives its depth axis (its use_depth parameter): hold_depth
        holds and restores it only then, never turning on an axis its user turned off."""
        res = yield from self._call(self.cli_servo_get, GetParameters.Request(names=['use_depth']),
                                    'servo use_depth', lambda r: (len(r.values) == 1,
                                                                  'no use_depth'))
        on = bool(res.values[0].bool_value)
        if not on:
            self.get_logger().info('the servo does not drive its depth axis (use_depth false): '
                                   'hold_depth has nothing to hold')
        return on

    def _wait(self, condition: Callable[[], bool], what: str, servo: bool = True) -> Iterator:
        t_end = self._now() + self.params['step_timeout']
        while not condition():
            if servo:
                self._check_servo()
            if self._now() > t_end:
                raise JobFailed(f'{what} within {self.params["step_timeout"]:.0f} s')
            yield

    def _check_servo(self) -> None:
        if self.servo_state in (ServoState.LOST, ServoState.FAILED):
            raise JobFailed(f'visual servo: {self.servo_state.message(self.servo_detail)}')
        # it reports at its `rate` (ROS time, held with the clock): silence is a servo gone
        silent = self._now() - self.servo_status_t if self.servo_status_t is not None else 0.0
        if silent > SERVO_SILENCE:
            raise JobFailed(f'visual servo: no status for {silent:.1f} s (the node stopped?)')
        self._check_robot()

    def _check_robot(self) -> None:
        if self.refused_before is not None and self.robot_refused > self.refused_before:
            self.refused_before = None
            raise JobFailed('the robot refused our trajectory (beyond a stroke or a limit? '
                            'the robot log names the point and joint)')

    def _send_trajectory(self, points) -> None:
        """The timed joints as a trajectory that starts when the robot receives it (stamp
        zero): stamped now, one that arrived 0.5 simulated s late (real-time factor 4, a loaded
        machine) was squeezed into its first segment, the stages fell behind the revolute
        joints at their velocity limit and the TCP left its point by 26 µm."""
        msg = JointTrajectory(joint_names=self.joint_names)
        for t, q in points:
            pt = JointTrajectoryPoint(positions=[float(v) for v in q])
            pt.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))
            msg.points.append(pt)
        self.refused_before = self.robot_refused
        self.pub_traj.publish(msg)

    def _hold(self) -> None:
        """Robot halted and held, servo off (fire and forget: the node may be stopping)."""
        if self.cli_enable.service_is_ready():
            self.cli_enable.call_async(SetBool.Request(data=False))
        if self.cli_stop.service_is_ready():
            self.cli_stop.call_async(Trigger.Request())

    def _recentre(self, what: str) -> Iterator:
        """Servo on until the image error is within converge_px (and the depth within
        tolerance) on converge_frames frames."""
        conv = Convergence(self._settings())
        self.convergence = conv
        try:
            yield from self._servo(True)
            yield from self._wait(lambda: conv.converged, what)
        finally:
            self.convergence = None

    def _settings(self) -> AcquisitionSettings:
        p = self.params
        return AcquisitionSettings(
            n_configurations=p['n_configurations'], ranges=tuple(p['ranges']), seed=p['seed'],
            max_leg=p['max_leg'], speed=p['leg_speed'], max_leg_refined=p['max_leg_refined'],
            speed_refined=p['leg_speed_refined'], leg_drift=p['leg_drift'],
            refine_after=p['refine_after'] or 10 ** 9, recentre_px=p['recentre_px'],
            converge_px=p['converge_px'], depth_tolerance=p['depth_tolerance'],
            converge_frames=p['converge_frames'], average_frames=p['average_frames'],
            timeout=p['configuration_timeout'])

    def _start_recorder(self) -> None:
        bag = self.params['bag_dir']
        if not bag:
            return
        bag = output_path(bag)
        argv = [sys.executable, '-m', 'sem_ros.recorder', str(bag)]
        if self.get_parameter('use_sim_time').value:        # stamps in ROS time: replayable
            argv += ['--ros-args', '-p', 'use_sim_time:=true']
        self.recorder = ManagedProcess('recorder', argv,
                                       bag.parent / f'{bag.name}.log').start()
        self.recorder_bag = bag
        self.values['bag'] = 'recording'
        self.get_logger().info(f'recording the acquisition into {bag}')

    def _stop_recorder(self) -> None:
        """The recorder closes its bag in a worker thread (up to 20 s: it may still be
        starting); ``bag`` in the status says ``closing``, then ``closed`` or ``failed: …``."""
        rec, self.recorder = self.recorder, None
        if rec is None:
            return
        self.values['bag'] = 'closing'
        self._report()
        self.closing.start(_close_recorder, rec, self.recorder_bag)

    def _bag_closed(self, code, error: BaseException | None) -> None:
        bag = self.recorder_bag
        if error is not None or code != 0:
            why = f'{error}' if error is not None else f'the recorder exited with {code}'
            self.values['bag'] = f'failed: {why}'
            self.get_logger().error(f'{why}; see {bag}.log')
        else:
            self.values['bag'] = 'closed'
            self.get_logger().info(f'bag closed: {bag}')
        self._report()

    def _reference(self, attempts: int = 5) -> Iterator:
        """The servo's reference on the current frame; retried on later frames (a frame
        with a feature or two too few is refused)."""
        for k in range(attempts):
            try:
                yield from self._call(self.cli_reference, Trigger.Request(), 'servo reference')
                break
            except JobFailed:
                if k == attempts - 1:
                    raise
                t_next = self._now() + 1.0
                while self._now() < t_next:
                    yield
        self.servo_state, self.servo_reference = ServoState.IDLE, True   # ahead of its status
        self.fit_ref = self.fit[0] if self.fit is not None else None

    def _prepare(self, reference: bool) -> Iterator:
        """Autofocus tracking on (and settle_depths depths seen: it starts from the global
        focus, which may be a fraction of a DOF off the ROI's), the servo's reference taken when
        asked (or when it has none, or has lost the object: a job cancelled in the middle of a
        leg), the object re-centred."""
        if self.params['use_autofocus']:
            yield from self._call(self.cli_track, SetBool.Request(data=True),
                                  'autofocus tracking')
            n0, n = self.depths, self.params['settle_depths']
            yield from self._wait(lambda: self.depths >= n0 + n, f'{n} autofocus depths')
        if reference or not self.servo_reference or self.servo_state is ServoState.LOST:
            if self.servo_state is ServoState.LOST and not reference:
                self.get_logger().info('the servo had lost the object; new reference')
            yield from self._reference()
        yield from self._recentre('the servo to converge on the reference')

    def _move_to(self, theta, model: KinematicModel, what: str, leg: float,
                 speed: float) -> Iterator:
        """The revolute joints to ``theta`` by legs of at most ``leg`` at ``speed`` and
        re-centring (the acquisition's moves with ``model``, no refinement), the object held."""
        s = self._settings()
        s.refine_after, s.max_leg_refined, s.speed, s.speed_refined = 10 ** 9, leg, speed, speed
        move = PointLinkAcquisition(model, s, self.q, self.R_base_cam, design=np.array([theta]))
        move.nominal, move.refined = model, 'given'       # long legs: the model is good
        self.acq = move
        try:
            yield from self._carry_out(move.procedure(what, moves_only=True))
        finally:
            self.acq = None

    def _collect_job(self) -> Iterator:
        """acquire_from topic: the data set from calibration/configuration, written as it
        comes; done at n_configurations, or when none came for configuration_timeout wall
        seconds (a replay that ended: ROS time stops with it)."""
        p = self.params
        out = output_path(p['dataset_file'])
        out.parent.mkdir(parents=True, exist_ok=True)
        n, timeout = p['n_configurations'], p['configuration_timeout']
        if self.collected is None:
            self.collected = []
        seen, t_last = 0, time.monotonic()
        try:
            while len(self.collected) < n:
                if len(self.collected) > seen:
                    seen, t_last = len(self.collected), time.monotonic()
                    save_dataset(out, np.array(self.collected), self.joint_names)
                    self.values['configurations_done'] = seen
                    self.get_logger().info(f'configuration {seen} of {n} received')
                elif time.monotonic() - t_last > timeout:
                    if not self.collected:
                        raise JobFailed(f'no configuration on calibration/configuration '
                                        f'within {timeout:.0f} s')
                    return (f'{seen} of {n} configurations from calibration/configuration '
                            f'(none for {timeout:.0f} s)')
                yield
            return f'{n} of {n} configurations from calibration/configuration'
        finally:
            if self.collected:
                save_dataset(out, np.array(self.collected[:n]), self.joint_names)
                self.values['configurations_done'] = min(len(self.collected), n)
            self.collected = None

    def _acquire_job(self) -> Iterator:
        p = self.params
        out = output_path(p['dataset_file'])
        out.parent.mkdir(parents=True, exist_ok=True)
        log = self.get_logger()
        acq = None
        try:
            if self.recorder is not None:
                t_rec = time.monotonic() + 2.0          # the recorder discovers the topics
                while time.monotonic() < t_rec:
                    yield
            yield from self._prepare(p['set_reference'])
            s = self._settings()
            if p['hold_depth'] and self.fit_ref is not None:
                s.hold_depth = yield from self._servo_drives_depth()
            acq = PointLinkAcquisition(self.nominal, s, self.q, self.R_base_cam)
            self.acq = acq
            self.acquisition_start = self.q.copy()
            self.values.update(configurations_total=acq.total, configurations_done=0,
                               skipped=0)
            log.info(f'point-link acquisition: {acq.total} configurations over ranges '
                     f'{np.degrees(p["ranges"]).round(2).tolist()} deg -> {out}')

            self.dataset_out = out
            yield from self._carry_out(acq.procedure())
            if not acq.depth_axis:                  # held over the last configuration
                yield from self._servo_depth(True)
                acq.depth_axis = True
            return acq.reason
        finally:
            self.acq = self.dataset_out = None
            self.values.pop('depth_axis', None)
            if acq is not None and not acq.depth_axis and \
                    self.cli_servo_params.service_is_ready():     # fire and forget
                self.cli_servo_params.call_async(_use_depth(True))
            if acq is not None and acq.recorded:
                save_dataset(out, np.array(acq.recorded), self.joint_names)
                self.values.update(configurations_done=len(acq.recorded),
                                   skipped=len(acq.skipped))
            self._hold()                       # (_end_job then stops the recorder)

    def _validate_job(self, models) -> Iterator:
        p = self.params
        self.sub_truth = self.create_subscription(PoseStamped, 'sim/tcp_pose', self._truth, 50)
        centre = (self.acquisition_start if self.acquisition_start is not None
                  else np.zeros(6))[3:]
        settings = ValidationSettings(np.asarray(p['ranges'], dtype=float),
                                      p['validate_period'], self.nominal.play, p['max_leg'],
                                      p['leg_speed'], p['leg_speed_refined'],
                                      p['use_autofocus'])
        try:
            runs = yield from self._carry_out(open_loop_validation(models, self.q, centre,
                                                                   settings))
            self.values['max_open_loop_error'] = runs[0].max_error()
            if p['report_dir']:
                write_validation(runs, output_path(p['report_dir']))
            return '; '.join(f'{r.name} {r.max_error() * 1e6:.2f} µm' for r in runs)
        finally:
            self.run = None
            self.destroy_subscription(self.sub_truth)
            self.sub_truth = None
            self._hold()

    def _carry_out(self, procedure) -> Iterator:
        """The one dispatcher of a procedure's ``Step``s (``calibration_node.procedure``):
        each carried out by the node over ticks, never blocking, its result sent back;
        returns the procedure's value, or fails the job with the procedure's reason."""
        result = None
        while True:
            try:
                step = procedure.send(result)
            except StopIteration as stop:
                return stop.value
            except ProcedureFailed as exc:
                self.get_logger().error(f'{exc} (the servo last said: {self.servo_said})')
                raise JobFailed(str(exc)) from None
            result = yield from self._step(step)

    def _step(self, step: Step) -> Iterator:
        log = self.get_logger()
        kind, value = step.kind, step.value
        acquiring = self.acq is not None and self.dataset_out is not None
        if acquiring:           # the acquisition's state as its last ``step`` left it
            axis = 'driven' if self.acq.depth_axis else 'held'
            if self.values.get('depth_axis') != axis:
                # the depth error shown was the other state's (held, the servo's reads 0):
                # nothing of this one until the next servo frame
                self.values['depth_error'] = math.nan
            self.values.update(phase=self.acq.phase, depth_axis=axis)
        if kind == 'poll':
            yield
            self._check_servo()
            return self._now(), self.q
        if kind == 'trajectory':
            self._send_trajectory(value)
            if acquiring:
                self.values['leg_speed'] = self.acq.leg_speed()
        elif kind == 'depth_axis':
            yield from self._servo_depth(value)
        elif kind in ('recorded', 'skipped'):
            if kind == 'recorded':
                self._recorded(value)
            else:
                log.warning(f'{value} (the servo last said: {self.servo_said})')
            self.values.update(configurations_done=len(self.acq.recorded),
                               skipped=len(self.acq.skipped))
        elif kind == 'prepare':
            yield from self._prepare(value)
        elif kind == 'move_to':
            theta, model, leg, speed = value
            log.info(f'back to the centre of the ranges, θ = '
                     f'{np.degrees(theta).round(3).tolist()} deg')
            yield from self._move_to(theta, model, step.what, leg, speed)
        elif kind == 'ensure_reference':
            if self.servo_state is ServoState.LOST or not self.servo_reference:
                log.info('the object was lost during the last run; new reference')
                yield from self._reference()
        elif kind == 'recentre':
            yield from self._recentre(step.what)
        elif kind == 'servo':
            yield from self._servo(value)
        elif kind == 'track':
            yield from self._call(self.cli_track, SetBool.Request(data=value), step.what)
        elif kind == 'wait_depths':
            n0 = self.depths
            yield from self._wait(lambda: self.depths >= n0 + value, 'autofocus depths',
                                  servo=False)
        elif kind == 'take_up_play':
            return (yield from self._take_up_play(value))
        elif kind == 'run':
            return (yield from self._open_loop_run(*value))
        else:
            raise JobFailed(f'a procedure asked for an unknown step {kind!r}')
        return None

    def _recorded(self, q) -> None:
        """A configuration of the acquisition: the data set written, the joints published."""
        acq, log = self.acq, self.get_logger()
        save_dataset(self.dataset_out, np.array(acq.recorded), self.joint_names)
        msg = JointState(name=self.joint_names, position=[float(v) for v in q])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_config.publish(msg)
        e = acq.convergence_residual * 1e6
        log.info(f'configuration {acq.index} of {acq.total} recorded '
                 f'(θ = {np.degrees(q[3:]).round(3).tolist()} deg, '
                 f'residual {e[0]:+.3f}, {e[1]:+.3f} µm, depth {e[2]:+.2f} µm); '
                 f'{len(acq.recorded)} recorded, {len(acq.skipped)} skipped'
                 + (f'; legs now by the {acq.refined} at '
                    f'{math.degrees(acq.leg_speed()):.2f} deg/s' if acq.refined else ''))

    def _open_loop_run(self, name: str, trajectory) -> Iterator:
        """One open-loop run: the trajectory sent, measured until it ended (losing the object
        is measured here too); returns its ``ValidationRun``."""
        p = self.params
        run = ValidationRun(name, self._now())
        self.run = run
        self._send_trajectory(trajectory)
        self.get_logger().info(f'open-loop rotation with the {name} model: '
                               f'{p["validate_period"]:.0f} s of sinusoids over '
                               f'{np.degrees(p["ranges"]).round(2).tolist()} deg')
        t_end = self._now() + trajectory[-1][0] + 1.0
        try:
            while self._now() < t_end:
                self._check_robot()
                self.values[f'open_loop_error_{name}'] = run.max_error()
                yield
        finally:
            self.run = None
        self.values[f'open_loop_error_{name}'] = run.max_error()
        self.get_logger().info(f'{name} model: {run.summary()}')
        return run

    def _take_up_play(self, model: KinematicModel) -> Iterator:
        """Before an open-loop run: each stage pushed along the run's first motion by its drive
        moving a full play that way in 1 s (``take_up_play``), so that the run starts from
        where the stages really are, not from the dead-band estimate (``self.stage``), which
        is off when joint_states missed the drives' last reversals; returns that start."""
        p = self.params
        if not np.any(self.nominal.play > 0):
            return self.stage.copy()
        plan = sinusoid_trajectory(model, self.stage.copy(), p['ranges'], p['validate_period'])
        take, q0 = take_up_play(self.q, plan, self.nominal.play)
        self._send_trajectory([(1.0, take)])
        yield from self._wait(lambda: np.max(np.abs(self.q - take)[:3]) < 20e-9,
                              'the stages\' play taken up before the open-loop run',
                              servo=False)
        return q0

    # -- solve -----------------------------------------------------------------------------

    def _report(self) -> None:
        self.status.publish(self.state.message(self.state_detail),
                            'error' if self.state is CalibrationState.FAILED else 'ok',
                            **self.values)

    def _solved(self, res, error: BaseException | None) -> None:
        p = self.params
        if error is not None:
            self._set_state(CalibrationState.FAILED, str(error))
            self.get_logger().error(f'solve: {self.state.message(self.state_detail)}')
            return
        out = output_path(p['model_file'])
        out.parent.mkdir(parents=True, exist_ok=True)
        calibrated_model(res).save(out, f'Calibrated by point-link from {p["dataset_file"]}')
        if p['report_dir']:
            write_solve_report(res, output_path(p['report_dir']), p['dataset_file'])
        rms = float(math.sqrt((res.residuals[res.used] ** 2).mean()))
        self.values.update(configurations_done=int(res.used.sum()), rms_residual=rms,
                           model_file=str(out), identifiable=int(res.identifiable.sum()),
                           holdout=res.holdout, spread_nominal=res.nominal_spread,
                           spread=res.spread, solve_seconds=res.seconds)
        for w in res.warnings:
            self.get_logger().warning(w)
        self._set_state(CalibrationState.SOLVED)
        self.get_logger().info(
            f'solved: {int(res.identifiable.sum())} of {len(res.names)} parameters '
            f'identifiable, TCP spread {res.nominal_spread * 1e6:.2f} -> '
            f'{res.spread * 1e6:.3f} µm, held-out {res.holdout * 1e6:.3f} µm, '
            f'{res.seconds:.2f} s -> {out}')
        self._report()

    def shutdown(self) -> None:
        if self.job is not None:
            self._end_job(CalibrationState.STOPPED)
        closed = self.closing.wait(25.0)           # the bag closed before the node exits
        if closed is not None:
            self._bag_closed(*closed[1:])


def main() -> int:
    return run_node(CalibrationNode)


if __name__ == '__main__':
    sys.exit(main())
