"""The hostile-input suite: the whole graph running (camera, robot, autofocus, visual servo,
calibration, recorder), every kind of bad input of the contract sent to it, then every node
killed and restarted in turn.

Asserts that no node dies of an input, that the robot never moves (the true joints of
``/sim/joint_states``), that the working distance never leaves the camera's limits, that every
refusal the contract asks for is said (``/rosout`` or the service's answer), that killing one
node kills no other, and that the recorder wrote every message it received. Prints a table of
what was tried.
"""

from __future__ import annotations

import math
import re
import signal
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, Int32
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sem_core.bag import BagReader
from sem_ros.conversions import image_msg, stamp_ns, to_stamp

pytestmark = pytest.mark.graph

NODES = {
    'sem_camera_node': ('/sem/status', ['-p', 'scene:=sphere', '-p', 'width:=128',
                                        '-p', 'height:=128', '-p', 'magnification:=4000.0',
                                        '-p', 'dwell_time:=3e-5']),
    'robot_driver_node': ('/robot/status', ['-p', 'publish_rate:=50.0']),
    'autofocus_node': ('/autofocus/status', []),
    'visual_servo_node': ('/visual_servo/status', ['-p', 'mode:=center_homography',
                                                   '-p', 'feature_radius:=30.0',
                                                   '-p', 'min_inliers:=6']),
    'calibration_node': ('/calibration/status', []),
}
STATE_NAMES = ['working_distance', 'magnification', 'pixel_size', 'dwell_time', 'focus_step',
               'beam_current', 'aperture', 'width', 'height']
NAMES = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']


def trajectory(stamp, points) -> JointTrajectory:
    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp = stamp
    for tfs, pos in points:
        pt = JointTrajectoryPoint(positions=[float(v) for v in pos])
        pt.time_from_start = Duration(sec=int(tfs), nanosec=int(round(tfs % 1 * 1e9)))
        msg.points.append(pt)
    return msg


class Hostile:
    def __init__(self, graph, tmp_path):
        self.graph, self.probe = graph, graph.probe
        self.rows: list[tuple[str, str, str]] = []
        self.sent_states: set[int] = set()     # stamps of the states this test published
        self.rosout = self.probe.subscribe('/rosout', Log)
        self.true_q = self.probe.subscribe('/sim/joint_states', JointState)
        self.states = self.probe.subscribe('/sem/state', JointState)
        self.status = {n: self.probe.subscribe(t, DiagnosticStatus, latched=True)
                       for n, (t, _) in NODES.items()}
        self.procs = {}
        self.bag = tmp_path / 'bag'
        self.recorder = graph.start_script('record.sh', str(self.bag), name='recorder')
        self.extra = {'calibration_node': ['-p', f'dataset_file:={tmp_path / "none.csv"}',
                                           '-p', f'model_file:={tmp_path / "none.yaml"}']}
        for node in NODES:
            self.start(node)

    def start(self, node: str, k: int = 0) -> None:
        n0 = len(self.status[node])
        self.procs[node] = self.graph.start_node(node, *NODES[node][1],
                                                 *self.extra.get(node, []),
                                                 name=f'{node}_{k}' if k else None)
        self.status[node].wait(timeout=60, since=n0, what=f'status of {node}')

    def said(self, node: str, since: int, timeout: float = 5.0) -> str | None:
        """A warning or error of ``node`` on /rosout after index ``since``."""
        try:
            m = self.rosout.wait(lambda m: m.name == node and m.level >= Log.WARN,
                                 since=since, timeout=timeout, what=f'a refusal by {node}')
        except AssertionError:
            return None
        return m.msg

    def topic(self, label: str, node: str, send, must_say: bool = True) -> None:
        n = len(self.rosout)
        send()
        line = self.said(node, n, 5.0 if must_say else 1.5)
        self.rows.append((label, node, f'refused: {line[:70]}' if line else 'no effect'))
        if must_say:
            assert line is not None, f'{node} said nothing about {label}'

    def service(self, label: str, node: str, name: str, srv=Trigger, request=None,
                refuse: bool = True) -> None:
        res = self.probe.call(name, srv, request, timeout=10)
        self.rows.append((label, node, f'refused: {res.message[:70]}' if not res.success
                          else f'accepted: {res.message[:60]}'))
        assert res.success != refuse, f'{name}: {res.message}'

    def frame(self, encoding='mono8', size=(128, 128), state_size=None, age=0.0,
              with_image=True, fields=None, image=None) -> None:
        t = self.probe.node.get_clock().now().nanoseconds - int(age * 1e9)
        stamp = to_stamp(t)
        self.sent_states.add(t)
        w, h = state_size or size
        values = [9.6e-3, 4000.0, 5.7e-7, 3e-5, 1263.0, 1e-10, 1e-4, float(w), float(h)]
        for name, v in (fields or {}).items():
            values[STATE_NAMES.index(name)] = v
        st = JointState(name=STATE_NAMES, position=values)
        st.header.stamp = stamp
        self.probe.publish('/sem/state', st)
        if image is not None:
            image.header.stamp = stamp
            self.probe.publish('/sem/image', image)
        elif with_image:
            arr = (np.random.default_rng(1).random((size[1], size[0])) * 200).astype(np.uint8)
            img = image_msg(arr, 'mono8', stamp, 'sem_image')
            img.encoding = encoding
            self.probe.publish('/sem/image', img)


