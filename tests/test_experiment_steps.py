"""The experiments' shared steps that need no running graph (sem_experiments.steps)."""

from __future__ import annotations

import threading

import pytest
from sensor_msgs.msg import JointState

from sem_experiments.steps import truth_at_wd
from sem_ros.conversions import stamp_ns, to_stamp
from sem_ros.graph import Inbox, WaitTimeout

PERIOD_NS = 17_000_000


def frame(k: int, name: str, value: float) -> JointState:
    m = JointState(name=[name], position=[value])
    m.header.stamp = to_stamp(1_000_000_000 + k * PERIOD_NS)
    return m


def column(wds: list[float]) -> tuple[list[JointState], list[JointState]]:
    """/sem/state and /sim/sem_truth of frames at ``wds`` (the lens 2.5 µm below each)."""
    states = [frame(k, 'working_distance', wd) for k, wd in enumerate(wds)]
    truths = [frame(k, 'lens_wd', wd - 2.5e-6) for k, wd in enumerate(wds)]
    return states, truths


def test_the_truth_of_the_settled_frame_though_the_truth_topic_lags():
    # an autofocus run: probes, the fit's steps, the approach from below, then idle frames
    wds = [9.9e-3, 10.286e-3, 9.514e-3, 9.623e-3, 9.58e-3, 9.6e-3, 9.6e-3, 9.6e-3, 9.6e-3]
    states, truths = column(wds)
    state, truth = Inbox(), Inbox()
    for m in states:
        state._put(m, {})
    for m in truths[:3]:              # the truth subscriber is six frames behind
        truth._put(m, {})

    def late():
        for m in truths[3:]:
            truth._put(m, {})

    t = threading.Timer(0.2, late)
    t.start()
    try:
        got = truth_at_wd(state, truth, 9.6e-3, timeout=5)
    finally:
        t.join()
    # the third frame in a row at 9.6 mm (index 7), not the latest truth at hand (index 2)
    assert stamp_ns(got.header.stamp) == stamp_ns(states[7].header.stamp)
    assert got.position[0] == pytest.approx(9.6e-3 - 2.5e-6)


def test_a_working_distance_left_again_does_not_count():
    # 9.6 mm visited once mid-run, then left: only the frames after the last change count
    states, truths = column([9.6e-3, 9.6e-3, 9.7e-3, 9.6e-3, 9.6e-3, 9.6e-3])
    state, truth = Inbox(), Inbox()
    for s, t in zip(states, truths, strict=True):
        state._put(s, {})
        truth._put(t, {})
    got = truth_at_wd(state, truth, 9.6e-3, timeout=1)
    assert stamp_ns(got.header.stamp) == stamp_ns(states[5].header.stamp)


def test_no_settled_frame_is_a_timeout_that_says_so():
    states, truths = column([9.6e-3, 9.7e-3, 9.6e-3, 9.6e-3])
    state, truth = Inbox(), Inbox()
    for s, t in zip(states, truths, strict=True):
        state._put(s, {})
        truth._put(t, {})
    with pytest.raises(WaitTimeout, match=r'3 frames in a row at the working distance 9\.600000'):
        truth_at_wd(state, truth, 9.6e-3, timeout=0.3)
