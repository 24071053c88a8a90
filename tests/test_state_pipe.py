"""robot_driver_node.state_pipe: the records the driver hands its writer process (ROS-free)."""

from __future__ import annotations

import os
import select

import numpy as np
import pytest

from robot_driver_node.state_pipe import RecordReader, State, pack_state, pack_status


def test_records_come_back_whole_and_in_order():
    r, w = os.pipe()
    q, v = np.arange(6) * 1e-6, -np.arange(6) * 1e-3
    qt, pose = q + 1e-9, np.array([1e-3, 2e-3, 3e-3, 0.0, 0.0, 0.6, 0.8])
    records = [pack_state(1_700_000_000_123_456_789, q, v, qt, pose),
               pack_status('velocity', 'ok', {'refused': 3, 'positions': [0.5, -1e-6],
                                              'enabled': True, 'loop_gap': np.float64(0.005)}),
               pack_state(5, q, v)]
    for rec in records:
        assert len(rec) <= select.PIPE_BUF          # one write, whole or not at all
        os.write(w, rec)
    os.close(w)
    reader = RecordReader(r)
    first = reader.next()
    assert isinstance(first, State) and first.stamp_ns == 1_700_000_000_123_456_789
    np.testing.assert_array_equal(first.position, q)
    np.testing.assert_array_equal(first.velocity, v)
    np.testing.assert_array_equal(first.true_position, qt)
    np.testing.assert_array_equal(first.tcp_pose, pose)
    assert reader.next() == {'message': 'velocity', 'level': 'ok',
                             'values': {'refused': 3, 'positions': [0.5, -1e-6],
                                        'enabled': True, 'loop_gap': 0.005}}
    last = reader.next()
    assert last.stamp_ns == 5 and last.true_position is None and last.tcp_pose is None
    assert reader.next() is None                    # the driver closed its end
    reader.close()


def test_a_record_cut_short_ends_the_stream_and_a_foreign_one_is_an_error():
    r, w = os.pipe()
    os.write(w, pack_state(1, np.zeros(6), np.zeros(6))[:-3])
    os.close(w)
    assert RecordReader(r).next() is None
    r, w = os.pipe()
    os.write(w, b'\x07\x04\x00\x00\x00abcd')
    os.close(w)
    with pytest.raises(ValueError, match='kind 7'):
        RecordReader(r).next()


def test_a_status_too_large_for_one_record_is_refused():
    with pytest.raises(ValueError, match='does not fit'):
        pack_status('x' * 5000, 'ok', {})
