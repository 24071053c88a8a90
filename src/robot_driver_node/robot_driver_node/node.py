"""robot_driver_node: the 3P3R micro-robot as a ROS 2 node (a thin adapter over a backend).

ros2_control-style commands (velocity, position, timed trajectory), ``robot/stop`` and
``robot/enable``; publishes ``joint_states`` at ``publish_rate`` in ROS time (under a coarse
/clock every period is still published, in a burst, with its own stamp) and, for the
simulator, the true joint positions (``sim/joint_states``) and the true TCP pose
(``sim/tcp_pose``). The last command kind received wins; a velocity command older than
``command_timeout`` stops the robot. Bad commands are refused as a whole with one error line.

The control loop (watchdog, trajectory sampling, the backend's update, the states) and
``robot/stop`` run in a thread of their own (``sem_ros.runner.SideExecutor``, node
``<name>_control``): commands are checked in the main executor, off the control path, and
taken under a lock only once they are whole, so no input can stall the loop or the stop. A
command that the middleware received before the last stop (or enable/disable) is dropped,
however late it is taken: one still being converted or checked when the stop came, or one
that waited in the middleware's queue while the node was held or starved; a velocity command
taken more than ``command_timeout`` (wall time) after the middleware received it is dropped
too.

The topics it publishes are written by a process of its own (``robot_driver_node.writer``,
node ``<name>_writer``, fed through a pipe by ``state_pipe``): rclpy writes with the
interpreter lock held, so a write waiting in the middleware would hold the control loop too.
What this process still writes — log lines, service and parameter answers — comes after the
axes were halted or changed (a refusal, a stop, the watchdog) or while nothing moves.
"""

from __future__ import annotations

import math
import os
import re
import sys
import threading
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from robot_driver_node.backends import JointLimits, RobotError, backend_names, create_backend
from robot_driver_node.backends.sim import SimRobotConfig
from robot_driver_node.clock_gaps import ClockGaps
from robot_driver_node.commands import (
    MAX_TRAJECTORY_BYTES,
    MAX_TRAJECTORY_POINTS,
    CommandError,
    Trajectory,
    check_positions,
    check_velocities,
    play_step,
)
from robot_driver_node.state_pipe import StateWriterProcess, pack_state
from robot_driver_node.trajectory_cdr import MalformedTrajectory, parse_joint_trajectory
from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import shipped
from sem_core.transforms import quat_from_matrix
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import SideExecutor, StartupError, run_node

_NUMBER = re.compile(r'[-+]?(\d[\d.]*(e[-+]?\d+)?|nan|inf)')   # a refusal's kind: its text

# A gap of ROS time between two ticks is a jump of the clock, not time to integrate, when it is
# longer than CLOCK_JUMP and longer than the fastest clock (sem_clock's real_time_factor goes up
# to 1000) could have run in the wall time between the ticks (twice that, for margin): the
# first /clock after start-up under use_sim_time (10^9 s in milliseconds), a clock started over.
# Any other gap is a stall of this process (starved, or held in the middleware) during which
# the simulated axes went on moving, and it is caught up step by step. At 1 s, gaps of 1.0-1.9 s
# were seen at real-time factor 4 on a loaded machine; at a fixed 10 s, a stall of 1.75 wall s
# at factor 8 (two graph tests on two cores) was skipped: the validation's trajectory jumped
# 14 s ahead, the axes, each at its velocity limit, left its path and the true TCP its point by
# 1.27 mm. A clock that runs back by more than CLOCK_JUMP starts the loop over too.
CLOCK_JUMP = 10.0
MAX_CLOCK_RATE = 2 * 1000.0
CATCH_UP_PUBLISHED = 1.0        # s of ROS time: the part of a backlog whose states are published
DEG = math.pi / 180


def _six(positive: bool = False):
    def check(value) -> str | None:
        if len(value) != 6 or not all(math.isfinite(v) for v in value):
            return 'needs 6 finite numbers (j1 … j6)'
        if positive and any(v < 0 for v in value):
            return 'needs 6 non-negative numbers'
        return None
    return check


def received_ns(info) -> int:
    """When the middleware received a message (its ``MessageInfo``, system time [ns]); now,
    where it does not say."""
    t = int(info.get('received_timestamp', 0)) if info else 0
    return t if t > 0 else time.time_ns()


