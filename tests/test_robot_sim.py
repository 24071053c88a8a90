"""The simulated robot's dynamics and the command checks, without ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.robot_sim import LIMITS, sim_robot

from robot_driver_node.backends.sim import SimRobot
from robot_driver_node.commands import (
    CommandError,
    Trajectory,
    check_positions,
    check_velocities,
)

ROOT = Path(__file__).resolve().parents[1]
NAMES = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']
DEG = math.pi / 180


def run(r: SimRobot, t0: float, t1: float, dt: float = 0.005) -> float:
    t = t0
    while t < t1 - 1e-12:
        t = min(t + dt, t1)
        r.update(t)
    return t


def test_velocity_is_reached_and_integrated():
    r = sim_robot()
    r.set_velocity(np.array([0.5e-3, 0, 0, 0, 0, 0.2]))
    run(r, 0.0, 1.0)
    assert r.v[0] == pytest.approx(0.5e-3, rel=1e-6)
    # lost to the 10 ms ramp at 50 mm/s² (v·5 ms), and at most as much again to the 5 ms lag
    assert 0.5e-3 * (1.0 - 0.010) <= r.x[0] <= 0.5e-3 * (1.0 - 0.005)


def test_stop_halts_quickly():
    r = sim_robot()
    r.set_velocity(np.array([1e-3, 0, 0, 0, 0, 0]))
    run(r, 0.0, 0.5)
    r.stop()
    run(r, 0.5, 0.55)
    assert abs(r.v[0]) < 1e-9


def test_move_reaches_target_without_overshoot():
    r = sim_robot()
    target = np.array([1e-3, -0.5e-3, 0.2e-3, 2 * DEG, -3 * DEG, 1.0])
    r.move_absolute(target)
    peak = 0.0
    t = 0.0
    for _ in range(600):
        t = run(r, t, t + 0.005)
        peak = max(peak, r.x[0])
    np.testing.assert_allclose(r.x, target, atol=1e-12)
    assert peak <= target[0] + 1e-9


def test_stroke_end_stops_the_axis():
    r = sim_robot()
    r.set_velocity(np.array([1e-3, 0, 0, 0, 0, 0]))
    run(r, 0.0, 8.0)
    assert r.x[0] == pytest.approx(6e-3) and r.v[0] == 0.0


def test_backlash_depends_on_direction():
    r = sim_robot(backlash=np.array([2e-6] * 3 + [0.0] * 3))
    r.move_absolute(np.array([100e-6, 0, 0, 0, 0, 0]))
    run(r, 0.0, 1.0)
    up = r.true_positions()[0] - r.x[0]
    r.move_absolute(np.array([-100e-6, 0, 0, 0, 0, 0]))
    run(r, 1.0, 2.0)
    r.move_absolute(np.array([100e-6, 0, 0, 0, 0, 0]))
    run(r, 2.0, 3.0)
    assert up == pytest.approx(-1e-6, abs=1e-12)
    r.move_absolute(np.array([50e-6, 0, 0, 0, 0, 0]))
    run(r, 3.0, 4.0)
    assert r.true_positions()[0] - r.x[0] == pytest.approx(1e-6, abs=1e-12)


def test_encoder_quantizes():
    r = sim_robot(encoder_noise=np.zeros(6))
    r.move_absolute(np.array([1.23456789e-4, 0, 0, 0.1234567, 0, 0]))
    run(r, 0.0, 4.0)
    q, _ = r.read()
    assert q[0] == pytest.approx(1.23457e-4, abs=1e-15)
    assert q[3] == pytest.approx(0.123457, abs=1e-12)


@pytest.mark.parametrize('values,words', [
    ([0.0] * 5, ['5 values', 'expected 6']),
    ([0.0, math.nan, 0, 0, 0, 0], ['index 1', 'j2', 'nan']),
    ([0.0, 0.0, 7e-3, 0, 0, 0], ['index 2', 'j3', '0.007', 'limit 0.006']),
    ([0.0, 0.0, 0.0, -0.2, 0, 0], ['index 3', 'j4', '-0.2', 'limit -0.1745']),
])
def test_position_checks_name_index_value_limit(values, words):
    with pytest.raises(CommandError) as err:
        check_positions(values, NAMES, LIMITS)
    for w in words:
        assert w in str(err.value)


def test_continuous_joint_has_no_stroke_but_velocity_is_limited():
    check_positions([0, 0, 0, 0, 0, 40.0], NAMES, LIMITS)
    with pytest.raises(CommandError, match=r'index 5 \(j6\) value 0.6 is beyond its limit'):
        check_velocities([0, 0, 0, 0, 0, 0.6], NAMES, LIMITS)


def test_trajectory_interpolates_and_refuses_unordered_times():
    pts = [(1.0, [1e-3, 0, 0, 0, 0, 0], [0.0] * 6), (2.0, [2e-3, 0, 0, 0, 0, 0], [0.0] * 6)]
    tr = Trajectory.from_points(10.0, NAMES, NAMES, pts, LIMITS, np.zeros(6), 10.0)
    assert tr.sample(11.0)[0][0] == pytest.approx(1e-3)
    assert tr.sample(11.5)[0][0] == pytest.approx(1.5e-3)
    assert tr.sample(12.0)[1][0] == 0.0
    reordered = Trajectory.from_points(10.0, NAMES[::-1], NAMES,
                                       [(1.0, [0, 0, 0, 0, 0, 1e-3], [])], LIMITS,
                                       np.zeros(6), 10.0)
    assert reordered.sample(11.0)[0][0] == pytest.approx(1e-3)
    with pytest.raises(CommandError, match='not after the previous point'):
        Trajectory.from_points(10.0, NAMES, NAMES, [pts[1], pts[0]], LIMITS, np.zeros(6), 10.0)
    with pytest.raises(CommandError, match='are not'):
        Trajectory.from_points(10.0, ['a'] * 6, NAMES, pts, LIMITS, np.zeros(6), 10.0)
