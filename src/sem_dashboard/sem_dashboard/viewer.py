"""What both viewers of the graph (the lab page, the Foxglove bridge) share: their
parameters, their lower CPU priority, the frames they show and the statuses they subscribe
to."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState

from sem_dashboard.view import lower_priority
from sem_ros.frames import Frame, FrameSync
from sem_ros.params import Parameters

__all__ = ['FRAME_SOURCES', 'LEVELS', 'STATUS_PERIOD', 'STATUS_TOPICS', 'FramePacer',
           'FrameSource', 'StatusSender', 'Watched', 'declare_viewer', 'level_of',
           'subscribe_statuses']

STATUS_TOPICS = ['/sem/status', '/robot/status', '/autofocus/status', '/visual_servo/status',
                 '/calibration/status', '/depth_control/status']
LEVELS = {0: 'ok', 1: 'warn', 2: 'error', 3: 'stale'}    # DiagnosticStatus.level (a byte)
FRAME_SOURCES = ('auto', 'preview', 'image')
STATUS_PERIOD = 0.25       # s (wall): statuses sent at least this often, frames or not


def declare_viewer(p: Parameters, what: str, port: int, max_side: int) -> None:
    """The parameters of a viewer serving ``what`` on ``port``; its priority lowered by
    ``nice``."""
    p.declare('host', '127.0.0.1', f'address {what} is served on (localhost only by default)',
              read_only=True)
    p.declare('port', port, 'its TCP port (0: any free one, logged)', lo=0, hi=65535,
              read_only=True)
    p.declare('max_fps', 10.0, 'frames sent per second at most', lo=0.5, hi=60.0,
              read_only=True)
    p.declare('max_side', max_side, 'frames are downscaled to this longer side [px]', lo=64,
              hi=4096)
    p.declare('jpeg_quality', 85, 'JPEG quality of the frames', lo=10, hi=100)
    p.declare('nice', 10, 'CPU priority below the loops\' (added to the process\' nice value '
              'at start: the loops come first when the cores are busy)', lo=0, hi=19,
              read_only=True)
    p.declare('status_topics', STATUS_TOPICS, 'latched DiagnosticStatus topics shown',
              read_only=True)
    p.declare('frames', 'auto', "the frames shown: sem/preview (the camera's binned copy for "
              'viewers, a few a second, sent after the loops have had the frame), sem/image '
              '(every frame: one more reader of each), or auto: the preview while the graph '
              'has a publisher of it, else the frames (a replayed bag)', choices=FRAME_SOURCES,
              read_only=True)
    lower_priority(p['nice'])


class Watched:
    """A subscription that exists only while someone watches (``watch(True)``)."""

    def __init__(self, node: Node, kind, topic: str, callback, qos, on_drop=None):
        self.node, self.args, self.on_drop = node, (kind, topic, callback, qos), on_drop
        self.sub = None

    def watch(self, on: bool) -> None:
        if on and self.sub is None:
            self.sub = self.node.create_subscription(*self.args)
        elif not on and self.sub is not None:
            self.node.destroy_subscription(self.sub)
            self.sub = None
            if self.on_drop is not None:
                self.on_drop()


class FrameSource:
    """The frames a viewer shows, paired with ``sem/state`` by ``sync`` (built with
    ``binned=True``): ``sem/preview`` or ``sem/image`` as ``mode`` says; in ``auto`` the
    choice is made again every second from the graph (a camera started or gone).

    Read only while someone watches (``watch(True)``: a page open, a Foxglove client on the
    image): a viewer nobody looks at subscribes to no frame and no state, so it costs the
    loops nothing but its presence in the graph (docs/dashboard.md, "Cost to the loops")."""

    PREVIEW, IMAGE = 'sem/preview', 'sem/image'

    def __init__(self, node: Node, mode: str, sync: FrameSync, log: Callable[[str], None]):
        self.node, self.mode, self.sync, self.log = node, mode, sync, log
        self.qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.topic: str | None = None
        self.sub = None
        self.state = Watched(node, JointState, 'sem/state', sync.state, self.qos)
        if mode == 'auto':
            node.create_timer(1.0, self._choose, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def on_preview(self) -> bool:
        return self.topic == self.PREVIEW

    @property
    def watching(self) -> bool:
        return self.state.sub is not None

    def watch(self, on: bool) -> None:
        """Subscribe to the frames and their state (``on``), or to neither."""
        if on == self.watching:
            return
        self.state.watch(on)
        if on:
            self._choose()
            return
        self.node.destroy_subscription(self.sub)
        self.sub = self.topic = None
        self.log('nobody watches: no frames read')

    def _wanted(self) -> str:
        if self.mode == 'preview':
            return self.PREVIEW
        if self.mode == 'image':
            return self.IMAGE
        preview = self.node.resolve_topic_name(self.PREVIEW)
        return self.PREVIEW if self.node.count_publishers(preview) > 0 else self.IMAGE

    def _choose(self) -> None:
        if not self.watching:
            return
        topic = self._wanted()
        if topic == self.topic:
            return
        if self.sub is not None:
            self.node.destroy_subscription(self.sub)
        self.sub = self.node.create_subscription(Image, topic, self.sync.image, self.qos)
        self.topic = topic
        self.log(f'showing {self.node.resolve_topic_name(topic)}')


def subscribe_statuses(node: Node, topics, on_status: Callable[[str, DiagnosticStatus],
                                                                None]) -> None:
    """Every status topic, latched (a viewer started late gets each node's last status)."""
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    for topic in topics:
        node.create_subscription(DiagnosticStatus, topic,
                                 lambda m, t=topic: on_status(t, m), latched)


def level_of(msg: DiagnosticStatus) -> str:
    raw = msg.level
    return LEVELS.get(raw[0] if isinstance(raw, bytes) else int(raw), 'stale')


class FramePacer:
    """When a viewer encodes and sends a frame (``send(frame)``), at most ``max_fps`` a second:
    a preview as it arrives (the camera wrote it after the loops had its frame, so the
    viewer's work comes when theirs is done); a frame of ``sem/image``, which the loops work
    on as it arrives, on a steady timer, the newest kept."""

    def __init__(self, node: Node, max_fps: float, source: FrameSource,
                 send: Callable[[Frame], None]):
        self.period, self.source, self.send = 1.0 / max_fps, source, send
        self.newest: Frame | None = None
        self.last = -math.inf                 # wall time of the last frame sent
        node.create_timer(self.period, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def arrived(self, frame: Frame) -> None:
        if not self.source.on_preview:
            self.newest = frame
        elif time.monotonic() - self.last >= 0.8 * self.period:   # else dropped: too soon
            self._send(frame)

    def _tick(self) -> None:
        frame, self.newest = self.newest, None
        if frame is not None:
            self._send(frame)

    def _send(self, frame: Frame) -> None:
        self.last = time.monotonic()
        self.send(frame)


class StatusSender:
    """When a viewer sends what its statuses changed (``send()``): with the next frame it
    sends, or ``STATUS_PERIOD`` after the last time when no frame comes. The nodes write
    their statuses while the loops work on a frame; the viewer's sending waits until then."""

    def __init__(self, node: Node, send: Callable[[], None]):
        self.send_all = send
        self.held = False
        self.sent = -math.inf                 # wall time of the last sending
        node.create_timer(STATUS_PERIOD, self._due, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def hold(self) -> None:
        """Something changed: it goes with the next frame (or the timer)."""
        self.held = True

    def send(self) -> None:
        self.sent, self.held = time.monotonic(), False
        self.send_all()

    def _due(self) -> None:
        if self.held and time.monotonic() - self.sent >= STATUS_PERIOD:
            self.send()