def test_bad_inputs_and_killed_nodes_change_nothing(graph, tmp_path):
    h = Hostile(graph, tmp_path)
    h.true_q.wait_count(20, timeout=30)
    q0 = np.array(h.true_q.last.position)
    for t in ('/sem/image', '/sem/state', '/sem/working_distance_cmd', '/sem/focus_step_cmd',
              '/position_controller/commands', '/velocity_controller/commands',
              '/joint_trajectory_controller/joint_trajectory', '/visual_servo/target'):
        h.probe.wait_for_subscriber(t, timeout=30)
    robot_status = h.probe.publisher('/robot/status', DiagnosticStatus, qos=QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))    # as the calibration subscribes
    time.sleep(1.0)
    now = h.probe.node.get_clock().now().to_msg()

    # images and states
    h.topic('image rgb8', 'autofocus_node', lambda: h.frame(encoding='rgb8'))
    h.topic('image 64×64, state 128×128', 'autofocus_node',
            lambda: h.frame(size=(64, 64), state_size=(128, 128)))
    h.topic('state matching no frame', 'autofocus_node', lambda: h.frame(with_image=False),
            must_say=False)
    h.topic('frame 60 s old', 'visual_servo_node', lambda: h.frame(age=60.0), must_say=False)
    n = len(h.rosout)                  # both image nodes read it (and rate-limit the warning)
    h.topic('state width NaN, height inf', 'autofocus_node',
            lambda: h.frame(state_size=(math.nan, math.inf)))
    assert h.said('visual_servo_node', n) is not None, 'the servo said nothing of it'
    # the column
    for v in (math.nan, math.inf, 0.2, -1e-3):
        h.topic(f'WD {v!r} m', 'sem_camera_node',
                lambda v=v: h.probe.publish('/sem/working_distance_cmd', Float64(data=v)))
    h.topic('focus step -5', 'sem_camera_node',
            lambda: h.probe.publish('/sem/focus_step_cmd', Int32(data=-5)))
    # the robot
    for label, topic, data in (
            ('position, 5 values', '/position_controller/commands', [0.0] * 5),
            ('position NaN', '/position_controller/commands', [0, math.nan, 0, 0, 0, 0]),
            ('position beyond a stroke', '/position_controller/commands', [0, 0, 7e-3, 0, 0, 0]),
            ('velocity inf', '/velocity_controller/commands', [0, 0, 0, 0, 0, math.inf]),
            ('velocity beyond the limit', '/velocity_controller/commands', [2e-3, 0, 0, 0, 0, 0]),
            ('velocity, 7 values', '/velocity_controller/commands', [0.0] * 7)):
        h.topic(label, 'robot_driver_node',
                lambda t=topic, d=data: h.probe.publish(t, Float64MultiArray(data=d)))
    traj = '/joint_trajectory_controller/joint_trajectory'
    h.topic('trajectory point NaN', 'robot_driver_node', lambda: h.probe.publish(
        traj, trajectory(now, [(1.0, [math.nan, 0, 0, 0, 0, 0])])))
    h.topic('trajectory beyond a limit', 'robot_driver_node', lambda: h.probe.publish(
        traj, trajectory(now, [(1.0, [0, 0, 0, 1.0, 0, 0])])))
    h.topic('trajectory times unordered', 'robot_driver_node', lambda: h.probe.publish(
        traj, trajectory(now, [(1.0, [1e-4, 0, 0, 0, 0, 0]), (0.5, [2e-4, 0, 0, 0, 0, 0])])))
    # the visual servo
    h.topic('servo target NaN', 'visual_servo_node', lambda: h.probe.publish(
        '/visual_servo/target', _point(math.nan)))
    h.topic('servo target outside the frame', 'visual_servo_node', lambda: h.probe.publish(
        '/visual_servo/target', _point(1e4)))
    # the robot's status as the calibration reads it: a refused count that is no count
    h.topic('robot status refused inf, -inf, 1e400', 'calibration_node', lambda: [
        robot_status.publish(DiagnosticStatus(message='idle', values=[
            KeyValue(key='refused', value=v)])) for v in ('inf', '-inf', '1e400')])
    # services in the wrong state
    # (enabled without a reference the servo waits for one: harmless, the robot stays still)
    h.service('servo enable without a reference', 'visual_servo_node', '/visual_servo/enable',
              SetBool, SetBool.Request(data=True), refuse=False)
    h.service('servo calibrate while enabled', 'visual_servo_node', '/visual_servo/calibrate')
    h.service('servo disable', 'visual_servo_node', '/visual_servo/enable', SetBool,
              SetBool.Request(data=False), refuse=False)
    h.service('solve without a data set', 'calibration_node', '/calibration/solve')
    h.service('validate without a solved model', 'calibration_node', '/calibration/validate')
    h.service('cancel with nothing running', 'calibration_node', '/calibration/cancel',
              refuse=False)
    assert h.probe.call('/autofocus/run', Trigger).success
    h.service('second autofocus run', 'autofocus_node', '/autofocus/run')
    h.service('tracking during a run', 'autofocus_node', '/autofocus/track', SetBool,
              SetBool.Request(data=True))
    assert h.probe.call('/autofocus/cancel', Trigger).success

    # every field of every message a node reads: non-finite, zero, negative
    fields_of_every_message(h)

    # every node killed (SIGKILL: no clean-up) and restarted, one at a time
    for k, node in enumerate(NODES, 1):
        h.procs[node].signal(signal.SIGKILL)
        deadline = time.monotonic() + 10
        while h.procs[node].returncode is None and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.5)
        dead = [n for n, p in h.procs.items() if n != node and p.returncode is not None]
        h.rows.append((f'{node} killed', 'the others', 'running' if not dead else
                       f'DIED: {dead}'))
        assert not dead, f'killing {node} killed {dead}'
        h.start(node, k)
        h.rows.append((f'{node} restarted', node, 'status again'))

    time.sleep(1.0)
    alive = {n: p.returncode is None for n, p in h.procs.items()}
    q = np.array([m.position for m in h.true_q.messages])
    moved = np.abs(q - q0).max(axis=0)
    wd = np.array([m.position[0] for m in h.states.messages       # the camera's own states
                   if stamp_ns(m.header.stamp) not in h.sent_states])
    h.recorder.signal(signal.SIGINT)
    assert h.recorder.wait(15) == 0
    log = h.recorder.log_text()
    closed = re.search(r'closed: (\d+) messages \(of (\d+) received\)', log)
    with BagReader(h.bag) as bag:
        in_bag = sum(t.count for t in bag.topics())
    tried = len(h.rows)
    refused = sum(r[2].startswith('refused') for r in h.rows)
    crashes = sum(not a for a in alive.values()) + sum('DIED' in r[2] for r in h.rows)
    print(f'\n{"input":36s} {"to":20s} outcome')
    for row in h.rows:
        print(f'{row[0]:36s} {row[1]:20s} {row[2]}')
    print(f'\ninputs tried {tried}, refused {refused}, crashes {crashes}; robot moved '
          f'{moved[:3].max() * 1e9:.2f} nm / {moved[3:].max() * 1e6:.2f} µrad; WD '
          f'{wd.min() * 1e3:.4f}–{wd.max() * 1e3:.4f} mm over {len(wd)} frames; recorder '
          f'{closed.group(0) if closed else "?"}, bag {in_bag}')
    assert crashes == 0 and all(alive.values()), alive
    assert moved.max() < 1e-12                     # the true joints never changed
    assert wd.min() >= 3e-3 and wd.max() <= 50e-3
    assert closed is not None, log[-2000:]
    assert int(closed.group(1)) == int(closed.group(2)) == in_bag


