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
    assert c.live(int(1.9 * S)) == ['/visual_servo/object']
    t = c.now(int(2.1 * S))                          # silent for 2.1 s: released
    assert t > 2 * S and c.holder == '' and c.live(int(2.1 * S)) == []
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


def test_header_stamp_is_read_from_the_serialised_message():
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message

    from sem_ros.clock import header_stamp_ns
    msg = PointStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_797_000_000, 123_456_789
    msg.header.frame_id = 'sem'
    assert header_stamp_ns(serialize_message(msg)) == 1_797_000_000_123_456_789
    assert header_stamp_ns(b'\x00\x01\x00\x00') is None


@pytest.mark.graph
def test_sem_clock_holds_for_a_late_topic_and_lets_go_of_a_silent_one(graph):
    """sem_clock at 10× pacing on one topic: while that topic keeps arriving with an old
    stamp, simulated time stands still (held_by names it); once it falls silent for
    max_hold, time runs on at 10× from where it stood."""
    import time

    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock

    from sem_ros.conversions import stamp_ns
    clock = graph.probe.subscribe('/clock', Clock)
    status = graph.probe.subscribe('/clock/status', DiagnosticStatus, latched=True)
    graph.start_node('sem_clock', '-p', 'real_time_factor:=10.0',
                     '-p', "pace_topics:=['/test/stamped']", '-p', 'max_lag:=1.0',
                     '-p', 'max_hold:=3.0')
    clock.wait(timeout=30, what='/clock')
    old = PointStamped()
    old.header.stamp = clock.last.clock              # the stamp stays at this time
    pub = graph.probe.publisher('/test/stamped', PointStamped)

    def sim() -> float:
        return stamp_ns(clock.last.clock) * 1e-9

    def feed(seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            pub.publish(old)
            time.sleep(0.05)
    n = len(status)
    feed(3.0)                                         # discovery within ~1 s, then held
    status.wait(lambda m: m.message == 'held', since=n, timeout=10, what='held')
    t0 = sim()
    feed(1.5)
    assert sim() - t0 < 0.05, (t0, sim())             # still while the old stamps come
    held = {kv.key: kv.value for kv in status.last.values}
    assert status.last.message == 'held' and held['held_by'] == '/test/stamped', held
    time.sleep(3.5)                                   # silent for longer than max_hold
    t1, w1 = sim(), time.monotonic()
    time.sleep(1.0)
    rate = (sim() - t1) / (time.monotonic() - w1)
    assert 7.0 < rate < 13.0, rate                    # 10× again
    assert sim() - t0 < 5.0 * 10                      # from where it stood, no jump
