"""The robot driver's writer process: publishes the states and status the driver hands it.

Started by ``robot_driver_node`` (``state_pipe.StateWriterProcess``), never by hand: it reads
records from the pipe it was given and publishes ``joint_states``, the simulator's truth
(``sim/joint_states``, ``sim/tcp_pose``) and ``robot/status`` under the names the driver
resolved (its namespace and remappings). Its node is ``<driver>_writer``; the status keeps the
driver's name. It ignores SIGINT and SIGTERM: it ends when the pipe does, after publishing
what the pipe still held (the driver stopped, or died).
"""

from __future__ import annotations

import argparse
import signal
import sys

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from robot_driver_node.state_pipe import RecordReader, State
from sem_ros.conversions import to_stamp
from sem_ros.status import StatusPublisher


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='robot_driver_node.writer', description=__doc__)
    p.add_argument('--fd', type=int, required=True, help='read end of the driver\'s pipe')
    p.add_argument('--status-name', required=True, help='the driver\'s node name')
    p.add_argument('--hardware-id', default='')
    p.add_argument('--joints', required=True, help='joint names, comma-separated')
    p.add_argument('--joint-states', required=True)
    p.add_argument('--status', required=True)
    p.add_argument('--true-joint-states')
    p.add_argument('--tcp-pose')
    p.add_argument('--frame', default='robot_base')
    return p.parse_args(argv)


# History of the state topics: after the writer was held (a write waiting in the middleware),
# it publishes the states that waited in the pipe in one burst; with a history of 50 the
# asynchronous sending dropped some of a 2-s backlog (an 80 ms hole at a reader)
HISTORY = 2000


class Writer:
    def __init__(self, node, args: argparse.Namespace):
        self.names = args.joints.split(',')
        self.frame = args.frame
        self.joints = node.create_publisher(JointState, args.joint_states, HISTORY)
        self.true = self.tcp = None
        if args.true_joint_states and args.tcp_pose:
            self.true = node.create_publisher(JointState, args.true_joint_states, HISTORY)
            self.tcp = node.create_publisher(PoseStamped, args.tcp_pose, HISTORY)
        self.status = StatusPublisher(node, args.status, hardware_id=args.hardware_id,
                                      name=args.status_name)

    def write(self, record: State | dict) -> None:
        if isinstance(record, dict):
            self.status.publish(record['message'], record['level'], **record['values'])
            return
        stamp = to_stamp(record.stamp_ns)
        msg = JointState(name=self.names, position=record.position.tolist(),
                         velocity=record.velocity.tolist())
        msg.header.stamp = stamp
        self.joints.publish(msg)
        if self.true is None or record.true_position is None or record.tcp_pose is None:
            return
        true = JointState(name=self.names, position=record.true_position.tolist())
        true.header.stamp = stamp
        self.true.publish(true)
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self.frame
        x, y, z, qx, qy, qz, qw = record.tcp_pose.tolist()
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self.tcp.publish(pose)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    args = parse(argv[:len(argv) - len(ros_args)])
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    reader = RecordReader(args.fd)
    rclpy.init(args=['robot_driver_node.writer', *ros_args],
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('robot_driver_node_writer', start_parameter_services=False)
    try:
        writer = Writer(node, args)
        while True:
            try:
                record = reader.next()
            except ValueError as exc:            # not a record of this driver: say so, end
                node.get_logger().error(f'unreadable record from the driver: {exc}')
                return 1
            if record is None:
                return 0
            writer.write(record)
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())   # RMW_FASTRTPS_PUBLICATION_MODE: the driver's (ASYNCHRONOUS), inherited