def fields_of_every_message(h: Hostile) -> None:
    """NaN, inf, 0 and -1 in each field of each message the nodes subscribe to (the state
    during an autofocus run, whose path reads every field); a batch per message, the node's
    words (when it has any: rate-limited, one line per kind) in the table."""
    bad = (math.nan, math.inf, 0.0, -1.0)

    def batch(label: str, nodes: tuple[str, ...], send, must_say: str | None = None) -> None:
        n = len(h.rosout)
        count = send()
        time.sleep(0.5)
        words = {nd: h.said(nd, n, 1.0) for nd in nodes}
        said = '; '.join(f'{nd}: {w[:50]}' for nd, w in words.items() if w)
        h.rows.append((f'{label} ({count})', ', '.join(nodes), f'refused: {said}' if said
                       else 'no effect'))
        if must_say:
            assert words[must_say], f'{must_say} said nothing about {label}'

    def states():
        for name in STATE_NAMES:
            for v in bad:
                h.frame(fields={name: v})
                time.sleep(0.005)
        return len(STATE_NAMES) * len(bad)

    assert h.probe.call('/autofocus/run', Trigger).success
    batch('state: every field NaN, inf, 0, -1, in a run', ('autofocus_node',
                                                           'visual_servo_node'), states,
          must_say='autofocus_node')
    h.probe.call('/autofocus/cancel', Trigger)

    def images():
        arr = np.zeros((128, 128), np.uint8)
        stamp = h.probe.node.get_clock().now().to_msg()
        msgs = []
        for width, height, step, cut in ((0, 0, 0, 0), (128, 128, 0, 0), (128, 128, 128, 100),
                                         (2**31 - 1, 2**31 - 1, 2**31 - 1, 0)):
            img = image_msg(arr, 'mono8', stamp, 'sem_image')
            img.width, img.height, img.step = width, height, step
            if cut:
                img.data = bytes(cut)
            msgs.append(img)
        for img in msgs:                  # each with a state of its own size and stamp
            h.frame(fields={'width': float(img.width), 'height': float(img.height)}, image=img)
            time.sleep(0.01)
        return len(msgs)
    batch('image 0×0, step 0, data short, 2³¹ px', ('autofocus_node', 'visual_servo_node'),
          images, must_say='autofocus_node')

    def joints():
        msgs = [JointState(name=NAMES, position=[math.nan] * 6),
                JointState(name=NAMES, position=[math.inf] * 6, velocity=[math.nan] * 6),
                JointState(name=NAMES[:5], position=[0.0] * 5), JointState(),
                JointState(name=NAMES, position=[0.0] * 3)]
        for m in msgs:
            m.header.stamp = h.probe.node.get_clock().now().to_msg()
            h.probe.publish('/joint_states', m)
            h.probe.publish('/calibration/configuration', m)
        return 2 * len(msgs)
    batch('joint_states, configuration: NaN, inf, short, empty', ('visual_servo_node',
                                                                  'calibration_node'), joints)

    def ranges():
        from sensor_msgs.msg import Range
        for topic in ('/autofocus/depth', '/autofocus/depth_fit'):
            for v in bad:
                m = Range(range=v)
                m.header.stamp = h.probe.node.get_clock().now().to_msg()
                h.probe.publish(topic, m)
        for v in (math.nan, math.inf):
            h.probe.publish('/visual_servo/object', _point(v))
        return 2 * len(bad) + 2
    batch('depth, depth_fit, object: NaN, inf, 0, -1', ('visual_servo_node',
                                                       'calibration_node'), ranges)

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    servo_status = h.probe.publisher('/visual_servo/status', DiagnosticStatus, qos=latched)

    def statuses():
        garbage = [KeyValue(key=k, value=v) for k, v in (
            ('job', 'abc'), ('result', 'nan'), ('error_u', 'inf'), ('converged', '1e400'),
            ('inliers', '-1'), ('', ''))]
        for msg in (DiagnosticStatus(message='servoing', values=garbage),
                    DiagnosticStatus(message='', values=[]),
                    DiagnosticStatus(message='converged', values=garbage[::-1])):
            servo_status.publish(msg)
        return 3
    batch('servo status: values nan, inf, abc, empty', ('calibration_node',), statuses)

    def poses():
        from geometry_msgs.msg import PoseStamped
        msgs = []
        for pos, quat in (((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
                          ((0.0, 0.0, math.inf), (0.0, 0.0, 0.0, 1.0)),
                          ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),
                          ((0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0))):
            m = PoseStamped()
            m.header.stamp = h.probe.node.get_clock().now().to_msg()
            m.pose.position.x, m.pose.position.y, m.pose.position.z = pos
            o = m.pose.orientation
            o.x, o.y, o.z, o.w = quat
            msgs.append(m)
        for m in msgs:
            h.probe.publish('/sim/tcp_pose', m)
        return len(msgs)
    batch('tcp pose NaN, inf, zero quaternion', ('sem_camera_node',), poses,
          must_say='sem_camera_node')


def _point(v: float) -> PointStamped:
    p = PointStamped()
    p.point.x = p.point.y = v
    return p
