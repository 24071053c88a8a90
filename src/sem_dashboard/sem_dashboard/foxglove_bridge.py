"""sem_foxglove_bridge: the graph live in Foxglove (``ws://127.0.0.1:8765``), on the official
``foxglove-sdk``.

Reads every node's latched status (``status_topics``); while a client subscribes to the
image or the state, ``sem/preview`` (or ``sem/image``: parameter ``frames``) with its
``sem/state``; while one subscribes to the joints or the TCP pose, ``/joint_states``; never
``sim/*``. Serves a Foxglove WebSocket server (open it in the
Foxglove app: "Open connection", Foxglove WebSocket, the URL above) with the channels

- ``/sem/image`` (``foxglove.CompressedImage``, JPEG, at most ``max_fps`` frames a second,
  frame ``sem_image``; the preview's size when it shows the preview) and ``/sem/state``
  (JSON: the column state of that frame);
- ``/statuses`` (``foxglove.Log``: one entry when a node's status message or level changes,
  named by the node, the level mapped from DiagnosticStatus) and ``/status/<node>`` (JSON:
  each node's newest status with its values, bridged with the next frame or after 0.25 s);
- ``/joint_states`` (``foxglove.JointStates``) and ``/robot/tcp_pose`` (``foxglove.PoseInFrame``
  in ``robot_base``: the TCP of those joints through the robot model, ``model_file``; the
  model's, not the truth).

The recorded bags (MCAP, rosbag2) open in Foxglove as they are (docs/dashboard.md).
"""

from __future__ import annotations

import math
import sys
import time

import foxglove
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from foxglove.channels import (
    CompressedImageChannel,
    JointStatesChannel,
    LogChannel,
    PoseInFrameChannel,
)
from foxglove.messages import (
    CompressedImage,
    JointStates,
    Log,
    LogLevel,
    Pose,
    PoseInFrame,
    Quaternion,
    Timestamp,
    Vector3,
)
from foxglove.messages import JointState as FgJointState
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sem_core.kinematics import KinematicModel, ModelError
from sem_core.paths import shipped
from sem_core.transforms import quat_from_matrix
from sem_dashboard.view import encode_frame
from sem_dashboard.viewer import (
    FramePacer,
    FrameSource,
    StatusSender,
    Watched,
    declare_viewer,
    level_of,
    subscribe_statuses,
)
from sem_ros.conversions import JointStateError, joint_vectors, stamp_ns
from sem_ros.frames import Frame, FrameSync
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher

FG_LEVELS = {'ok': LogLevel.Info, 'warn': LogLevel.Warning, 'error': LogLevel.Error,
             'stale': LogLevel.Warning}


def _stamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


