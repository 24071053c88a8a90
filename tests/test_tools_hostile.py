"""Bad input for the record and replay tools: exit code 2, one clear line, no traceback."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from sem_core.bag import BagWriter

pytestmark = pytest.mark.graph          # record.sh and replay.sh start recorder and player nodes
ROOT = Path(__file__).resolve().parents[1]


def run(script: str, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(ROOT / 'scripts' / script), *args], capture_output=True,
                          text=True, timeout=timeout)


def assert_refused(result: subprocess.CompletedProcess, *words: str) -> None:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert 'Traceback' not in result.stderr + result.stdout
    for w in words:
        assert w in lines[0], lines[0]


def test_record_into_existing_directory(tmp_path):
    out = tmp_path / 'bag'
    out.mkdir()
    assert_refused(run('record.sh', str(out)), 'already exists')


def test_record_under_a_file(tmp_path):
    blocker = tmp_path / 'plain_file'
    blocker.write_text('not a directory')
    assert_refused(run('record.sh', str(blocker / 'bag')), 'not writable')


def test_record_on_read_only_filesystem():
    assert_refused(run('record.sh', '/proc/sem_no_such_dir/bag'), '/proc/sem_no_such_dir/bag')


def test_replay_missing_bag(tmp_path):
    assert_refused(run('replay.sh', str(tmp_path / 'nothing_here')), 'no bag at')


def test_replay_directory_without_metadata(tmp_path):
    (tmp_path / 'empty').mkdir()
    assert_refused(run('replay.sh', str(tmp_path / 'empty')), 'not a rosbag2 bag')


@pytest.fixture
def small_bag(tmp_path) -> Path:
    """A valid bag written with the project's writer (no ROS process needed)."""
    from sem_core.bag import message_class, serialize
    path = tmp_path / 'good'
    Float64 = message_class('std_msgs/msg/Float64')
    with BagWriter(path) as w:
        w.add_topic('/x', 'std_msgs/msg/Float64')
        for i in range(5):
            w.write('/x', 1_000_000_000 + i * 10_000_000, serialize(Float64(data=float(i)),
                                                                   'std_msgs/msg/Float64'))
    return path


def test_replay_garbage_metadata(small_bag):
    (small_bag / 'metadata.yaml').write_text(':: this is : not [ yaml')
    assert_refused(run('replay.sh', str(small_bag)), 'cannot read bag')


def test_replay_storage_cut_after_its_chunk_plays_it_and_says_so(small_bag):
    """What a killed recorder leaves (no footer): the whole chunks play, with a warning."""
    mcap = next(small_bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    result = run('replay.sh', str(small_bag), '--start-delay', '0', '--end-delay', '0.1')
    assert result.returncode == 0, result.stderr
    assert 'was not closed' in result.stderr and 'bag.sh recover' in result.stderr
    assert 'replayed 5 messages' in result.stderr


def test_replay_storage_cut_inside_its_only_chunk(small_bag):
    mcap = next(small_bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: data.index(b'/x') + 400])
    assert_refused(run('replay.sh', str(small_bag)), str(small_bag), 'no whole chunk')


def test_replay_garbage_storage(small_bag):
    mcap = next(small_bag.glob('*.mcap'))
    mcap.write_bytes(b'\x00garbage' * 100)
    assert_refused(run('replay.sh', str(small_bag)), str(small_bag))


def test_replay_bad_arguments(small_bag):
    assert_refused(run('replay.sh', str(small_bag), '--rate', '0'), '--rate')
    assert_refused(run('replay.sh', str(small_bag), '--topics', '/nope'), '/nope')
    assert_refused(run('replay.sh', str(small_bag), '--remap', 'a=b'), 'remap')


def test_good_bag_replays(small_bag, tmp_path):
    copy = tmp_path / 'copy'
    shutil.copytree(small_bag, copy)
    result = run('replay.sh', str(copy), '--start-delay', '0', '--end-delay', '0.1')
    assert result.returncode == 0, result.stderr
    assert 'replayed 5 messages' in result.stderr
