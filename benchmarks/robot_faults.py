"""Benchmark: robot_driver_node under faults — watchdog stop, coast, floods, the stop service.

    .venv/bin/python benchmarks/robot_faults.py [--trials 6]
    .venv/bin/python benchmarks/robot_faults.py --joiners 10
    .venv/bin/python benchmarks/robot_faults.py --driver-transport loopback_udp


Starts robot_driver_node (the shipped configuration) through scripts/run_node.sh and measures,
from the simulator's truth (/sim/joint_states, /sim/tcp_pose, stamped in system time):

- the watchdog: every axis at its velocity limit under 20 Hz commands, then silence; the time
  from the last command to the standstill of every true axis, and the distance the true TCP
  travelled meanwhile (the coast); quiet, and with two CPU-burning processes beside it;
- /joint_states gaps while 1 000 valid velocity commands a second arrive (3 s), and while
  trajectories of 10 000 points arrive back to back (the largest accepted);
- how long /robot/stop takes to answer, quiet and during both floods;
- the control loop's own pace during each flood: the largest wall gap between two control
  ticks (``loop_gap`` of /robot/status) and the states the writer process could not take
  (``states_dropped``).

Each figure is printed with the quiet run of the same process as its baseline.

``--joiners N`` measures only what a new participant's arrival does: N times in a row a process
that starts an rclpy node with a publisher on an unrelated topic, sends nothing and leaves
after 3 s; the largest /joint_states gap (reception stamps) while it is there, against 3 s
with no new process before each.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sem_experiments.steps import values
from sem_ros.conversions import stamp_ns, to_stamp
from sem_ros.graph import Graph

VEL = '/velocity_controller/commands'
TRAJ = '/joint_trajectory_controller/joint_trajectory'
LIMITS = np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.5])     # config/robot_driver_node.yaml


def burn(stop) -> None:
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def t_of(msg) -> float:
    return stamp_ns(msg.header.stamp) * 1e-9


def watchdog_trial(graph: Graph, true, tcp, sign: float) -> tuple[float, float]:
    pub = graph.probe.publisher(VEL, Float64MultiArray)
    cmd = Float64MultiArray(data=list(sign * LIMITS))
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        pub.publish(cmd)
        t_last = time.time()
        time.sleep(0.05)
    time.sleep(1.0)
    msgs = [m for m in true.messages if t_of(m) > t_last - 0.1]
    q = np.array([m.position for m in msgs])
    moving = np.any(np.abs(np.diff(q, axis=0)) > 1e-12, axis=1)
    last_move = int(np.nonzero(moving)[0][-1]) + 1 if moving.any() else 0
    t_still = t_of(msgs[last_move])
    poses = {round(t_of(m), 4): m.pose.position for m in tcp.messages if t_of(m) > t_last - 0.1}

    def at(t):
        key = min(poses, key=lambda k: abs(k - t))
        p = poses[key]
        return np.array([p.x, p.y, p.z])
    return t_still - t_last, float(np.linalg.norm(at(t_still) - at(t_last)))


def stop_latency(graph: Graph) -> float:
    t0 = time.monotonic()
    graph.probe.call('/robot/stop', Trigger, timeout=10)
    return time.monotonic() - t0


def gaps(joints, n0: int, stamps: str = 'received_ns') -> float:
    """The largest gap between /joint_states receptions by the middleware (their header
    stamps never show a stall: the driver catches up on every missed period, each with its
    own stamp; the probe's callback times would add the measuring process' own pauses).
    ``stamps='source_ns'``: between the writes of the driver's writer process (its publish
    calls; with Fast DDS's asynchronous publication the sending comes after, in Fast DDS'
    thread)."""
    t = np.asarray(getattr(joints, stamps)[n0:]) * 1e-9
    return float(max(np.diff(t))) if len(t) > 1 else float('nan')


def loop_pace(status, n0: int) -> tuple[float, int]:
    """The largest ``loop_gap`` [s] of the /robot/status messages from index ``n0`` on, and
    how many states the writer could not take meanwhile (``states_dropped`` is a total)."""
    paced = [v for v in map(values, status.messages[n0:]) if 'loop_gap' in v]
    if not paced:
        return float('nan'), -1
    dropped = [int(v.get('states_dropped', 0)) for v in paced]
    return max(float(v['loop_gap']) for v in paced), dropped[-1] - dropped[0]


def flood(kind: str, seconds: float) -> None:
    """The flood, in a process of its own (building 10 000-point messages in the measuring
    process would delay its own service client, not the robot)."""
    import rclpy
    rclpy.init()
    node = rclpy.create_node('flood')
    if kind == 'velocity':
        pub = node.create_publisher(Float64MultiArray, VEL, 10)
    else:
        pub = node.create_publisher(JointTrajectory, TRAJ, 10)
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    sent = 0
    t_next = time.monotonic()
    t_end = t_next + seconds
    msg = Float64MultiArray(data=[0.0] * 6)
    while time.monotonic() < t_end:
        if kind == 'trajectory':
            msg = JointTrajectory(joint_names=['j1', 'j2', 'j3', 'j4', 'j5', 'j6'])
            msg.header.stamp = to_stamp(int((time.time() + 0.5) * 1e9))
            msg.points = [JointTrajectoryPoint(positions=[0.0] * 6,
                                               time_from_start=Duration(sec=1, nanosec=k * 10_000))
                          for k in range(10_000)]
        pub.publish(msg)
        sent += 1
        t_next += 1e-3 if kind == 'velocity' else 0.2
        time.sleep(max(0.0, t_next - time.monotonic()))
    print(f'sent {sent}', flush=True)
    time.sleep(0.5)
    rclpy.shutdown()


def join(seconds: float) -> None:
    """A participant that only arrives and leaves (--joiners)."""
    import rclpy
    rclpy.init()
    node = rclpy.create_node('joiner')
    node.create_publisher(Float64MultiArray, '/robot_faults/unrelated', 10)
    time.sleep(seconds)
    rclpy.shutdown()


def listen(seconds: float, out: str) -> None:
    """A second reader of /joint_states in a process of its own (plain rclpy, one
    subscription, nothing else to do): its middleware reception stamps, to tell a pause of the
    delivery from one of the measuring process (whose probe has many subscriptions)."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node('listener')
    got: list[tuple[int, int]] = []
    node.create_subscription(
        JointState, '/joint_states',
        lambda msg, info: got.append((int(info.get('received_timestamp', 0)),
                                      int(info.get('source_timestamp', 0)))),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    Path(out).write_text(json.dumps(got))
    rclpy.shutdown()


def listener_gap(heard: list, window: tuple[int, int]) -> float:
    """The largest gap between the listener's receptions (``heard``: its (received, written)
    stamps) of the messages written in ``window`` (system time, ns)."""
    got = [r for r, w in heard if window[0] <= w <= window[1]]
    return float(max(np.diff(np.array(got) * 1e-9))) if len(got) > 1 else float('nan')


def joiners(graph: Graph, joints, rounds: int) -> None:
    print('| round | largest /joint_states gap, 3 s alone | while a new participant is there '
          '| the same between the driver\'s writes |')
    print('|---|---|---|---|')
    paused = written = 0
    for k in range(rounds):
        n0 = len(joints)
        time.sleep(3.0)
        alone = gaps(joints, n0)
        n1 = len(joints)
        proc = graph.processes.start(f'joiner_{k}', [sys.executable, __file__, '--join', '3'])
        proc.wait(30)
        time.sleep(0.5)
        joined = gaps(joints, n1)
        writes = gaps(joints, n1, 'source_ns')
        paused += joined > 0.1
        written += writes > 0.1
        print(f'| {k + 1} | {alone * 1e3:.1f} ms | {joined * 1e3:.1f} ms | {writes * 1e3:.1f} ms |')
    print(f'\n{paused} of {rounds} arrivals paused /joint_states for more than 0.1 s '
          f'(receptions), {written} of {rounds} the driver\'s writes '
          f'(RMW_FASTRTPS_PUBLICATION_MODE of the driver: '
          f'{os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS (its default)")})')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=6)
    parser.add_argument('--flood', nargs=2, metavar=('KIND', 'SECONDS'), help=argparse.SUPPRESS)
    parser.add_argument('--join', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--listen', nargs=2, metavar=('SECONDS', 'OUT'), help=argparse.SUPPRESS)
    parser.add_argument('--driver-transport', choices=('default', 'loopback_udp'),
                        default='default', help='the driver\'s DDS transports: the graph\'s '
                        '(LOCALHOST: shared memory and UDP), or UDP on 127.0.0.1 only '
                        '(benchmarks/fastdds_udp_loopback.xml)')
    parser.add_argument('--joiners', type=int, metavar='N',
                        help='only the pauses that N arrivals of a new participant cause')
    args = parser.parse_args()
    if args.flood:
        flood(args.flood[0], float(args.flood[1]))
        return
    if args.join:
        join(args.join)
        return
    if args.listen:
        listen(float(args.listen[0]), args.listen[1])
        return
    with tempfile.TemporaryDirectory() as tmp, Graph(tmp) as graph:
        joints = graph.probe.subscribe('/joint_states', JointState)
        true = graph.probe.subscribe('/sim/joint_states', JointState)
        tcp = graph.probe.subscribe('/sim/tcp_pose', PoseStamped)
        status = graph.probe.subscribe('/robot/status', DiagnosticStatus)
        graph.probe.publisher(VEL, Float64MultiArray)
        graph.probe.publisher(TRAJ, JointTrajectory)
        env = {} if args.driver_transport == 'default' else {
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
            'FASTRTPS_DEFAULT_PROFILES_FILE': str(Path(__file__).with_name(
                'fastdds_udp_loopback.xml'))}
        graph.start_node('robot_driver_node', env=env)
        joints.wait_count(50, timeout=30)
        print(f'driver\'s transports: {args.driver_transport} ' + (
            '(shared memory and UDP)' if not env else '(UDP on 127.0.0.1 only)'))
        if args.joiners:
            joiners(graph, joints, args.joiners)
            return
        graph.probe.wait_for_subscriber(VEL)
        graph.probe.wait_for_subscriber(TRAJ)
        results = {}
        for load in ('quiet', 'two CPU burners'):
            stop = multiprocessing.Event()
            burners = [multiprocessing.Process(target=burn, args=(stop,)) for _ in range(2)] \
                if load != 'quiet' else []
            for b in burners:
                b.start()
            try:
                runs = [watchdog_trial(graph, true, tcp, 1.0 if k % 2 == 0 else -1.0)
                        for k in range(args.trials)]
                latency = [stop_latency(graph) for _ in range(5)]
            finally:
                stop.set()
                for b in burners:
                    b.join()
            results[load] = (runs, latency)
        print('| watchdog, every axis at its limit then silence | stop after last command '
              '(median / max) | TCP coast (median / max) | /robot/stop answered (median) |')
        print('|---|---|---|---|')
        base = statistics.median(r[0] for r in results['quiet'][0])
        for load, (runs, latency) in results.items():
            t = [r[0] for r in runs]
            d = [r[1] for r in runs]
            print(f'| {load} ({len(runs)} trials) | {statistics.median(t) * 1e3:.0f} / '
                  f'{max(t) * 1e3:.0f} ms ({statistics.median(t) / base:.2f}× quiet) | '
                  f'{statistics.median(d) * 1e6:.0f} / {max(d) * 1e6:.0f} µm | '
                  f'{statistics.median(latency) * 1e3:.1f} ms |')
        print()
        heard = Path(tmp) / 'listener.json'
        listener = graph.processes.start('listener', [sys.executable, __file__, '--listen',
                                                      '22', str(heard)])
        time.sleep(3.0)                      # the listener matched
        windows = []
        n0, s0 = len(joints), len(status)
        time.sleep(3.0)
        quiet_gap = gaps(joints, n0)
        quiet_written = gaps(joints, n0, 'source_ns')
        windows.append((joints.source_ns[n0], joints.source_ns[-1]))
        rows = []
        quiet_lat = results['quiet'][1]
        rows.append(('none, 3 s', '0', quiet_gap, quiet_written, quiet_lat,
                     loop_pace(status, s0)))
        for kind, seconds in (('velocity', 3.0), ('trajectory', 3.0)):
            n0, s0 = len(joints), len(status)
            proc = graph.processes.start(f'flood_{kind}', [sys.executable, __file__, '--flood',
                                                           kind, str(seconds)])
            time.sleep(1.0)
            lat = []
            while proc.running() and len(lat) < 12:
                lat.append(stop_latency(graph))
                time.sleep(0.13)
            proc.wait(30)
            sent = proc.log_text().strip().splitlines()[-1]
            what = ('1 kHz valid velocity commands, 3 s' if kind == 'velocity'
                    else 'trajectories of 10 000 points, 5/s for 3 s')
            rows.append((what, sent, gaps(joints, n0), gaps(joints, n0, 'source_ns'), lat,
                         loop_pace(status, s0)))
            windows.append((joints.source_ns[n0], joints.source_ns[-1]))
        listener.wait(40)
        received_by = json.loads(heard.read_text()) if heard.exists() else []
        print('| flood | sent | largest /joint_states gap (reception) | the same between the '
              'writer\'s writes | at a second reader | /robot/stop answered (median / max) '
              '| control loop: largest gap between ticks | states dropped |')
        print('|---|---|---|---|---|---|---|---|')
        for (what, sent, received, written, lat, (tick, dropped)), window in zip(
                rows, windows, strict=True):
            other = listener_gap(received_by, window) if received_by else float('nan')
            print(f'| {what} | {sent} | {received * 1e3:.1f} ms '
                  f'({received / quiet_gap:.1f}× quiet) | {written * 1e3:.1f} ms | '
                  f'{other * 1e3:.1f} ms | '
                  f'{statistics.median(lat) * 1e3:.1f} / {max(lat) * 1e3:.1f} ms | '
                  f'{tick * 1e3:.1f} ms | {dropped} |')


if __name__ == '__main__':
    main()
