"""Record real ROS traffic with scripts/record.sh, read it back, replay it (scripts/replay.sh)."""

from __future__ import annotations

import json
import signal
import statistics
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import bag_content as bc
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64

from sem_core.bag import BagReader, deserialize

ROOT = Path(__file__).resolve().parents[1]
COUNT = 210                      # messages per topic
TYPES = {bc.IMAGE: Image, bc.JOINTS: JointState, bc.VALUE: Float64}

pytestmark = pytest.mark.graph


def wait_file(path: Path, proc, timeout: float) -> None:
    t_end = time.monotonic() + timeout
    while not path.exists():
        assert proc.running(), f'{proc.name} exited early:\n{proc.log_text()}'
        assert time.monotonic() < t_end, f'{path.name} not written within {timeout} s'
        time.sleep(0.05)


def index_of(topic: str, msg) -> int:
    if topic == bc.VALUE:
        return round((msg.data - 0.125) / 0.25)
    return int(msg.header.stamp.sec)


def check_value(topic: str, msg, i: int) -> None:
    if topic == bc.IMAGE:
        assert (msg.height, msg.width, msg.step) == (bc.SIZE, bc.SIZE, bc.SIZE)
        assert msg.encoding == 'mono8'
        assert msg.header.frame_id == 'sem_image'
        np.testing.assert_array_equal(np.frombuffer(bytes(msg.data), np.uint8), bc.image_data(i))
    elif topic == bc.JOINTS:
        pos, vel = bc.joint_values(i)
        assert list(msg.name) == bc.NAMES
        assert list(msg.position) == pos and list(msg.velocity) == vel
    else:
        assert msg.data == bc.value(i)


def spacing_errors(bag_msgs, received):
    """Per consecutive pair of the recorded stream: (recorded gap, replayed gap) in s."""
    rx = {}
    for topic, (msgs, times) in received.items():
        for msg, t in zip(msgs, times, strict=True):
            rx[(topic, index_of(topic, msg))] = t * 1e-9
    keys = [(m.topic, idx) for m, idx in bag_msgs]
    stamps = [m.stamp_ns * 1e-9 for m, _ in bag_msgs]
    pairs = []
    for k in range(1, len(keys)):
        pairs.append((stamps[k] - stamps[k - 1], rx[keys[k]] - rx[keys[k - 1]]))
    return pairs


