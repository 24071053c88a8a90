"""robot_driver_node over ROS: watchdog, moves, truth, refusals, trajectories, enable/stop."""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Log
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sem_core.kinematics import KinematicModel
from sem_experiments.steps import values
from sem_ros.conversions import stamp_ns, to_stamp

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
TRUE = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
NAMES = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']
VEL = '/velocity_controller/commands'
POS = '/position_controller/commands'
TRAJ = '/joint_trajectory_controller/joint_trajectory'


@pytest.fixture
def robot(graph):
    joints = graph.probe.subscribe('/joint_states', JointState)
    true = graph.probe.subscribe('/sim/joint_states', JointState)
    tcp = graph.probe.subscribe('/sim/tcp_pose', PoseStamped)
    rosout = graph.probe.subscribe('/rosout', Log)
    # the probe's command publishers before the driver: matched both ways by the time the tests
    # use them (one created just before its only message can lose it: GraphProbe.publisher)
    for topic, cls in ((VEL, Float64MultiArray), (POS, Float64MultiArray),
                       (TRAJ, JointTrajectory)):
        graph.probe.publisher(topic, cls)
    proc = graph.start_node('robot_driver_node')
    joints.wait_count(20, timeout=30)
    for topic in (VEL, POS, TRAJ):
        graph.probe.wait_for_subscriber(topic)
    return graph, proc, joints, true, tcp, rosout


def tcp_xyz(msg: PoseStamped) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


def now_s(graph) -> float:
    return graph.probe.node.get_clock().now().nanoseconds * 1e-9


def t_of(msg) -> float:
    return stamp_ns(msg.header.stamp) * 1e-9


def test_velocity_then_silence_stops_within_timeout(robot):
    graph, proc, joints, *_ = robot
    pub = graph.probe.publisher(VEL, Float64MultiArray)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        pub.publish(Float64MultiArray(data=[0.8e-3, 0.0, 0.0, 0.0, 0.0, 0.1]))
        t_last = now_s(graph)
        time.sleep(0.02)
    time.sleep(0.6)
    moving = [m for m in joints.messages if t_of(m) > t_last - 0.3 and abs(m.velocity[0]) > 0.5e-3]
    assert moving, 'the robot never moved'
    still = next(t_of(m) for m in joints.messages
                 if t_of(m) > t_last and abs(m.velocity[0]) < 1e-9 and abs(m.velocity[5]) < 1e-9)
    print(f'still {1e3 * (still - t_last):.1f} ms after the last velocity command')
    assert still - t_last <= 0.2             # command_timeout 0.1 s; 0.2 s it was 0.25 s
    assert proc.running()


def test_a_refused_velocity_command_stops_the_motion_at_once(robot):
    """Moving under velocity commands, then one the driver refuses (NaN): the robot must
    hold still from that command on, not run on the previous one until the watchdog."""
    graph, proc, joints, true, *_ = robot
    pub = graph.probe.publisher(VEL, Float64MultiArray)
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        pub.publish(Float64MultiArray(data=[0.8e-3, 0.0, 0.0, 0.0, 0.0, 0.0]))
        time.sleep(0.02)
    joints.wait(lambda m: m.velocity[0] > 0.5e-3, timeout=5)
    pub.publish(Float64MultiArray(data=[0.8e-3, math.nan, 0.0, 0.0, 0.0, 0.0]))
    t_refused = now_s(graph)
    time.sleep(0.5)
    still = next(t_of(m) for m in joints.messages
                 if t_of(m) > t_refused - 0.05 and abs(m.velocity[0]) < 1e-9)
    after = [m.position[0] for m in true.messages if t_of(m) >= still]
    print(f'still {1e3 * (still - t_refused):.1f} ms after the refused command; then moved '
          f'{(max(after) - min(after)) * 1e9:.1f} nm')
    assert still - t_refused <= 0.05         # the watchdog alone took 0.19 s
    assert max(after) - min(after) < 1e-9
    assert proc.running()


