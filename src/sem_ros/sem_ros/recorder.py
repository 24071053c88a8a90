"""``sem_record OUTPUT_DIR [TOPIC ...]``: record topics to a rosbag2 bag (MCAP storage).

With no topic named, every topic discovered is recorded, including topics that appear later,
except the cameras' ``sem/preview`` (a binned copy of ``sem/image`` for viewers, offered only
while somebody reads it: name it to record it).
Messages are stored as the CDR bytes received, stamped with the node's clock at reception (ROS
time when ``use_sim_time`` is set, like ``ros2 bag record --use-sim-time``: what comes before
the first ``/clock`` is written with its time), under the type name
and RIHS01 type-description hash their publishers announce. SIGINT or SIGTERM: the recorder
takes what is already queued, finalises the bag (metadata.yaml included) and exits 0; it does
so from the moment the bag's directory exists (a signal before, while Python still imports,
ends it without a bag). SIGKILL (or a crash): the MCAP file holds every chunk closed so far, a
chunk being closed at 1 MiB or when its first message is 0.25 s old (``sem_core.mcap``), so
at most the last ~0.4 s are lost; ``sem_bag recover`` rewrites such a bag whole, and the
reader and the player read it as it is. A bad output directory is one error line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from sem_core.bag import BagError, BagWriter, known_type
from sem_core.mcap import CHUNK_SECONDS
from sem_ros.conversions import message_type
from sem_ros.runner import install_stop_handlers

__all__ = ['Recorder', 'main']

PROGRESS_PERIOD = 5.0     # s of wall time between progress lines
DISCOVERY_PERIOD = 0.25   # s of wall time between graph scans
VIEWERS_ONLY = '/sem/preview'   # not recorded unless named (any namespace)


def rosbags_qos(profile) -> Qos:
    """rclpy QoSProfile (as discovered) to the rosbags record of it."""
    def t(duration) -> QosTime:
        sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)

    return Qos(
        history=QosHistory(int(profile.history)), depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=t(profile.deadline), lifespan=t(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=t(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class Recorder(Node):
    def __init__(self, writer: BagWriter, topics: list[str]):
        super().__init__('sem_recorder')
        self.writer = writer
        self.wanted = set(topics)
        self.record_all = not topics
        self.received = 0
        self._skipped: set[str] = set()
        self._subs = {}
        self._early: list[tuple[str, bytes]] = []
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD, self.discover, clock=wall)
        self.create_timer(PROGRESS_PERIOD, self.progress, clock=wall)
        self.create_timer(CHUNK_SECONDS / 2, lambda: writer.close_older_than(CHUNK_SECONDS),
                          clock=wall)
        self.discover()

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped:
                continue
            if not self.record_all and topic not in self.wanted:
                continue
            if self.record_all and topic.endswith(VIEWERS_ONLY):
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str]) -> None:
        msgtype = types[0]
        if len(types) > 1:
            self.get_logger().warning(f'{topic} has several types {types}; recording {msgtype}')
        try:
            cls = message_type(msgtype)
        except (ImportError, AttributeError, ValueError):
            cls = None
        if cls is None or not known_type(msgtype):
            self.get_logger().error(f'cannot record {topic}: type {msgtype} is not installed')
            self._skipped.add(topic)
            return
        infos = [i for i in self.get_publishers_info_by_topic(topic) if i.topic_type == msgtype]
        if not infos:
            return  # only subscribers so far; wait for a publisher to learn its QoS
        digest = str(infos[0].topic_type_hash) or None
        offered = [i.qos_profile for i in infos]
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        try:
            self.writer.add_topic(topic, msgtype, digest, [rosbags_qos(p) for p in offered])
        except BagError as exc:
            self.get_logger().error(f'cannot record {topic}: {exc}')
            self._skipped.add(topic)
            return
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, topic=topic: self._on_message(topic, data), qos, raw=True)
        self.get_logger().info(f'recording {topic} [{msgtype}]')

    def _on_message(self, topic: str, data: bytes) -> None:
        self.received += 1
        now = self.get_clock().now().nanoseconds
        if now == 0:              # use_sim_time, no /clock yet: held until the first one
            self._early.append((topic, data))
            return
        self.flush_early(now)
        self.writer.write(topic, now, data)

    def flush_early(self, stamp: int) -> None:
        """Write the messages received before ROS time started, stamped ``stamp``."""
        early, self._early = self._early, []
        for topic, data in early:
            self.writer.write(topic, stamp, data)

    def progress(self) -> None:
        self.get_logger().info(
            f'{self.received} messages on {len(self._subs)} topics recorded to {self.writer.path}')


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='sem_record', description=__doc__.splitlines()[0])
    parser.add_argument('output', help='new bag directory (must not exist)')
    parser.add_argument('topics', nargs='*', help='topics to record (default: all)')
    return parser.parse_args(argv)


def drain(executor, node: Recorder, quiet_s: float = 0.15, limit_s: float = 1.5) -> None:
    """Take messages already delivered to the process, until none came for ``quiet_s``."""
    t_end = time.monotonic() + limit_s
    last_count, last_change = node.received, time.monotonic()
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
        if node.received != last_count:
            last_count, last_change = node.received, time.monotonic()
        elif time.monotonic() - last_change > quiet_s:
            break


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    stop = install_stop_handlers()      # before the bag directory exists: see the docstring
    try:
        writer = BagWriter(args.output)
        writer.open()
    except BagError as exc:
        print(f'sem_record: error: {exc}', file=sys.stderr)
        return 2
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = Recorder(writer, args.topics)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
        drain(executor, node)
        if node._early:
            node.get_logger().warning(f'{len(node._early)} messages came before any /clock: '
                                      'stamped 0')
            node.flush_early(0)
    finally:
        writer.close()
        total = sum(writer.counts.values())
        node.get_logger().info(f'bag {writer.path} closed: {total} messages (of '
                               f'{node.received} received) on {len(writer.counts)} topics')
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
