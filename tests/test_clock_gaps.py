"""robot_driver_node.clock_gaps: a stall of the driver is caught up, a jump of the clock is
skipped, also when the /clock backlog after a stall comes in several messages."""

from __future__ import annotations

from robot_driver_node.clock_gaps import ClockGaps


def _running(gaps: ClockGaps, until: float, start: float = 0.0) -> float:
    """Ticks every 5 ms of wall time, ROS time moving at each; the last tick's wall time."""
    wall = start
    while wall < until:
        gaps.tick(wall)
        gaps.moved(wall)
        wall += 0.005
    return wall


def test_a_stall_whose_clock_backlog_comes_in_two_messages_is_caught_up():
    gaps = ClockGaps(jump=10.0, max_rate=2000.0)
    wall = _running(gaps, 1.0)
    wall += 1.5                      # SIGSTOP for 1.5 s at factor 10
    gaps.tick(wall)                  # the timer wakes first: ROS time has not moved yet
    wall += 0.005
    gaps.tick(wall)                  # an old /clock taken: ROS time moved a little
    gaps.moved(wall)
    wall += 0.001
    gaps.tick(wall)                  # the newest /clock, 15 s on, 1 ms later
    assert gaps.wall_since(wall) > 1.4
    assert not gaps.is_jump(15.0, wall)


def test_a_jump_without_a_stall_is_a_jump():
    gaps = ClockGaps(jump=10.0, max_rate=2000.0)
    wall = _running(gaps, 1.0)
    gaps.tick(wall)
    assert gaps.is_jump(15.0, wall)             # 15 s in 5 ms: faster than any clock
    assert gaps.is_jump(-20.0, wall)            # backwards
    assert not gaps.is_jump(0.005, wall) and not gaps.is_jump(9.0, wall)
    # a stall long ago does not excuse a jump now
    wall += 1.5
    gaps.tick(wall)
    wall = _running(gaps, wall + 1.2, wall)
    gaps.tick(wall)
    assert gaps.is_jump(15.0, wall)