def test_a_flood_of_bad_commands_is_logged_once_a_second_and_a_huge_trajectory_refused(robot):
    """A thousand NaN velocity commands logged 1 000 lines; a trajectory of 100 000 points
    blocked the executor (and /joint_states) for 1.7 s."""
    graph, proc, joints, _, _, rosout = robot
    pub = graph.probe.publisher(VEL, Float64MultiArray)
    n = len(rosout)
    bad = Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    t0 = time.monotonic()
    for _ in range(1000):
        pub.publish(bad)
    time.sleep(max(0.0, 1.5 - (time.monotonic() - t0)))
    lines = [m.msg for m in rosout.messages[n:] if m.name == 'robot_driver_node']
    print(f'{len(lines)} lines for 1000 refused commands in {time.monotonic() - t0:.2f} s')
    assert 1 <= len(lines) <= 3, lines
    n_js = len(joints)
    big = make_trajectory(now_s(graph) + 1.0, [(1.0 + k * 1e-3, [0.0] * 6)
                                               for k in range(100_000)])
    n = len(rosout)
    graph.probe.publish(TRAJ, big)
    line = rosout.wait(lambda m: 'more than 10000 points' in m.msg, since=n, timeout=20)
    assert line.level == Log.ERROR
    time.sleep(0.5)
    t = [t_of(m) for m in joints.messages[n_js:]]
    gap = max(np.diff(t))
    print(f'largest /joint_states gap meanwhile {gap * 1e3:.0f} ms')
    assert gap < 0.5
    assert proc.running()