def test_record_read_replay(graph, tmp_path, venv_python):
    bag_dir = tmp_path / 'bag'
    manifest = tmp_path / 'sent.json'
    recorder = graph.start_script('record.sh', str(bag_dir), *bc.TOPICS, name='recorder')
    publisher = graph.processes.start(
        'publisher', [venv_python, str(ROOT / 'tests/helpers/bag_publisher.py'),
                      str(COUNT), str(manifest)])
    wait_file(manifest, publisher, timeout=90)
    recorder.signal(signal.SIGINT)
    assert recorder.wait(10) == 0, recorder.log_text()
    publisher.stop()
    assert (bag_dir / 'metadata.yaml').is_file()

    sent = json.loads(manifest.read_text())
    assert len(sent) == 3 * COUNT

    # What rclpy announces for these types, to compare with what the bag says.
    for topic, cls in TYPES.items():
        graph.probe.publisher(f'/hash_probe{topic}', cls)
    time.sleep(0.2)
    announced = {t: str(graph.probe.node.get_publishers_info_by_topic(f'/hash_probe{t}')[0]
                        .topic_type_hash) for t in TYPES}

    with BagReader(bag_dir) as reader:
        summary = {t.name: t for t in reader.topics()}
        assert set(summary) == set(bc.TOPICS)
        for topic, msgtype in bc.TOPICS.items():
            assert summary[topic].msgtype == msgtype
            assert summary[topic].count == COUNT, f'{topic}: {summary[topic].count} of {COUNT}'
        assert reader.digests() == announced
        bag_msgs = []
        last = {t: -1 for t in bc.TOPICS}
        for m in reader.messages():
            via_rosbags = deserialize(m.data, m.msgtype)
            via_rclpy = deserialize_message(m.data, TYPES[m.topic])
            i = index_of(m.topic, via_rclpy)
            assert i == last[m.topic] + 1, f'{m.topic}: message {i} after {last[m.topic]}'
            last[m.topic] = i
            check_value(m.topic, via_rosbags, i)
            check_value(m.topic, via_rclpy, i)
            bag_msgs.append((m, i))

    # Replay at rate 1 and at rate 2 (remapped, so the two streams never mix). At rate 2 only
    # the joint and value streams: a Python subscriber in this process does not keep up with
    # 84 images/s on a loaded 2-core CI machine (a CI run measured span 0.597 while the player
    # itself was at most 29 ms late), and it is the player's timing that is under test.
    results = {}
    plan = ((1.0, '', list(bc.TOPICS)), (2.0, '/rate2', [bc.JOINTS, bc.VALUE]))
    for rate, prefix, topics in plan:
        # Raw bytes while receiving (the probe keeps up with 105 images/s on 2 cores),
        # deserialised afterwards.
        inboxes = {t: graph.probe.subscribe(prefix + t, TYPES[t], raw=True) for t in topics}
        args = [str(bag_dir), '--rate', str(rate), '--wait-for-subscribers', '20']
        if prefix:
            args += ['--topics', *topics, '--remap', *[f'{t}:={prefix}{t}' for t in topics]]
        player = graph.start_script('replay.sh', *args, name=f'player_rate{rate:g}')
        for inbox in inboxes.values():
            inbox.wait_count(COUNT, timeout=60)
        assert player.wait(10) == 0, player.log_text()
        received = {}
        for topic, inbox in inboxes.items():
            msgs = [deserialize_message(m, TYPES[topic]) for m in inbox.messages]
            got = [index_of(topic, m) for m in msgs]
            assert got == list(range(COUNT)), f'{topic} replayed out of order or with losses'
            check_value(topic, msgs[0], 0)
            check_value(topic, msgs[-1], COUNT - 1)
            received[topic] = (msgs, inbox.source_ns, inbox.received_ns)
        print(player.log_text().strip().splitlines()[-1])
        chosen = [b for b in bag_msgs if b[0].topic in topics]
        results[rate] = spacing_errors(chosen, {t: (m, s) for t, (m, s, _) in received.items()})
        at_receiver = spacing_errors(chosen, {t: (m, r) for t, (m, _, r) in received.items()})
        print(f'rate {rate:g}: median gap error at the receiver '
              f'{statistics.median(abs(rx - rec / rate) for rec, rx in at_receiver) * 1e3:.2f} ms')

    # The player's schedule, from the stamps its own writer put on each message (the receiving
    # side's stamps add the probe's scheduling: under three busy loops on 2 cores the median
    # gap error was 1.3-1.8 ms at the receiver, 0.2-0.5 ms at the writer). The whole span and
    # the typical gap are judged; the share of single gaps within 10 % or 2 ms is printed only:
    # it is the operating system's scheduling of a starved player (63-68 % under those loops,
    # a loaded CI machine 39 % at the receiver), while a player that bursts or stalls shows in
    # the median or the span.
    for rate, pairs in results.items():
        span = sum(rx for _, rx in pairs) / sum(rec for rec, _ in pairs)
        errors = [abs(rx - rec / rate) for rec, rx in pairs]
        share = sum(e <= max(0.1 * rec / rate, 0.002)
                    for e, (rec, _) in zip(errors, pairs, strict=True)) / len(pairs)
        median_err = statistics.median(errors)
        print(f'rate {rate:g}: replayed span / recorded span = {span:.3f}; {share:.1%} of '
              f'{len(pairs)} gaps within 10 % or 2 ms; median |error| {median_err * 1e3:.2f} ms')
        assert abs(span - 1.0 / rate) < 0.025
        assert median_err <= 0.001


