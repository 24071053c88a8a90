"""Benchmark: kinematic model calls and the driver's /joint_states stream.

    .venv/bin/python benchmarks/robot.py [--seconds 10]

Prints the time per call of FK, the TCP Jacobian and the exact position IK (Pinocchio), beside
a plain-numpy FK of the same chain measured in the same run (the ratio shows what Pinocchio
buys), then starts robot_driver_node through scripts/run_node.sh and reports the /joint_states
rate and jitter over the given time, from the stamps (ROS time) and from the reception times.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import numpy as np
from sensor_msgs.msg import JointState

from sem_core.kinematics import KinematicModel
from sem_core.paths import find_root
from sem_core.transforms import rot_x, rot_y, rot_z
from sem_ros.graph import Graph


def per_call(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def numpy_fk(model: KinematicModel, q) -> np.ndarray:
    """The same product of Khalil–Kleinfinger transforms with numpy 4×4 matrices."""
    def h(R=None, p=(0.0, 0.0, 0.0)):
        m = np.eye(4)
        if R is not None:
            m[:3, :3] = R
        m[:3, 3] = p
        return m

    M = np.eye(4)
    for j, qi in zip(model.joints, q, strict=True):
        rev = j.type == 'revolute'
        theta, r = j.theta + (qi if rev else 0.0), j.r + (0.0 if rev else qi)
        M = (M @ h(rot_y(j.beta)) @ h(rot_x(j.alpha)) @ h(p=(j.d, 0, 0)) @ h(rot_z(theta))
             @ h(p=(0, 0, r)))
    return (M @ np.r_[model.tool, 1.0])[:3]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    model = KinematicModel.load(find_root() / 'config' / 'robot_true.yaml')
    q = np.array([1e-3, -2e-3, 0.5e-3, 0.05, -0.03, 1.0])
    target = model.tcp_position(q) + 10e-6
    n = 20000
    rows = [('FK (Pinocchio)', per_call(lambda: model.tcp_position(q), n)),
            ('FK (plain numpy, same chain)', per_call(lambda: numpy_fk(model, q), n // 10)),
            ('TCP Jacobian 6×6', per_call(lambda: model.jacobian(q), n)),
            ('position IK (exact, 3×3 solve)', per_call(lambda: model.inverse_position(target, q),
                                                        n))]
    print('| call | µs per call |')
    print('|---|---|')
    for name, t in rows:
        print(f'| {name} | {t * 1e6:.1f} |')
    print(f'Pinocchio FK is {rows[1][1] / rows[0][1]:.1f}× faster than the numpy product.\n')

    with tempfile.TemporaryDirectory() as tmp, Graph(tmp) as graph:
        joints = graph.probe.subscribe('/joint_states', JointState)
        graph.start_node('robot_driver_node')
        joints.wait_count(50, timeout=30)
        n0 = len(joints)
        time.sleep(args.seconds)
        msgs = joints.messages[n0:]
        rx = np.array(joints.times[n0:])
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
    ds, dr = np.diff(stamps), np.diff(rx)
    span = stamps[-1] - stamps[0]
    print(f'| /joint_states over {args.seconds:g} s | value |')
    print('|---|---|')
    print(f'| messages | {len(msgs)} |')
    print(f'| rate from stamps | {(len(msgs) - 1) / span:.2f} Hz |')
    print(f'| stamp interval std | {ds.std() * 1e6:.2f} µs |')
    print(f'| reception interval mean / std | {dr.mean() * 1e3:.3f} / {dr.std() * 1e3:.3f} ms |')
    print(f'| reception interval 99th percentile | {np.percentile(dr, 99) * 1e3:.3f} ms |')
    lost = round(span * 200) + 1 - len(msgs)
    print(f'| stamps missing (200 Hz) | {max(lost, 0)} |')
    assert math.isfinite(span)


if __name__ == '__main__':
    main()
