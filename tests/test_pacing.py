"""The paced simulation clock (sem_core.pacing), ROS-free."""

import pytest

from sem_core.pacing import PacedClock

S = 1_000_000_000


def test_free_running_without_marks():
    c = PacedClock(100 * S, 0, 4.0)
    assert c.now(0) == 100 * S
    assert c.now(2 * S) == 108 * S
    assert c.held(2 * S) == 0.0 and c.holder == ''


def test_a_late_consumer_holds_time_then_it_runs_on_without_a_jump():
    c = PacedClock(0, 0, 4.0, max_lag=2.0, max_hold=2.0)
    c.mark('/sem/state', 0, 0)
    assert c.now(S // 4) == 1 * S                    # 1 s ahead of the frame: free
    t = c.now(S)                                     # free would be 4 s: held at 0 + 2 s
    assert t == 2 * S and c.holder == '/sem/state'
    assert c.now(S + S // 2) == 2 * S                # still held: time stands still
    c.mark('/sem/state', int(1.5 * S), S + S // 2)   # the frame came: 1.5 s
    assert c.now(S + S // 2) == 2 * S                # released: on from where it stood,
    assert c.now(S + S // 2 + S // 8) == int(2.5 * S)    # at 4×, no jump
    assert c.held(2 * S) == pytest.approx(0.5, abs=1e-9)


def test_a_silent_topic_stops_holding_after_max_hold():
    c = PacedClock(0, 0, 4.0, max_lag=2.0, max_hold=2.0)
    c.mark('/visual_servo/object', 0, 0)
    assert c.now(S) == 2 * S
    assert c.now(int(1.9 * S)) == 2 * S              # still within max_hold
    t = c.now(int(2.1 * S))                          # silent for 2.1 s: released
    assert t > 2 * S and c.holder == ''
    assert c.now(int(2.6 * S)) - t == pytest.approx(2 * S, rel=1e-6)   # at 4× again


def test_the_oldest_live_mark_holds_and_slow_producers_get_three_intervals():
    c = PacedClock(0, 0, 10.0, max_lag=1.0, max_hold=5.0)
    c.mark('fast', 0, 0)
    c.mark('slow', 0, 0)
    c.mark('fast', int(0.2 * S), 0)
    c.mark('slow', 2 * S, 0)                         # a producer of 2 s frames …
    assert c.now(S) == int(1.2 * S) and c.holder == 'fast'
    c.mark('fast', 20 * S, S)
    assert c.now(2 * S) == 8 * S and c.holder == 'slow'  # … may lag by 3 of them (6 s)


def test_rate_changes_keep_time_continuous():
    c = PacedClock(0, 0, 2.0)
    assert c.now(S) == 2 * S
    c.set_rate(10.0, S)
    assert c.now(S) == 2 * S and c.now(2 * S) == 12 * S
    with pytest.raises(ValueError):
        PacedClock(0, 0, 0.0)