class RobotDriverNode(Node):
    def __init__(self, **node_options):
        super().__init__('robot_driver_node', **node_options)   # e.g. context (a test's)
        self.params = p = Parameters(self)
        backend = p.declare('backend', 'sim', 'robot backend', choices=backend_names(),
                            read_only=True)
        model_file = p.declare('sim_model', '', 'kinematic model the simulated robot really '
                               'has, with its joint names and its drives\' play (backlash) '
                               '(default: config/robot_true.yaml)', read_only=True)
        lower = p.declare('position_min', [-6e-3] * 3 + [-10 * DEG] * 2 + [-math.pi],
                          'lower strokes [m, rad]', read_only=True, validate=_six())
        upper = p.declare('position_max', [6e-3] * 3 + [10 * DEG] * 2 + [math.pi],
                          'upper strokes [m, rad]', read_only=True, validate=_six())
        continuous = p.declare('continuous', [False] * 5 + [True],
                               'joints without stroke (the rotation stage)', read_only=True)
        vmax = p.declare('max_velocity', [1e-3] * 3 + [0.05] * 2 + [0.5],
                         'velocity limits [m/s, rad/s]', read_only=True, validate=_six(True))
        amax = p.declare('max_acceleration', [50e-3] * 3 + [2.0] * 2 + [10.0],
                         'acceleration limits [m/s², rad/s²]', read_only=True,
                         validate=_six(True))
        tau = p.declare('time_constant', 5e-3, 'first-order response of the axes [s]',
                        lo=0.0, hi=1.0, read_only=True)
        res = p.declare('encoder_resolution', [1e-9] * 3 + [1e-6] * 3,
                        'encoder quantum [m, rad]', read_only=True, validate=_six(True))
        noise = p.declare('encoder_noise', [1e-9] * 3 + [1e-6] * 3,
                          'encoder noise r.m.s. [m, rad]', read_only=True, validate=_six(True))
        initial = p.declare('initial_positions', [0.0] * 6, 'joint positions at start',
                            read_only=True, validate=_six())
        self.timeout = p.declare('command_timeout', 0.1, 'velocity watchdog [s], fixed at '
                                 'start', lo=0.01, hi=1.0, read_only=True)
        rate = p.declare('publish_rate', 200.0, 'joint_states rate [Hz of ROS time]',
                         lo=1.0, hi=2000.0, read_only=True)
        control_rate = p.declare('control_rate', 200.0, 'rate at which commands and '
                                 'trajectories are sampled into the axes [Hz of ROS time]; at '
                                 'least publish_rate', lo=1.0, hi=5000.0, read_only=True)
        self.base_frame = p.declare('base_frame', 'robot_base', 'frame of sim/tcp_pose',
                                    read_only=True)
        seed = p.declare('seed', 0, 'random seed of the simulator', read_only=True)
        if len(continuous) != 6:
            raise StartupError('continuous needs 6 booleans')
        self.limits = JointLimits(np.array(lower), np.array(upper), np.array(continuous),
                                  np.array(vmax), np.array(amax))
        if np.any(self.limits.lower[~self.limits.continuous]
                  >= self.limits.upper[~self.limits.continuous]):
            raise StartupError('position_min must be below position_max for every joint')
        try:
            if backend == 'sim':
                self.model = KinematicModel.load(
                    shipped(model_file or 'config/robot_true.yaml', 'sem_core'))
                if self.model.nq != 6:
                    raise StartupError(f'sim_model has {self.model.nq} joints; the driver '
                                       'drives six')
                check_positions(initial, self.model.names, self.limits, 'initial_positions')
                config = SimRobotConfig(self.limits, tau, None, np.array(res),
                                        np.array(noise), np.array(initial), seed)
                self.backend = create_backend('sim', model=self.model, config=config)
            else:
                self.model = None
                self.backend = create_backend(backend)
        except (ModelError, RobotError, CommandError) as exc:
            raise StartupError(str(exc)) from None
        self.caps = self.backend.capabilities()
        self.names = list(self.caps.joints)      # the model's (the backend's) joint names

        # every topic write in a process of its own (state_pipe): a write that waits in the
        # middleware holds the interpreter, and with it the control loop, here
        writer = ['--status-name', self.get_fully_qualified_name(),
                  '--hardware-id', self.caps.name, '--joints', ','.join(self.names),
                  '--joint-states', self.resolve_topic_name('joint_states'),
                  '--status', self.resolve_topic_name('robot/status'),
                  '--frame', self.base_frame]
        if self.caps.truth:
            writer += ['--true-joint-states', self.resolve_topic_name('sim/joint_states'),
                       '--tcp-pose', self.resolve_topic_name('sim/tcp_pose')]
        writer += ['--ros-args', '-r', f'__node:={self.get_name()}_writer',
                   '-r', f'__ns:={self.get_namespace()}']
        self.writer = StateWriterProcess(writer, self.get_logger().error)
        self._drop_log = RateLimitedLog(self.get_logger().error, 1.0, count_quiet=True)
        self._late_log = RateLimitedLog(self.get_logger().warning, 1.0, count_quiet=True)
        self.get_logger().info(f'writer process {self.writer.pid} publishes joint_states and '
                               'robot/status')
        self.create_subscription(Float64MultiArray, 'velocity_controller/commands',
                                 self._on_velocity, 10)
        self.create_subscription(Float64MultiArray, 'position_controller/commands',
                                 self._on_position, 10)
        self.create_subscription(JointTrajectory, 'joint_trajectory_controller/joint_trajectory',
                                 self._on_trajectory, 10, raw=True)
        self.create_service(SetBool, 'robot/enable', self._on_enable)

        self.period = 1.0 / rate
        # A trajectory is sampled as a controller does, at its own rate: sampled only at a low
        # publish_rate, each set-point and its velocity were held for a whole period, and at a
        # stage's reversal behind its play the true TCP left the path by ~1 µm.
        self.control_period = 1.0 / max(control_rate, rate)
        self.mode = 'idle'
        self.traj: Trajectory | None = None
        self.t_velocity = -math.inf
        self.t_next: float | None = None
        self._gaps = ClockGaps(CLOCK_JUMP, MAX_CLOCK_RATE)
        self._gaps.moved(time.monotonic())
        self.t_publish = 0.0
        self.refused = 0
        self._refusal_log = RateLimitedLog(self.get_logger().error, 1.0, count_quiet=True)
        self.watchdog_stops = 0
        self._loop_gap = 0.0                 # the largest wall time between control ticks [s]
        self._told_disabled = False
        self._ticks = 0
        # commands change the backend and the mode under this lock; a command received (by the
        # middleware, system time) before the last stop or enable is dropped, not applied
        # after it (a large trajectory takes ~0.2 s to convert and check; a command can wait
        # in the middleware's queue while the node is held or starved, and be taken after a
        # stop that came later: the held-writer test beside a busy loop saw one move the robot
        # again 0.7 s after it was sent, just after /robot/stop)
        self._lock = threading.Lock()
        self._halted_ns = 0
        self._status('idle', backend=self.caps.name, enabled=True)
        control = Node(f'{self.get_name()}_control', namespace=self.get_namespace(),
                       context=self.context, start_parameter_services=False)
        control.create_service(Trigger, 'robot/stop', self._on_stop)
        # woken on the steady clock; each wake catches up on ROS time (simulated time too)
        control.create_timer(max(self.control_period, 1e-3), self._tick,
                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._control_loop = SideExecutor(control, 'robot-control')
        self.get_logger().info(f'{self.caps.name} robot: joints {", ".join(self.caps.joints)}, '
                               f'joint_states at {rate:g} Hz, control at '
                               f'{1.0 / self.control_period:g} Hz')

    # -- commands ------------------------------------------------------------------------

    def _status(self, message: str | None = None, **values) -> None:
        if not self.writer.status(message, **values):
            self._drop_log('status', 'the writer process is behind or gone: a status was '
                           'not published')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _refuse(self, text: str) -> None:
        """A refused motion command stops the robot at once: whoever sent it no longer
        commands what the robot was doing (a velocity would otherwise run on until the
        watchdog, a trajectory to its end)."""
        self.refused += 1
        self.backend.stop()
        self.mode, self.traj = 'stopped: refused', None
        # one line per kind of refusal a second (a flood of NaN commands at 1 kHz logged
        # 1 000 lines/s); the count of those not logged goes with the next line
        self._refusal_log(_NUMBER.sub('#', text), f'refused: {text}; the robot holds still')
        self._status(refused=self.refused)

    def _accepting(self) -> bool:
        if self.backend.enabled():
            return True
        if not self._told_disabled:
            self.get_logger().warning('drives are disabled: motion commands are ignored until '
                                      'robot/enable is called with true')
            self._told_disabled = True
        return False

    def _apply(self, received: int, check, apply, what: str,
               max_age: float | None = None) -> None:
        """Run ``check()`` off the lock, then ``apply(result)`` under it, unless a stop or
        an enable came after the command was received, or (``max_age`` [s of wall time]) it
        is taken that long after it was received; a failed check is a refusal."""
        try:
            result = check()
        except CommandError as exc:
            with self._lock:
                if received >= self._halted_ns:
                    self._refuse(str(exc))
            return
        with self._lock:
            if received < self._halted_ns:
                self.get_logger().warning(f'{what} dropped: robot/stop or robot/enable came '
                                          'after it was received')
                return
            age = (time.time_ns() - received) * 1e-9
            if max_age is not None and age > max_age:
                # it waited while this process was held: the watchdog has had its time
                self._late_log(what, f'{what} dropped: taken {age:.3f} s after it was '
                               f'received, more than command_timeout ({max_age:g} s)')
                return
            apply(result)

    def _on_velocity(self, msg: Float64MultiArray, info=None) -> None:
        received = received_ns(info)
        if not self._accepting():
            return

        def apply(v):
            self.backend.set_velocity(v)
            self.mode, self.traj, self.t_velocity = 'velocity', None, self._now()
        self._apply(received, lambda: check_velocities(msg.data, self.names, self.limits), apply,
                    'a velocity command', max_age=self.timeout)

    def _on_position(self, msg: Float64MultiArray, info=None) -> None:
        received = received_ns(info)
        if not self._accepting():
            return

        def apply(q):
            self.backend.move_absolute(q)
            self.mode, self.traj = 'position', None
        self._apply(received, lambda: check_positions(msg.data, self.names, self.limits), apply,
                    'a position command')

    def _on_trajectory(self, raw: bytes, info=None) -> None:
        """Taken as CDR bytes: the time it came is known before it is read, one too large for
        MAX_TRAJECTORY_POINTS is refused unread, and the rest is read into arrays by
        ``trajectory_cdr`` (rclpy's conversion of 10 000 points took ~0.2 s of the process'
        interpreter, which the control loop shares)."""
        received = received_ns(info)
        if not self._accepting():
            return
        if len(raw) > MAX_TRAJECTORY_BYTES:
            with self._lock:
                self._refuse(f'trajectory of {len(raw)} bytes: more than '
                             f'{MAX_TRAJECTORY_POINTS} points of six joints take')
            return
        try:
            msg = parse_joint_trajectory(raw)
        except MalformedTrajectory as exc:
            with self._lock:
                self._refuse(f'trajectory not readable: {exc}')
            return
        k = len(msg.times)
        if k > MAX_TRAJECTORY_POINTS:
            with self._lock:
                self._refuse(f'trajectory of {k} points: at most {MAX_TRAJECTORY_POINTS}')
            return
        with self._lock:
            q_now = self.backend.read()[0]
        now = self._now()
        start = msg.stamp_ns * 1e-9 or now

        def check():
            return Trajectory.from_arrays(start, msg.joint_names, self.names, msg.times,
                                          msg.positions, msg.velocities, self.limits, q_now,
                                          now)

        def apply(traj):
            self.mode, self.traj = 'trajectory', traj
        self._apply(received, check, apply, f'a trajectory of {k} points')

    def _on_stop(self, request, response):
        with self._lock:
            self._halted_ns = time.time_ns()
            self.backend.stop()
            self.mode, self.traj = 'stopped', None
        response.success, response.message = True, 'all axes halted'
        self.get_logger().info('stop requested: all axes halted')
        return response

    def _on_enable(self, request, response):
        with self._lock:
            self._halted_ns = time.time_ns()
            self.backend.enable(request.data)
            if request.data:
                self._told_disabled = False
                self.mode = 'idle'
            else:
                self.mode, self.traj = 'disabled', None
        response.success = True
        response.message = 'drives enabled' if request.data else 'drives disabled (halted)'
        self.get_logger().info(response.message)
        return response

    # -- control and publication ---------------------------------------------------------

    def _control(self, t: float) -> None:
        if self.mode == 'velocity' and t - self.t_velocity > self.timeout:
            self.backend.stop()
            self.mode = 'stopped: watchdog'
            self.watchdog_stops += 1
            self.get_logger().warning(f'no velocity command for {self.timeout} s: stopping')
        elif self.mode == 'trajectory' and self.traj is not None and \
                play_step(self.backend, self.traj, t):
            self.mode, self.traj = 'position', None

    def _tick(self) -> None:
        with self._lock:
            self._tick_locked()

    def _tick_locked(self) -> None:
        now, wall = self._now(), time.monotonic()
        self._loop_gap = max(self._loop_gap, self._gaps.tick(wall))
        if self.t_next is None or self._clock_jumped(now, wall):
            self.t_next = self.t_publish = now   # start, or a jump of the clock: no backlog
        # the wall time of the last tick at which ROS time had moved on: a stall's gap is
        # judged against it. Not every tick's: this timer wakes in its own thread, and after a
        # stall (SIGSTOP 1.5 s at factor 10, a fresh clone's suite) it woke before the node's
        # executor had taken the /clock backlog, so the 15-s gap came 1 ms after that tick,
        # looked faster than any clock, and was skipped as a jump (j1 151 µm off its ramp);
        # and once more in a later clone (150 µm) when an old /clock came first: so after a
        # pause of the process the wall time counts from the pause's start (``ClockGaps``)
        if self.t_next <= now + 1e-9:
            self._gaps.moved(wall)
        while self.t_next <= now + 1e-9:
            t = self.t_next
            self._control(t)
            self.backend.update(t)
            # a stall's backlog is integrated, but only its last second is published: the
            # messages cost more than the steps, and a driver that published every state of
            # an 11-s backlog at real-time factor 8 fell further behind each time (a fresh
            # clone's calibration test: backlogs of 11 to 33 s, one after another)
            if t >= self.t_publish - 1e-9 and now - t <= CATCH_UP_PUBLISHED:
                self._publish(t)
                self.t_publish = max(self.t_publish + self.period, t + 0.5 * self.period)
            self.t_next = t + self.control_period
        self._ticks += 1
        if self._ticks % 20 == 0:
            q = self.backend.read()[0]
            self._status(self.mode if self.backend.enabled() else 'disabled',
                         enabled=self.backend.enabled(), positions=list(q),
                         refused=self.refused, watchdog_stops=self.watchdog_stops,
                         loop_gap=round(self._loop_gap, 6), states_dropped=self.writer.dropped,
                         writer_restarts=self.writer.restarts)
            self._loop_gap = 0.0

    def _clock_jumped(self, now: float, wall: float) -> bool:
        gap = now - self.t_next
        if -CLOCK_JUMP <= gap <= CLOCK_JUMP:
            return False
        if self.t_next == 0.0:
            return True                          # the first /clock: the clock starts
        jumped = self._gaps.is_jump(gap, wall)
        self.get_logger().warning(
            f'the clock jumped {gap:+.3g} s: the axes go on from where they are' if jumped
            else f'{gap:.1f} s of ROS time passed in {self._gaps.wall_since(wall):.2f} wall s '
            'since the last control step (this process stalled): caught up step by step')
        return jumped

    def _publish(self, t: float) -> None:
        q, v = self.backend.read()
        qt = pose = None
        if self.caps.truth:
            qt = self.backend.true_positions()
            tcp = self.model.tcp_pose(qt)
            pose = [*map(float, tcp.translation), *map(float, quat_from_matrix(tcp.rotation))]
        if not self.writer.send(pack_state(int(round(t * 1e9)), q, v, qt, pose)):
            self._drop_log('state', f'the writer process is behind or gone: '
                           f'{self.writer.dropped} states not published so far')

    def shutdown(self) -> None:
        with self._lock:
            self.backend.stop()
        self._control_loop.close()
        self.backend.update(self._now() + 0.1)
        self.backend.close()
        self.writer.close()


def main() -> int:
    # Fast DDS sends from its own thread, not in publish(): synchronously, a write to a reader
    # that was SIGKILLed (its shared-memory port checked) held the control loop 2.0 s in 2 of
    # 26 runs of tests/test_visual_servo_node.py, and rclpy keeps the interpreter lock
    # through publish(), so nothing else in the process ran meanwhile (docs/GUARANTEES.md).
    # Read when the context is created, so set before run_node; the caller's value wins.
    os.environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'ASYNCHRONOUS')
    return run_node(RobotDriverNode)


if __name__ == '__main__':
    sys.exit(main())