class FoxgloveBridge(Node):
    def __init__(self):
        super().__init__('sem_foxglove_bridge')
        self.params = p = Parameters(self)
        declare_viewer(p, 'the Foxglove WebSocket server', 8765, 1024)
        p.declare('joint_rate', 30.0, '/joint_states and /robot/tcp_pose bridged this many '
                  'times a second at most (the driver writes 200)', lo=1.0, hi=1000.0,
                  read_only=True)
        p.declare('model_file', 'config/robot_nominal.yaml', 'the robot model whose TCP '
                  '/robot/tcp_pose shows', read_only=True)
        try:
            self.model = KinematicModel.load(shipped(p['model_file'], 'sem_core'))
        except (OSError, ModelError, KeyError, ValueError) as exc:
            raise StartupError(f'model_file {p["model_file"]}: {exc}') from None
        self._warn = RateLimitedLog(self.get_logger().warning)
        self.ctx = foxglove.Context()
        self.ch_image = CompressedImageChannel('/sem/image', context=self.ctx)
        self.ch_state = foxglove.Channel('/sem/state', context=self.ctx)
        self.ch_log = LogChannel('/statuses', context=self.ctx)
        self.ch_joints = JointStatesChannel('/joint_states', context=self.ctx)
        self.ch_tcp = PoseInFrameChannel('/robot/tcp_pose', context=self.ctx)
        # every status channel before the server starts: one created while a client is
        # connected was advertised and then refused its subscription ("Unknown channel ID")
        # in 2 of 5 runs (foxglove-sdk 0.30.3)
        self.ch_status: dict[str, foxglove.Channel] = {
            topic: foxglove.Channel(topic, context=self.ctx) for topic in p['status_topics']}
        self.newest: dict[str, tuple[dict, int]] = {}    # topic: (newest status, time)
        self.last_log: dict[str, tuple[Log, int]] = {}   # topic: (its last change, time)
        self.unsent: dict[str, tuple[dict, int]] = {}    # the newest not yet sent
        self.subscribed: set[str] = set()                # status channels with a client
        self.changes: list = []                          # (Log, time) not yet sent
        self.joints_sent = -math.inf
        self.frames_sent = 0
        try:
            self.server = foxglove.start_server(name='sem_foxglove_bridge', host=p['host'],
                                                port=p['port'], context=self.ctx)
        except Exception as exc:             # the SDK raises its own error types
            raise StartupError(f'cannot serve Foxglove on {p["host"]}:{p["port"]}: '
                               f'{exc}') from None
        self.url = f'ws://{p["host"]}:{self.server.port}'
        self.get_logger().info(f'Foxglove WebSocket server: {self.url}')
        self.status = StatusPublisher(self, 'foxglove_bridge/status')
        self._report()
        wall = Clock(clock_type=ClockType.STEADY_TIME)    # a viewer's pace, whatever ROS time does
        self.create_timer(1.0, self._report, clock=wall)
        self.statuses = StatusSender(self, self._send_statuses)
        self.sync = FrameSync(lambda f: self.pacer.arrived(f), self._warn,
                              required=('pixel_size',), binned=True)
        self.source = FrameSource(self, p['frames'], self.sync, self.get_logger().info)
        self.pacer = FramePacer(self, p['max_fps'], self.source, self._send_frame)
        subscribe_statuses(self, p['status_topics'], self._status)
        self.joints_sub = Watched(self, JointState, '/joint_states', self._joints, 10)
        self.create_timer(0.05, self._watch, clock=wall)

    def _watch(self) -> None:
        """The frames and the joints are read while a client subscribes to a channel made of
        them, not otherwise. A client that subscribes to a status channel gets the node's
        newest status at once (``/statuses``: each node's last change), as a late subscriber
        of the latched topic would."""
        for topic, ch in [*self.ch_status.items(), ('/statuses', self.ch_log)]:
            if not ch.has_sinks():
                self.subscribed.discard(topic)
                continue
            if topic in self.subscribed:
                continue
            self.subscribed.add(topic)
            if topic == '/statuses':
                unsent = {id(c) for c in self.changes}
                self.changes.extend(v for v in self.last_log.values() if id(v) not in unsent)
            elif topic in self.newest and topic not in self.unsent:
                self.unsent[topic] = self.newest[topic]
            self.statuses.hold()
        self.source.watch(self.ch_image.has_sinks() or self.ch_state.has_sinks())
        self.joints_sub.watch(self.ch_joints.has_sinks() or self.ch_tcp.has_sinks())

    def _report(self) -> None:
        self.status.publish('serving', url=self.url, frames_sent=self.frames_sent)

    def _send_frame(self, frame: Frame) -> None:
        """A frame to bridge, when the pacer says (``viewer.FramePacer``), as on the page."""
        try:
            jpeg, _ = encode_frame(frame.image, self.params['max_side'],
                                   self.params['jpeg_quality'])
        except ValueError as exc:
            self._warn('encode', f'a frame was not bridged: {exc}')
            return
        self.frames_sent += 1
        ts = _stamp(frame.stamp_ns)
        self.ch_image.log(CompressedImage(timestamp=ts, frame_id='sem_image', data=jpeg,
                                          format='jpeg'), log_time=frame.stamp_ns)
        self.ch_state.log({k: (v if np.isfinite(v) else None) for k, v in frame.state.items()},
                          log_time=frame.stamp_ns)
        self.statuses.send()

    def _status(self, topic: str, msg: DiagnosticStatus) -> None:
        """Kept, bridged when the StatusSender says. Every change of a message or level is
        logged."""
        level = level_of(msg)
        now = self.get_clock().now().nanoseconds
        values = {kv.key: kv.value for kv in msg.values}
        last = self.newest.get(topic, ({}, 0))[0]
        self.unsent[topic] = self.newest[topic] = (
            {'name': msg.name, 'level': level, 'message': msg.message, 'values': values}, now)
        self.statuses.hold()
        if (last.get('message'), last.get('level')) != (msg.message, level):
            self.last_log[topic] = (Log(timestamp=_stamp(now), level=FG_LEVELS[level],
                                        message=msg.message, name=msg.name or topic), now)
            self.changes.append(self.last_log[topic])

    def _send_statuses(self) -> None:
        unsent, self.unsent = self.unsent, {}
        changes, self.changes = self.changes, []
        for topic, (status, t) in unsent.items():      # each of status_topics has its channel
            self.ch_status[topic].log(status, log_time=t)
        for entry, t in changes:
            self.ch_log.log(entry, log_time=t)

    def _joints(self, msg: JointState) -> None:
        now = time.monotonic()
        if now - self.joints_sent < 0.9 / self.params['joint_rate']:
            return
        self.joints_sent = now
        try:
            q, _ = joint_vectors(msg, self.model.names)
        except JointStateError as exc:
            self._warn('joints', f'joint_states not bridged: {exc}')
            return
        t = stamp_ns(msg.header.stamp)
        ts = _stamp(t)
        self.ch_joints.log(JointStates(timestamp=ts, joints=[
            FgJointState(name=n, position=float(v)) for n, v in zip(self.model.names, q,
                                                                     strict=True)]),
            log_time=t)
        pose = self.model.tcp_pose(q)
        x, y, z, w = quat_from_matrix(pose.rotation)
        p = pose.translation
        self.ch_tcp.log(PoseInFrame(timestamp=ts, frame_id='robot_base', pose=Pose(
            position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)))),
            log_time=t)

    def shutdown(self) -> None:
        self.server.stop()


def main() -> int:
    return run_node(FoxgloveBridge)


if __name__ == '__main__':
    sys.exit(main())