def writer_pid(proc) -> int:
    """The driver's writer process: in the driver's process group, started with
    ``-m robot_driver_node.writer``."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
            if b'robot_driver_node.writer' in argv and os.getpgid(int(entry.name)) == proc.pid:
                return int(entry.name)
        except (OSError, ProcessLookupError):
            continue
    raise AssertionError('no writer process in the driver\'s group')


def test_a_held_writer_holds_neither_the_watchdog_nor_the_stop(robot):
    """Every topic write of the driver is made by its writer process: one held still (as a
    write that waits in the middleware holds it, here SIGSTOP for 2 s) must not hold the
    control loop. Under velocity commands, the writer stopped, the commands end: the true
    axes stop by the watchdog within 0.2 s of the last command, /robot/stop answers while the
    writer is held, and once it runs again every state of the pause comes, in order."""
    graph, proc, joints, true, _, _ = robot
    status = graph.probe.subscribe('/robot/status', DiagnosticStatus)
    pid = writer_pid(proc)
    pub = graph.probe.publisher(VEL, Float64MultiArray)
    cmd = Float64MultiArray(data=[0.8e-3, 0.0, 0.0, 0.0, 0.0, 0.1])
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        pub.publish(cmd)
        time.sleep(0.02)
    joints.wait(lambda m: m.velocity[0] > 0.5e-3, timeout=5)
    os.kill(pid, signal.SIGSTOP)
    try:
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            pub.publish(cmd)
            t_last = now_s(graph)
            time.sleep(0.02)
        n_true = len(true)
        time.sleep(0.5)
        t0 = time.monotonic()
        answer = graph.probe.call('/robot/stop', Trigger, timeout=5)
        answered = time.monotonic() - t0
        assert answer.success, answer.message
        time.sleep(max(0.0, 2.0 - (time.monotonic() - t0) - 0.8))
        assert len(true) == n_true, 'the held writer published'
    finally:
        os.kill(pid, signal.SIGCONT)
    true.wait(lambda m: t_of(m) > t_last + 1.5, timeout=10)
    window = [m for m in true.messages if t_last - 0.3 < t_of(m) < t_last + 1.5]
    stamps = np.array([t_of(m) for m in window])
    q = np.array([m.position[0] for m in window])
    moving = np.nonzero(np.abs(np.diff(q)) > 1e-12)[0]
    still = stamps[moving[-1] + 1]
    print(f'writer held 2 s: true j1 still {1e3 * (still - t_last):.1f} ms after the last '
          f'command; /robot/stop answered in {answered * 1e3:.1f} ms; largest stamp gap '
          f'{1e3 * max(np.diff(stamps)):.1f} ms over {len(window)} states')
    assert still - t_last <= 0.2
    assert answered < 1.0
    assert np.all(np.diff(stamps) > 0) and max(np.diff(stamps)) < 0.02   # none lost, in order
    n = len(status)
    status.wait(lambda m: 'loop_gap' in values(m), since=n, timeout=10)
    last = values(status.last)
    print('status after:', last)
    assert last['states_dropped'] == '0' and last['writer_restarts'] == '0'
    assert proc.running()


def test_commands_are_dated_by_their_reception_not_by_when_they_are_taken():
    """A command can wait in the middleware's queue while the driver's process is held (beside
    a busy loop a held driver took a velocity command 0.7 s after it was sent, just after a
    /robot/stop sent later, and the robot moved again for 0.1 s). The driver judges a command
    by when the middleware received it (its MessageInfo): one received before a stop is
    dropped however late it is taken, and a velocity command taken more than command_timeout
    after it was received is dropped. In-process, the callbacks called with the reception
    times such a hold gives (a hold cannot be made on purpose from outside the process)."""
    import rclpy
    from rclpy.context import Context

    from robot_driver_node.node import RobotDriverNode

    context = Context()
    rclpy.init(context=context)
    node = RobotDriverNode(context=context)
    try:
        v = Float64MultiArray(data=[0.5e-3, 0.0, 0.0, 0.0, 0.0, 0.0])
        p = Float64MultiArray(data=[0.1e-3, 0.0, 0.0, 0.0, 0.0, 0.0])
        late = time.time_ns() - int((node.timeout + 0.4) * 1e9)
        node._on_velocity(v, {'received_timestamp': late})
        assert node.mode == 'idle'                          # taken 0.4 s past its timeout
        node._on_position(p, {'received_timestamp': late})
        assert node.mode == 'position'                      # a set-point has no timeout
        node._on_velocity(v, {'received_timestamp': time.time_ns()})
        assert node.mode == 'velocity'                      # a fresh command runs
        before = time.time_ns()
        node._on_stop(Trigger.Request(), Trigger.Response())
        node._on_velocity(v, {'received_timestamp': before})
        assert node.mode == 'stopped'                       # received before the stop
        node._on_position(p, {'received_timestamp': before})
        assert node.mode == 'stopped'                       # a set-point too
        node._on_velocity(v, None)                          # no MessageInfo: dated now
        assert node.mode == 'velocity'
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_killed_writer_is_started_again(robot):
    graph, proc, joints, _, _, rosout = robot
    status = graph.probe.subscribe('/robot/status', DiagnosticStatus)
    first = writer_pid(proc)
    n = len(rosout)
    os.kill(first, signal.SIGKILL)
    line = rosout.wait(lambda m: 'writer process exited' in m.msg, since=n, timeout=10)
    assert line.level == Log.ERROR and line.name == 'robot_driver_node'
    n_js = len(joints)
    joints.wait_count(n_js + 20, timeout=20)
    status.wait(lambda m: values(m).get('writer_restarts') == '1', timeout=10)
    assert writer_pid(proc) != first
    assert proc.running()


def test_position_move_and_true_tcp(robot):
    graph, _, joints, true, tcp, _ = robot
    target = [0.4e-3, -0.3e-3, 0.2e-3, math.radians(3), math.radians(-2), 0.5]
    graph.probe.publish(POS, Float64MultiArray(data=target))
    def arrived(m) -> bool:
        e = np.abs(np.array(m.position) - target)
        return e[:3].max() <= 5e-9 and e[3:].max() <= 5e-6

    joints.wait(arrived, timeout=20, what='joints at the target')
    q = np.array(joints.last.position)
    assert np.abs(q[:3] - target[:3]).max() <= 5e-9       # encoder noise 1 nm + 1 nm quantum
    assert np.abs(q[3:] - target[3:]).max() <= 5e-6
    # /sim/tcp_pose is the true model's FK of the true joints, stamp for stamp.
    by_stamp = {stamp_ns(m.header.stamp): m for m in tcp.messages}
    checked = 0
    for m in true.messages[-50:]:
        pose = by_stamp.get(stamp_ns(m.header.stamp))
        if pose is None:
            continue
        assert np.abs(tcp_xyz(pose) - TRUE.tcp_position(m.position)).max() < 1e-12
        checked += 1
    assert checked >= 30
    # The stage lags the drive by half the backlash on each linear axis moved.
    qt = np.array(true.last.position)
    assert np.abs(np.abs(qt[:3] - q[:3]) - 1e-6).max() < 5e-9


@pytest.mark.parametrize('topic,data,words', [
    (POS, [0.0] * 5, ['5 values', 'expected 6']),
    (POS, [0.0, math.nan, 0.0, 0.0, 0.0, 0.0], ['index 1', 'nan']),
    (POS, [0.0, 0.0, 7e-3, 0.0, 0.0, 0.0], ['index 2', '0.007', 'limit 0.006']),
    (VEL, [0.0, 0.0, 0.0, 0.0, 0.0, math.inf], ['index 5', 'inf']),
    (VEL, [2e-3, 0.0, 0.0, 0.0, 0.0, 0.0], ['index 0', '0.002', 'limit ±0.001']),
    (VEL, [0.0] * 7, ['7 values']),
    (POS, [0.0, 0.0, 0.0, 0.0, 0.0, 1e6], ['index 5', '1000000.0', 'continuous']),
])
def test_refused_commands_cause_no_motion(robot, topic, data, words):
    graph, proc, _, _, tcp, rosout = robot
    tcp.wait_count(10, timeout=10)
    before = tcp_xyz(tcp.last)
    n = len(rosout)
    graph.probe.publish(topic, Float64MultiArray(data=data))
    line = rosout.wait(lambda m: 'refused' in m.msg, since=n, timeout=10, what='a refusal')
    for w in words:
        assert w in line.msg, line.msg
    assert line.level == Log.ERROR
    k = len(tcp)
    tcp.wait_count(k + 40, timeout=10)
    moved = max(np.abs(tcp_xyz(m) - before).max() for m in tcp.messages[k:])
    assert moved < 1e-9
    assert proc.running()


def make_trajectory(start, points, names=NAMES) -> JointTrajectory:
    msg = JointTrajectory(joint_names=names)
    msg.header.stamp = to_stamp(int(start * 1e9))
    for tfs, pos in points:
        pt = JointTrajectoryPoint(positions=pos)
        pt.time_from_start = Duration(sec=int(tfs), nanosec=int((tfs % 1) * 1e9))
        msg.points.append(pt)
    return msg


def test_trajectory_is_followed_at_its_stamps(robot):
    graph, _, joints, *_ = robot
    start = now_s(graph) + 0.3
    points = [(0.5, [0.2e-3, 0, 0, 0, 0, 0.1]), (1.0, [0.5e-3, 0.1e-3, 0, 0, 0, 0.2]),
              (1.5, [0.3e-3, 0.1e-3, -0.1e-3, 0.01, 0, 0.1])]
    graph.probe.publish(TRAJ, make_trajectory(start, points))
    joints.wait(lambda m: t_of(m) > start + 1.8, timeout=20)
    ts = np.array([t_of(m) for m in joints.messages])
    qs = np.array([m.position for m in joints.messages])
    for tfs, pos in points:
        got = np.array([np.interp(start + tfs, ts, qs[:, i]) for i in range(6)])
        err = np.abs(got - pos)
        print(f't = {tfs} s: error {err[:3].max() * 1e6:.2f} µm, {err[3:].max() * 1e3:.3f} mrad')
        assert err[:3].max() < 3e-6 and err[3:].max() < 1e-3
    err = np.abs(qs[-1] - points[-1][1])
    assert err[:3].max() < 1e-8 and err[3:].max() < 5e-6


def test_unordered_trajectory_is_refused(robot):
    graph, _, _, _, tcp, rosout = robot
    before = tcp_xyz(tcp.last)
    n = len(rosout)
    graph.probe.publish(TRAJ, make_trajectory(now_s(graph), [(1.0, [1e-4, 0, 0, 0, 0, 0]),
                                                             (0.5, [2e-4, 0, 0, 0, 0, 0])]))
    rosout.wait(lambda m: 'not after the previous point' in m.msg, since=n, timeout=10)
    k = len(tcp)
    tcp.wait_count(k + 60, timeout=10)
    assert max(np.abs(tcp_xyz(m) - before).max() for m in tcp.messages[k:]) < 1e-9


def test_disabled_drives_ignore_motion_and_say_so_once(robot):
    graph, _, joints, _, tcp, rosout = robot
    assert graph.probe.call('/robot/enable', SetBool, SetBool.Request(data=False)).success
    before = tcp_xyz(tcp.last)
    n = len(rosout)
    for _ in range(3):
        graph.probe.publish(POS, Float64MultiArray(data=[1e-3, 0, 0, 0, 0, 0]))
        time.sleep(0.1)
    k = len(tcp)
    tcp.wait_count(k + 40, timeout=10)
    assert max(np.abs(tcp_xyz(m) - before).max() for m in tcp.messages) < 1e-9
    said = [m for m in rosout.messages[n:] if 'disabled' in m.msg]
    assert len(said) == 1, [m.msg for m in rosout.messages[n:]]
    assert graph.probe.call('/robot/enable', SetBool, SetBool.Request(data=True)).success
    graph.probe.publish(POS, Float64MultiArray(data=[1e-4, 0, 0, 0, 0, 0]))
    joints.wait(lambda m: abs(m.position[0] - 1e-4) < 5e-9, timeout=10)


def test_stop_service_halts(robot):
    graph, _, joints, *_ = robot
    graph.probe.publish(POS, Float64MultiArray(data=[3e-3, 0, 0, 0, 0, 0]))
    joints.wait(lambda m: m.velocity[0] > 0.9e-3, timeout=10)
    assert graph.probe.call('/robot/stop', Trigger).success
    t_stop = now_s(graph)
    joints.wait(lambda m: t_of(m) > t_stop + 0.1, timeout=10)
    late = [m for m in joints.messages if t_of(m) > t_stop + 0.05]
    assert all(abs(m.velocity[0]) < 1e-9 for m in late)
    assert late[-1].position[0] < 2e-3


def long_trajectory(graph, target: float, *, irregular: bool = False) -> JointTrajectory:
    """The largest trajectory the driver takes (10 000 points, j1 to ``target`` in 5 s).
    Its points are read as arrays in ~3 ms; ``irregular``: the first point also carries
    velocities (which are then ignored), so every point is read one by one (~0.1 s)."""
    n = 10_000
    msg = make_trajectory(now_s(graph) + 0.3, [(5.0 * (k + 1) / n, [target * (k + 1) / n, 0, 0,
                                                                    0, 0, 0])
                                               for k in range(n)])
    if irregular:
        msg.points[0].velocities = [0.0] * 6
    return msg


def test_a_stop_while_a_large_trajectory_is_checked_wins(robot):
    """Stops that come after the trajectory was received but before its check ended: the
    trajectory is dropped, not started after them. The stops are called every 20 ms for
    0.6 s after the publish, so that some come after its arrival however long the transfer
    takes, and before its reading and check end (~0.1 s point by point)."""
    graph, proc, _, true, _, rosout = robot
    msg = long_trajectory(graph, 1e-3, irregular=True)
    n = len(rosout)
    before = true.last.position[0]
    graph.probe.publish(TRAJ, msg)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        assert graph.probe.call('/robot/stop', Trigger).success
        time.sleep(0.02)
    rosout.wait(lambda m: 'dropped' in m.msg and 'trajectory' in m.msg, since=n, timeout=10)
    k = len(true)
    true.wait_count(k + 200, timeout=10)
    moved = max(abs(m.position[0] - before) for m in true.messages)
    assert moved < 1e-9, f'moved {moved * 1e6:.3f} µm'
    assert proc.running()


def test_large_trajectories_stall_neither_joint_states_nor_the_stop(robot):
    """Trajectories of 10 000 points back to back, read point by point (~0.1 s each in the
    driver's main executor): /joint_states (reception stamps of the middleware) and
    /robot/stop keep their pace. With one executor for everything the largest gap was 337 ms
    and a stop took up to 397 ms (benchmarks/robot_faults.py)."""
    graph, proc, joints, *_ = robot
    n0 = len(joints)
    waits = []
    for k in range(6):
        graph.probe.publish(TRAJ, long_trajectory(graph, 1e-4 * (k % 2), irregular=True))
        time.sleep(0.08)
        t0 = time.monotonic()
        assert graph.probe.call('/robot/stop', Trigger).success
        waits.append(time.monotonic() - t0)
        time.sleep(0.1)
    gap = max(np.diff(joints.received_ns[n0:])) * 1e-9
    print(f'largest /joint_states gap {gap * 1e3:.0f} ms; /robot/stop answered in '
          f'{max(waits) * 1e3:.0f} ms at most')
    assert gap < 0.3 and max(waits) < 0.3
    assert proc.running()


def test_ramp_joints_sends_a_lost_command_again(robot, capsys):
    """The experiments' and tests' motion helper (``steps.ramp_joints``) sends the command
    again when the joints have not moved: with the drives disabled the driver ignores every
    command (as it would never see a lost one); enabled while the first is pending, the second
    moves the robot there."""
    import threading

    from sem_experiments import ExperimentFailed
    from sem_experiments.steps import ramp_joints
    graph, _, joints, *_ = robot
    assert graph.probe.call('/robot/enable', SetBool, SetBool.Request(data=False)).success
    q = [2e-5, -1e-5, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(ExperimentFailed, match='sent 3 times'):
        ramp_joints(graph, joints, q, duration=0.3, resend_after=0.5, timeout=2.5)
    assert 'sending it again (2)' in capsys.readouterr().out
    enable = threading.Timer(0.3, graph.probe.call, ('/robot/enable', SetBool,
                                                     SetBool.Request(data=True)))
    enable.start()
    try:
        ramp_joints(graph, joints, q, duration=0.3, resend_after=1.0, timeout=10.0)
    finally:
        enable.join()
    assert np.abs(np.array(joints.last.position[:2]) - q[:2]).max() < 0.3e-6
    assert 'sending it again (1)' in capsys.readouterr().out


def test_a_stalled_driver_catches_up_its_trajectory_in_simulated_time(graph):
    """The driver stopped (SIGSTOP) for 1.5 wall s under a clock at 10× real time: 15 s of ROS
    time passed, during which the simulated axes went on moving. When it runs again it
    integrates those 15 s step by step, publishing their joint_states with their own stamps:
    the true positions stay on the trajectory. (Before: a gap over 10 s counted as a jump of
    the clock and was skipped, the trajectory jumped 15 s ahead and the axes chased it at their
    velocity limits; in a calibration test on two busy cores the true TCP left its point by
    1.27 mm.) Of the backlog only the last second's states are published (publishing them
    all made a driver at factor 8 fall further behind), so the stamps have one gap of the
    ROS time the stall lasted less about 1 s, and every state on either side of it is on the
    ramp. The stall's ROS time is read from /clock: a starved clock at factor 10 gave 11.7 s
    instead of 15 s on a loaded CI machine."""
    import signal

    from rosgraph_msgs.msg import Clock

    def clock_now() -> float:
        return stamp_ns(clock.last.clock) * 1e-9

    true = graph.probe.subscribe('/sim/joint_states', JointState)
    clock = graph.probe.subscribe('/clock', Clock)
    graph.probe.publisher(TRAJ, JointTrajectory)
    graph.start_node('sem_clock', '-p', 'real_time_factor:=10.0', '-p', "pace_topics:=['']")
    proc = graph.start_node('robot_driver_node', '-p', 'use_sim_time:=true',
                            '-p', 'publish_rate:=20.0')
    true.wait(lambda m: t_of(m) > 1e9, timeout=30, what='/sim/joint_states in simulated time')
    graph.probe.wait_for_subscriber(TRAJ)
    # an 80-s ramp: however late the probe sees the states (a CI run's probe lagged so far that
    # a 40-s ramp ended before the stall), the stall falls inside it
    ramp = [(10.0 * k, [0.1e-3 * k, 0, 0, 0, 0, 0.02 * k]) for k in range(1, 9)]
    graph.probe.publish(TRAJ, make_trajectory(0.0, ramp))       # stamp zero: starts on arrival
    moving = true.wait(lambda m: m.position[0] > 5e-6, timeout=30, what='the ramp under way')
    t_start = t_of(moving) - moving.position[0] / 1e-5          # the ramp runs at 10 µm/s
    true.wait(lambda m: t_of(m) > t_start + 8.0, timeout=30)
    clock.wait(timeout=30, what='/clock at the probe')
    proc.signal(signal.SIGSTOP)
    t_stop = clock_now()
    try:
        time.sleep(1.5)
    finally:
        t_cont = clock_now()
        proc.signal(signal.SIGCONT)
    stall = t_cont - t_stop
    true.wait(lambda m: t_of(m) > t_start + 81.0, timeout=60, what='the end of the ramp')
    # the states from 5 s before the stall to 20 s after it, in the order of their stamps (a
    # starved driver also skips up to 9 s between two ticks, a gap of under 8 s in the states),
    # and at least the last state before the stall: a CI run's driver, starved just before
    # the SIGSTOP, had not stepped for 6 s of ROS time, and a window from 5 s before the stall
    # left out the gap's start
    before = [t_of(m) for m in true.messages if t_start + 1.0 < t_of(m) < t_stop]
    assert before, 'no state of the ramp before the stall'
    lo = max(t_start + 1.0, min(t_stop - 5.0, max(before) - 0.5))
    hi = min(t_start + 79.0, t_cont + 20.0)
    msgs = sorted((m for m in true.messages if lo < t_of(m) < hi), key=t_of)
    ts = np.array([t_of(m) for m in msgs])
    j1 = np.array([m.position[0] for m in msgs])
    err = np.abs(j1 - 1e-5 * (ts - t_start))
    i = int(np.argmax(np.diff(ts)))
    gap = float(ts[i + 1] - ts[i])
    print(f'stalled from {t_stop - t_start:.3f} to {t_cont - t_start:.3f} s of the ramp '
          f'({stall:.3f} s of ROS time); largest gap between stamps {gap:.3f} s, from '
          f'{ts[i] - t_start:.3f} to {ts[i + 1] - t_start:.3f} s; j1 off the ramp by at most '
          f'{err.max() * 1e6:.2f} µm over {len(ts)} states')
    assert stall > 5.0, stall                # 1.5 wall s at factor 10, however starved
    assert t_cont + 2.0 < t_start + 79.0, 'the stall came after the ramp'
    assert ts[i] < t_cont and ts[i + 1] > t_stop, 'the largest gap is not the stall'
    # the stall less the second published; at least what /clock showed between the signals
    # (the driver resumes later, never earlier), less a 20 Hz period and the probe's delay.
    # The stall starts at the driver's last state before it if that is later than the
    # probe's /clock at the SIGSTOP: a probe starved beside a busy loop read a clock 1.5 s
    # of ROS time old, and the stall looked 15.05 s long where the driver's was 14.5 s
    seen = t_cont - max(t_stop, ts[i])
    assert seen - 1.3 < gap < stall + 15.0, (gap, seen, stall)
    assert err.max() < 5e-6, err.max()      # the play (2 µm) and the start's estimate
    assert proc.running()


def test_a_stalled_driver_holds_the_simulation_clock(graph):
    """sem_clock paces on /joint_states by default: the driver stopped (SIGSTOP) for 1.5 wall
    s under a clock at 10× real time holds simulated time about max_lag (2 s) after its last
    state, not 15 s on, so it has 2 s to catch up instead of 15. (A CI run's calibration test
    at 8× on two loaded cores: the driver's catch-ups of 13-20 s of ROS time took 1.6-2.5
    wall s each, during which the clock ran as far again; the servo's frames found no joint
    states near them and the object was lost.) When the driver runs again, so does time."""
    import signal

    from diagnostic_msgs.msg import DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    clock = graph.probe.subscribe('/clock', Clock)
    status = graph.probe.subscribe('/clock/status', DiagnosticStatus, latched=True)
    joints = graph.probe.subscribe('/joint_states', JointState)
    graph.start_node('sem_clock', '-p', 'real_time_factor:=10.0')
    proc = graph.start_node('robot_driver_node', '-p', 'use_sim_time:=true',
                            '-p', 'publish_rate:=20.0')
    joints.wait(lambda m: t_of(m) > 1e9, timeout=30, what='/joint_states in simulated time')
    # the clock paces on the states once it has heard them, not when it has subscribed: a
    # stall just after "pacing on" (40 ms, before the subscription matched) held nothing
    status.wait(lambda m: values(m).get('pacing_on') == '/joint_states', timeout=30,
                what='the clock pacing on /joint_states')

    def sim() -> float:
        return stamp_ns(clock.last.clock) * 1e-9

    n = len(status)
    last = t_of(joints.wait(lambda m: True, since=len(joints), timeout=10))
    proc.signal(signal.SIGSTOP)
    try:
        time.sleep(1.5)                  # less than max_hold (2 wall s): still held
        held = sim()
    finally:
        proc.signal(signal.SIGCONT)
    status_held = values(status.wait(lambda m: m.message == 'held', since=n, timeout=5,
                                     what='the clock held'))
    print(f'1.5 wall s stopped: the clock at {held - last:.3f} s past the last joint state')
    assert held - last < 3.0, held - last            # max_lag 2 s, the probe's delays
    assert status_held['held_by'] == '/joint_states'
    joints.wait(lambda m: t_of(m) > held + 5.0, timeout=10, what='time running on')
    assert proc.running()
