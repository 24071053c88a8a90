"""``sem_replay BAG [--rate R] [--clock] [--topics ...] [--remap /from:=/to ...]``.

Publishes a bag's messages with their recorded spacing divided by R. With ``--clock`` it also
publishes ``/clock`` from the bag's time (at ``--clock-rate`` Hz and right before every
message), so that nodes run with ``use_sim_time`` live in the recording's time. A missing or
damaged bag, or a bad argument, is one error line and exit code 2.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from sem_core.bag import BagError, BagReader
from sem_ros.conversions import message_type, to_stamp
from sem_ros.runner import install_stop_handlers

__all__ = ['main']


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='sem_replay', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='rosbag2 directory')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (>0)')
    parser.add_argument('--clock', action='store_true', help='publish /clock from bag time')
    parser.add_argument('--clock-rate', type=float, default=100.0, help='/clock rate [Hz]')
    parser.add_argument('--topics', nargs='+', default=None, help='only these topics')
    parser.epilog = '--remap /FROM:=/TO ...  publish topic FROM under the name TO'
    parser.add_argument('--start-delay', type=float, default=1.0,
                        help='wall seconds between creating publishers and the first message '
                             '(lets subscribers discover them)')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='TIMEOUT',
                        help='before playing, wait up to TIMEOUT s until every played topic '
                             'has a matched subscription')
    parser.add_argument('--preload-mb', type=float, default=512.0,
                        help='read bags up to this size into memory before playing')
    parser.add_argument('--end-delay', type=float, default=5.0,
                        help='wall seconds to wait at most, after the last message, for '
                             'subscribers to acknowledge it')
    return parser.parse_args(argv)


class ArgumentError(Exception):
    pass


def split_remaps(argv: list[str]) -> tuple[list[str], list[str]]:
    """Take ``--remap FROM:=TO ...`` out of ``argv`` (rcl would read FROM:=TO as its own).

    Returns the remaining arguments and the remap rules, checked.
    """
    rest, rules, taking = [], [], False
    for arg in argv:
        if arg == '--remap':
            taking = True
            continue
        if taking and not arg.startswith('-'):
            rules.append(arg)
            continue
        taking = False
        rest.append(arg)
    for rule in rules:
        src, sep, dst = rule.partition(':=')
        if not sep or not src.startswith('/') or not dst.startswith('/'):
            raise ArgumentError(f'bad remap {rule!r}; expected /FROM:=/TO')
    return rest, rules


def wait_for_subscribers(pubs: dict, timeout: float, stop) -> list[str]:
    """Wait until every publisher has a matched subscription; returns those that have none."""
    t_end = time.monotonic() + timeout
    unmatched = list(pubs)
    while unmatched and not stop.is_set() and time.monotonic() < t_end:
        time.sleep(0.01)
        unmatched = [n for n, p in pubs.items() if p.get_subscription_count() == 0]
    return unmatched


def qos_for(bag_qos) -> QoSProfile:
    latched = bool(bag_qos) and all(q.durability.name == 'TRANSIENT_LOCAL' for q in bag_qos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    try:
        argv, rules = split_remaps(argv)
    except ArgumentError as exc:
        print(f'sem_replay: error: {exc}', file=sys.stderr)
        return 2
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        if not (args.rate > 0) or not (args.clock_rate > 0):
            raise ArgumentError('--rate and --clock-rate must be positive')
        reader = BagReader(args.bag)
        if reader.recovered:
            print(f'sem_replay: warning: {reader.recovered}; `scripts/bag.sh recover '
                  f'{args.bag}` rewrites it whole', file=sys.stderr)
        topics = {t.name: t for t in reader.topics()}
        selected = list(topics) if args.topics is None else args.topics
        missing = [t for t in selected if t not in topics]
        if missing:
            raise ArgumentError(f'topics not in {args.bag}: {", ".join(missing)}')
        classes = {}
        for name in selected:
            try:
                classes[name] = message_type(topics[name].msgtype)
            except (ImportError, AttributeError, ValueError):
                raise ArgumentError(f'type {topics[name].msgtype} of {name} is not installed') \
                    from None
    except (BagError, ArgumentError) as exc:
        print(f'sem_replay: error: {exc}', file=sys.stderr)
        return 2

    stop = install_stop_handlers()
    # Remaps are applied by rcl itself, like ros2 bag play --remap.
    ros_args = [*argv, '--ros-args', *[x for r in rules for x in ('-r', r)]]
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('sem_player')
    log = node.get_logger()
    bag_qos = reader.offered_qos()
    pubs = {name: node.create_publisher(classes[name], name, qos_for(bag_qos.get(name)))
            for name in selected}
    clock_pub = node.create_publisher(ClockMsg, '/clock', 10) if args.clock else None
    sent = 0
    late = 0.0
    try:
        t_bag0 = reader.start_ns
        if clock_pub is not None:
            clock_pub.publish(ClockMsg(clock=to_stamp(t_bag0)))
        stop.wait(args.start_delay)
        if args.wait_for_subscribers > 0:
            unmatched = wait_for_subscribers(pubs, args.wait_for_subscribers, stop)
            if unmatched:
                log.warning(f'no subscriber after {args.wait_for_subscribers} s on: '
                            f'{", ".join(unmatched)}; playing anyway')
        # A bag up to --preload-mb is read into memory first, so that loading storage chunks
        # (milliseconds each) never delays a message; a larger one is streamed, its first
        # message read before the clock starts.
        size_mb = sum(f.stat().st_size for f in Path(args.bag).glob('*')) / 1e6
        stream = reader.messages(selected)
        if size_mb <= args.preload_mb:
            stream = iter(list(stream))
        first = next(stream, None)
        t_wall0 = time.monotonic()
        clock_period = 1.0 / args.clock_rate
        next_clock = t_wall0
        log.info(f'playing {reader.path}: {len(selected)} topics at rate {args.rate}')
        for msg in itertools.chain([first] if first is not None else [], stream):
            target = t_wall0 + (msg.stamp_ns - t_bag0) * 1e-9 / args.rate
            while not stop.is_set():
                now = time.monotonic()
                if clock_pub is not None and next_clock <= min(now, target):
                    bag_now = t_bag0 + int((next_clock - t_wall0) * args.rate * 1e9)
                    clock_pub.publish(ClockMsg(clock=to_stamp(bag_now)))
                    next_clock += clock_period
                    continue
                wake = target if clock_pub is None else min(target, next_clock)
                if now >= target:
                    break
                time.sleep(max(0.0, wake - now))
            if stop.is_set():
                break
            if clock_pub is not None:
                clock_pub.publish(ClockMsg(clock=to_stamp(msg.stamp_ns)))
            pubs[msg.topic].publish(msg.data)
            behind = time.monotonic() - target
            if sent == 0 and behind > 0.0:
                # The schedule starts when the first message is out: a slow first publish
                # (the transport's first use, on a loaded machine) would otherwise shorten
                # the gaps after it until the player caught up (a CI run replayed a bag's
                # span 2.7 % short).
                t_wall0 += behind
                next_clock += behind
            else:
                late = max(late, behind)
            sent += 1
        # Reliable delivery: stay until every subscriber acknowledged what was sent.
        for name, pub in pubs.items():
            if not pub.wait_for_all_acked(Duration(seconds=args.end_delay)):
                log.warning(f'{name}: not every subscriber acknowledged within '
                            f'{args.end_delay} s')
        log.info(f'replayed {sent} messages, at most {late * 1e3:.1f} ms late')
    except BagError as exc:
        print(f'sem_replay: error: {exc}', file=sys.stderr)
        return 2
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