def test_record_stopped_as_soon_as_its_bag_exists(graph, tmp_path):
    """The calibration node waits for its recorder's bag directory before it stops it (a cancel
    right after acquire): from that moment a SIGINT finalises the bag and exits 0 (the bag
    holds at most what the graph's housekeeping topics carried meanwhile)."""
    bag_dir = tmp_path / 'bag'
    recorder = graph.start_script('record.sh', str(bag_dir), name='recorder')
    t_end = time.monotonic() + 60.0
    while not bag_dir.is_dir():
        assert recorder.running() and time.monotonic() < t_end, recorder.log_text()
        time.sleep(0.001)
    recorder.signal(signal.SIGINT)
    assert recorder.wait(10) == 0, recorder.log_text()
    assert (bag_dir / 'metadata.yaml').is_file()
    with BagReader(bag_dir) as reader:
        counts = {t.name: t.count for t in reader.topics()}
        assert set(counts) <= {'/rosout', '/parameter_events'}, counts
        assert sum(1 for _ in reader.messages()) == sum(counts.values())


def test_recorder_killed_keeps_what_it_wrote(graph, tmp_path, venv_python):
    """SIGKILL: one recorder in the middle of the stream, one 1.5 s after its end. The bag of
    the first holds a gap-free prefix of the stream up to about the last 0.4 s; the second
    everything; both are read as they are and made whole by `scripts/bag.sh recover`."""
    import subprocess
    early, late = tmp_path / 'early', tmp_path / 'late'
    manifest = tmp_path / 'sent.json'
    rec_early = graph.start_script('record.sh', str(early), *bc.TOPICS, name='rec_early')
    rec_late = graph.start_script('record.sh', str(late), *bc.TOPICS, name='rec_late')
    values = graph.probe.subscribe(bc.VALUE, Float64)
    # the stream starts when both recorders (and the probe, on the values) are matched: it
    # started at message 85 of /test/image once when the first subscriber was enough
    need = ','.join(f'{t}={3 if t == bc.VALUE else 2}' for t in bc.TOPICS)
    publisher = graph.processes.start(
        'publisher', [venv_python, str(ROOT / 'tests/helpers/bag_publisher.py'),
                      str(COUNT), str(manifest), need])
    values.wait(lambda m: index_of(bc.VALUE, m) >= COUNT // 2, timeout=90, what='value')
    rec_early.signal(signal.SIGKILL)
    seen_at_kill = index_of(bc.VALUE, values.last) + 1
    wait_file(manifest, publisher, timeout=90)
    time.sleep(1.5)
    rec_late.signal(signal.SIGKILL)
    assert rec_early.wait(5) == -signal.SIGKILL and rec_late.wait(5) == -signal.SIGKILL
    period = 2 * sum(bc.gap_s(k) for k in range(3)) / 2     # s between two values
    for bag_dir in (early, late):
        assert not (bag_dir / 'metadata.yaml').exists()
        with BagReader(bag_dir) as reader:
            assert reader.recovered and 'was not closed' in reader.recovered
            got = {t: [index_of(t, deserialize_message(m.data, TYPES[t]))
                       for m in reader.messages([t])] for t in bc.TOPICS}
        for topic, idx in got.items():
            assert idx == list(range(len(idx))), f'{bag_dir.name} {topic}: not a prefix'
        if bag_dir == late:
            assert all(len(idx) == COUNT for idx in got.values()), \
                {t: len(i) for t, i in got.items()}
        else:
            lost = seen_at_kill - len(got[bc.VALUE])
            print(f'recorder SIGKILLed mid-stream: {len(got[bc.VALUE])} of the {seen_at_kill} '
                  f'values published before the kill are in its bag: {lost} lost '
                  f'({lost * period:.2f} s of the stream)')
            assert len(got[bc.VALUE]) > 0 and lost * period < 1.5
        result = subprocess.run([str(ROOT / 'scripts/bag.sh'), 'recover', str(bag_dir)],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        check = subprocess.run([str(ROOT / 'scripts/bag.sh'), 'check', str(bag_dir)],
                               capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stdout
    publisher.stop()
