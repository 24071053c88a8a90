"""Bags that did not end or were damaged: what is read, what is refused, what recover rebuilds.

No ROS process: bags are written with the project's writer (the recorder's storage) and cut,
flipped and padded with random bytes as a killed recorder, a bad disk or a bad copy would.
The SIGKILLed recorder itself is in test_bag_round_trip.py.
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from sem_core.bag import BagError, BagReader, BagWriter, deserialize, message_class, serialize
from sem_core.mcap import McapScan

ROOT = Path(__file__).resolve().parents[1]
IMAGE = 'sensor_msgs/msg/Image'
VALUE = 'std_msgs/msg/Float64'
N = 300                   # values; an image every 10th of them (48 KB each)


def image(i: int) -> bytes:
    Image = message_class(IMAGE)
    msg = Image(header=message_class('std_msgs/msg/Header')(
        stamp=message_class('builtin_interfaces/msg/Time')(sec=i, nanosec=0), frame_id='sem'),
        height=192, width=256, encoding='mono8', is_bigendian=0, step=256,
        data=__import__('numpy').full(192 * 256, i % 251, dtype='uint8'))
    return serialize(msg, IMAGE)


def value(i: int) -> bytes:
    return serialize(message_class(VALUE)(data=float(i)), VALUE)


def write_bag(path: Path, *, close: bool = True, chunk_bytes: int = 200_000) -> BagWriter:
    w = BagWriter(path)
    w.open()
    w._writer.storage.chunk_bytes = chunk_bytes
    w.add_topic('/v', VALUE)
    w.add_topic('/img', IMAGE)
    for i in range(N):
        t = 1_000_000_000 + i * 10_000_000
        w.write('/v', t, value(i))
        if i % 10 == 0:
            w.write('/img', t, image(i // 10))
    if close:
        w.close()
    return w


def values_in(reader: BagReader) -> list[int]:
    return [int(deserialize(m.data, VALUE).data) for m in reader.messages(['/v'])]


def sem_bag(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(ROOT / 'scripts/bag.sh'), *map(str, args)], capture_output=True,
                          text=True, timeout=60)


@pytest.fixture
def bag(tmp_path) -> Path:
    path = tmp_path / 'bag'
    write_bag(path)
    return path


def mcap(path: Path) -> Path:
    return next(path.glob('*.mcap'))


def test_closed_bag_is_read_by_rosbags_and_every_chunk_has_a_crc(bag):
    with Reader(bag) as r:
        assert r.message_count == N + N // 10
    scan = McapScan.read(mcap(bag))
    assert scan.ended and not scan.problems
    assert len(scan.chunks) > 5 and all(c.verified for c in scan.chunks)
    with BagReader(bag) as reader:
        assert reader.recovered is None
        assert values_in(reader) == list(range(N))


def test_an_open_writer_leaves_a_readable_file_up_to_its_last_chunk(tmp_path):
    """What a SIGKILL leaves: the writer is never closed; the file is read as it is on disk."""
    w = write_bag(tmp_path / 'bag', close=False)
    w._writer.storage.close_older_than(0.0)        # the recorder's timer, its time bound hit
    reader = BagReader(tmp_path / 'bag')           # no metadata.yaml, no footer
    assert reader.recovered and 'was not closed' in reader.recovered
    assert values_in(reader) == list(range(N))
    counts = {t.name: t.count for t in reader.topics()}
    assert counts == {'/v': N, '/img': N // 10}
    assert reader.digests()['/v'].startswith('RIHS01_')


@pytest.mark.parametrize('seed', range(6))
def test_a_cut_file_gives_the_whole_chunks_before_the_cut(bag, tmp_path, seed):
    data = mcap(bag).read_bytes()
    cut = random.Random(seed).randrange(2000, len(data) - 2000)
    copy = tmp_path / 'cut'
    copy.mkdir()
    (copy / 'cut.mcap').write_bytes(data[:cut])
    full = McapScan.read(mcap(bag))
    expected = sum(c.counts.get(1, 0) for c in full.chunks if c.offset + c.size <= cut)
    try:
        reader = BagReader(copy)
    except BagError as exc:                       # the cut fell inside the first chunk
        assert expected == 0 and 'holds no whole chunk' in str(exc)
        return
    got = values_in(reader)
    assert got == list(range(len(got))) and len(got) == expected
    assert 'bytes from byte' in reader.recovered


def test_a_flipped_byte_in_an_image_is_refused_and_recover_drops_its_chunk(bag):
    data = bytearray(mcap(bag).read_bytes())
    at = data.index(bytes([13 % 251]) * 5000) + 2500       # inside image 13's pixels
    data[at] ^= 0xFF
    data[at + 1] ^= 0x0F
    mcap(bag).write_bytes(bytes(data))
    with pytest.raises(BagError, match='damaged'), BagReader(bag) as reader:
        for _ in reader.messages():
            pass
    result = sem_bag('check', bag)
    assert result.returncode == 1 and 'CRC mismatch' in result.stdout, result.stdout
    result = sem_bag('recover', bag)
    assert result.returncode == 0, result.stderr
    assert 'CRC mismatch' in result.stdout and 'bag.orig' in result.stdout
    assert sem_bag('check', bag).returncode == 0
    with BagReader(bag) as reader:
        got = values_in(reader)
    assert 0 < N - len(got) < N / 3                 # one chunk's values are gone, no more
    assert got == sorted(got)
    assert (bag.parent / 'bag.orig' / 'metadata.yaml').is_file()   # the original is kept


def test_random_bytes_inserted_are_refused_and_recover_keeps_the_chunks_after_them(bag):
    data = mcap(bag).read_bytes()
    full = McapScan.read(mcap(bag))
    third = full.chunks[len(full.chunks) // 2].offset + 100       # inside a chunk in the middle
    junk = random.Random(4).randbytes(4096)
    mcap(bag).write_bytes(data[:third] + junk + data[third:])
    with pytest.raises(BagError), BagReader(bag) as reader:
        for _ in reader.messages():
            pass
    assert sem_bag('check', bag).returncode == 1
    result = sem_bag('recover', bag)
    assert result.returncode == 0, result.stderr
    with BagReader(bag) as reader:
        got = values_in(reader)
    hit = full.chunks[len(full.chunks) // 2].counts.get(1, 0)
    assert len(got) == N - hit                      # only the chunk the bytes went into
    assert got[-1] == N - 1                         # the chunks after the damage are back


def test_recover_a_bag_without_metadata_and_footer_then_it_is_whole(tmp_path):
    w = write_bag(tmp_path / 'bag', close=False)
    w._writer.storage.close_chunk()
    assert sem_bag('check', tmp_path / 'bag').returncode == 1
    info = sem_bag('info', tmp_path / 'bag')
    assert info.returncode == 0 and 'not closed' in info.stdout
    result = sem_bag('recover', tmp_path / 'bag')
    assert result.returncode == 0, result.stderr
    assert 'nothing was lost' in result.stdout
    assert sem_bag('check', tmp_path / 'bag').returncode == 0
    with Reader(tmp_path / 'bag') as r:                   # rosbags reads it, metadata and all
        assert r.message_count == N + N // 10


def test_the_tool_refuses_bad_input_in_one_line(tmp_path, bag):
    for args in (('info', tmp_path / 'none'), ('recover', tmp_path / 'none'),
                 ('check', tmp_path)):
        result = sem_bag(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1 and 'Traceback' not in result.stderr
    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'empty.mcap').write_bytes(b'')
    assert sem_bag('recover', empty).returncode == 2
    shutil.copytree(bag, tmp_path / 'bag.orig')
    result = sem_bag('recover', bag)                       # never overwrites a kept original
    assert result.returncode == 2 and 'already exists' in result.stderr


def test_the_recordings_of_the_replay_tests_are_whole_and_verified():
    paths = sorted((ROOT / 'tests/data/replay').glob('*/bag'))
    assert len(paths) == 3
    for path in paths:
        result = sem_bag('check', path)
        assert result.returncode == 0, result.stdout
        assert 'without a CRC' not in result.stdout, result.stdout


def test_a_bag_of_rosbags_own_writer_without_its_end_is_read(tmp_path):
    """rosbags' MCAP writer puts the schema and channel records inside the first chunk."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from sem_core.bag import _store
    path = tmp_path / 'rb'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/v', VALUE, typestore=_store())
        for i in range(50):
            w.write(conn, 1_000 + i, value(i))
    (path / 'metadata.yaml').unlink()
    data = mcap(path).read_bytes()
    mcap(path).write_bytes(data[:-200])            # the footer and part of the summary gone
    with BagReader(path) as reader:
        assert reader.recovered and values_in(reader) == list(range(50))
