"""Publisher process of the bag round-trip test.

``bag_publisher.py COUNT MANIFEST [SUBSCRIBERS]``: waits until every topic of bag_content has
SUBSCRIBERS matched subscriptions (1 by default, or ``topic=n,…``: n on that topic), sends
COUNT messages on each (interleaved, spacing from bag_content.gap_s), writes MANIFEST (JSON:
what was sent, in order) and stays up until SIGINT/SIGTERM so that reliable delivery
completes.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64

from helpers import bag_content as bc
from sem_ros.runner import install_stop_handlers


def build(topic: str, i: int):
    if topic == bc.IMAGE:
        msg = Image(height=bc.SIZE, width=bc.SIZE, encoding='mono8', step=bc.SIZE)
        msg.data = bc.image_data(i).tobytes()
        msg.header.frame_id = 'sem_image'
        msg.header.stamp.sec = i
        return msg
    if topic == bc.JOINTS:
        pos, vel = bc.joint_values(i)
        msg = JointState(name=bc.NAMES, position=pos, velocity=vel)
        msg.header.stamp.sec = i
        return msg
    return Float64(data=bc.value(i))


def main() -> int:
    count, manifest = int(sys.argv[1]), Path(sys.argv[2])
    need = dict.fromkeys(bc.TOPICS, 1)
    if len(sys.argv) > 3:
        need.update((t, int(n)) for t, n in (kv.split('=') for kv in sys.argv[3].split(',')))
    stop = install_stop_handlers()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('bag_test_publisher')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    types = {bc.IMAGE: Image, bc.JOINTS: JointState, bc.VALUE: Float64}
    pubs = {t: node.create_publisher(types[t], t, qos) for t in bc.TOPICS}
    t_end = time.monotonic() + 30
    while any(p.get_subscription_count() < need[t] for t, p in pubs.items()):
        if time.monotonic() > t_end or stop.is_set():
            print('not every subscriber matched: ' + ', '.join(
                f'{t} {p.get_subscription_count()} of {need[t]}' for t, p in pubs.items()),
                flush=True)
            return 1
        time.sleep(0.02)
    time.sleep(0.3)
    sent = []
    order = list(bc.TOPICS)
    k = 0
    next_t = time.monotonic()
    for i in range(count):
        for topic in order:
            next_t += bc.gap_s(k)
            time.sleep(max(0.0, next_t - time.monotonic()))
            pubs[topic].publish(build(topic, i))
            sent.append([topic, i])
            k += 1
    manifest.write_text(json.dumps(sent))
    print(f'sent {len(sent)} messages', flush=True)
    stop.wait(60)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
