"""The robot driver's own reading of JointTrajectory bytes, against rclpy's, and the array
checks of a trajectory (no node is started)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from helpers.robot_sim import LIMITS
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from robot_driver_node.commands import CommandError, Trajectory
from robot_driver_node.trajectory_cdr import MalformedTrajectory, parse_joint_trajectory

NAMES = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']


def message(k: int, *, frame: str = 'base', joints: int = 6, velocities: int = 6,
            accelerations: int = 0, effort: int = 0, seed: int = 0) -> JointTrajectory:
    rng = np.random.default_rng(seed)
    msg = JointTrajectory(joint_names=[f'joint_{i}' for i in range(joints)])
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_012, 345_678
    for j in range(k):
        pt = JointTrajectoryPoint(positions=list(rng.uniform(-1, 1, joints)),
                                  velocities=list(rng.uniform(-1, 1, velocities)),
                                  accelerations=[0.5] * accelerations, effort=[0.25] * effort)
        pt.time_from_start = Duration(sec=j // 100, nanosec=(j % 100) * 10_000_000 + 7)
        msg.points.append(pt)
    return msg


def same_as_rclpy(msg: JointTrajectory) -> None:
    raw = serialize_message(msg)
    got = parse_joint_trajectory(raw)
    ref = deserialize_message(raw, JointTrajectory)
    assert got.joint_names == list(ref.joint_names)
    assert got.frame_id == ref.header.frame_id
    assert got.stamp_ns == ref.header.stamp.sec * 1_000_000_000 + ref.header.stamp.nanosec
    assert len(got.times) == len(ref.points)
    for k, pt in enumerate(ref.points):
        assert got.times[k] == pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
        assert np.array_equal(np.asarray(got.positions[k]), np.asarray(pt.positions))
        assert np.array_equal(np.asarray(got.velocities[k]), np.asarray(pt.velocities))


@pytest.mark.parametrize('shape', [
    dict(k=0), dict(k=1), dict(k=2), dict(k=3, frame=''), dict(k=7, frame='ab'),
    dict(k=6, frame='abc', velocities=0), dict(k=5, accelerations=3, effort=1),
    dict(k=4, joints=5, velocities=5, accelerations=1, effort=2), dict(k=9, joints=1,
                                                                        velocities=0),
])
def test_every_layout_reads_as_rclpy_reads_it(shape):
    """Names, frame and stamp, and points whose arrays fall on both phases of the 8-byte
    alignment (the first point's and the others' differ with some header lengths)."""
    same_as_rclpy(message(**shape))


def test_points_whose_lengths_differ_are_read_one_by_one():
    msg = message(12)
    msg.points[3].positions = [0.1] * 5
    msg.points[7].velocities = []
    same_as_rclpy(msg)
    got = parse_joint_trajectory(serialize_message(msg))
    assert isinstance(got.positions, list)


def test_the_largest_trajectory_is_read_as_arrays_in_milliseconds():
    msg = message(10_000)
    raw = serialize_message(msg)
    t0 = time.perf_counter()
    got = parse_joint_trajectory(raw)
    took = time.perf_counter() - t0
    t0 = time.perf_counter()
    deserialize_message(raw, JointTrajectory)
    rclpy_took = time.perf_counter() - t0
    print(f'10 000 points: read in {took * 1e3:.1f} ms, rclpy {rclpy_took * 1e3:.1f} ms')
    assert isinstance(got.positions, np.ndarray) and got.positions.shape == (10_000, 6)
    assert got.positions[9_999].tolist() == list(msg.points[9_999].positions)


def test_cut_or_foreign_bytes_are_refused_not_misread():
    """Every cut inside the message is refused. Its bytes: the CDR header 4, stamp 8, frame
    'abc' 4 + 4, six names 4 + 6 × (4 + 8), the point count 4, then five points of 128 (two
    counts each padded to 8 before six doubles, two empty counts, a Duration). rclpy's own
    serialization may leave slack after them (8 bytes a point here), which both readers ignore
    (and Fast CDR takes cuts up to a point short of the end)."""
    raw = serialize_message(message(5, frame='abc'))
    content = 4 + 8 + 8 + (4 + 6 * 12) + 4 + 5 * 128
    assert len(raw) >= content
    for cut in range(content):
        with pytest.raises(MalformedTrajectory):
            parse_joint_trajectory(raw[:cut])
    same_as_rclpy(message(5, frame='abc'))
    assert len(parse_joint_trajectory(raw[:content]).times) == 5
    with pytest.raises(MalformedTrajectory, match='not plain CDR'):
        parse_joint_trajectory(b'\x00\x07\x00\x00' + raw[4:])
    forged = bytearray(raw)
    at = raw.index(b'joint_5') + 8       # the name's NUL, then the point count
    at += (-(at - 4)) % 4
    forged[at:at + 4] = (2**31).to_bytes(4, 'little')
    with pytest.raises(MalformedTrajectory, match='cannot fit'):
        parse_joint_trajectory(bytes(forged))


def arrays(k: int):
    times = np.arange(1, k + 1) * 0.01
    pos = np.zeros((k, 6))
    pos[:, 0] = np.linspace(0, 1e-3, k)
    return times, pos, np.zeros((k, 0))


def test_array_checks_name_the_first_point_that_breaks_a_rule():
    times, pos, vel = arrays(10_000)
    tr = Trajectory.from_arrays(10.0, NAMES, NAMES, times, pos, vel, LIMITS, np.zeros(6), 10.0)
    assert tr.velocities is None and tr.sample(10.0 + times[-1])[0][0] == pytest.approx(1e-3)
    bad = pos.copy()
    bad[6_000, 2] = np.nan
    bad[7_000, 1] = 1.0
    with pytest.raises(CommandError, match=r'trajectory point 6000: index 2 \(j3\) value nan'):
        Trajectory.from_arrays(10.0, NAMES, NAMES, times, bad, vel, LIMITS, np.zeros(6), 10.0)
    late = times.copy()
    late[5_000] = late[4_999]
    with pytest.raises(CommandError, match=r'point 5000: time_from_start .* not after'):
        Trajectory.from_arrays(10.0, NAMES, NAMES, late, bad, vel, LIMITS, np.zeros(6), 10.0)
    fast = np.zeros((10_000, 6))
    fast[8_000, 5] = 0.6
    with pytest.raises(CommandError, match=r'point 8000: index 5 \(j6\) value 0.6 is beyond'):
        Trajectory.from_arrays(10.0, NAMES, NAMES, times, pos, fast, LIMITS, np.zeros(6), 10.0)
    turns = pos.copy()
    turns[10, 5] = 60.0                  # the continuous joint: within eight turns
    with pytest.raises(CommandError, match=r'point 10: index 5 .*eight turns'):
        Trajectory.from_arrays(10.0, NAMES, NAMES, times, turns, vel, LIMITS, np.zeros(6),
                               10.0)
    rows = [list(r) for r in pos[:5]]
    rows[3] = rows[3][:5]
    with pytest.raises(CommandError, match='trajectory point 3: 5 values, expected 6'):
        Trajectory.from_arrays(10.0, NAMES, NAMES, times[:5], rows, [[]] * 5, LIMITS,
                               np.zeros(6), 10.0)


def test_reordered_joints_and_a_start_in_the_future():
    times, pos, vel = arrays(3)
    tr = Trajectory.from_arrays(10.0, NAMES[::-1], NAMES, times, pos, vel, LIMITS,
                                np.full(6, 1e-4), 9.0)
    assert tr.times[0] == 9.0 and tr.positions[0].tolist() == [1e-4] * 6
    assert tr.positions[-1][5] == pytest.approx(1e-3) and tr.positions[-1][0] == 0.0
