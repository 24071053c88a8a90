"""``sem_bag info|check|recover BAG``: what a bag holds, whether it is whole, and its repair.

- ``info``: topics, types and counts, the time span, and whether the bag was closed.
- ``check``: reads every chunk of the MCAP file and checks its CRC; exit 0 when everything is
  whole, 1 when something is damaged or the bag was not closed (each problem on a line).
- ``recover``: rewrites a bag that did not end (a recorder killed with SIGKILL, a cut copy) or
  that holds damaged chunks: every whole chunk with a good CRC is kept, in time order, with
  its topics' types, type hashes and QoS, into a closed bag with a new index, footer and
  metadata.yaml at the same path. The original directory is kept beside it as ``BAG.orig``
  (nothing is deleted). A bag that is whole is rewritten too (so old bags get chunk CRCs).

Bad arguments, a missing bag or one with nothing readable: one error line and exit 2.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from sem_core.bag import BagError, BagReader, BagWriter
from sem_core.mcap import McapScan

__all__ = ['main', 'recover']


def _mcap_of(bag: Path) -> Path:
    if not bag.exists():
        raise BagError(f'no bag at {bag}')
    mcaps = sorted(bag.glob('*.mcap')) if bag.is_dir() else []
    if len(mcaps) != 1:
        raise BagError(f'{bag} is not a bag of one MCAP file ({len(mcaps)} found)')
    return mcaps[0]


def _scan(bag: Path) -> McapScan:
    try:
        return McapScan.read(_mcap_of(bag))
    except (OSError, ValueError) as exc:
        raise BagError(f'cannot read bag {bag}: {exc}') from None


def info(bag: Path) -> int:
    with BagReader(bag) as reader:
        topics = reader.topics()
        span = max(0, reader.end_ns - reader.start_ns) * 1e-9
        print(f'bag: {bag}')
        print(f'state: {"not closed: " + reader.recovered if reader.recovered else "closed"}')
        print(f'messages: {sum(t.count for t in topics)} on {len(topics)} topics over '
              f'{span:.3f} s')
        width = max((len(t.name) for t in topics), default=0)
        for t in topics:
            print(f'  {t.name:<{width}}  {t.count:>8}  {t.msgtype}')
    return 0


def check(bag: Path) -> int:
    scan = _scan(bag)
    closed = (bag / 'metadata.yaml').is_file() and scan.ended
    unverified = sum(not c.verified for c in scan.chunks)
    print(f'{bag}: {len(scan.chunks)} whole chunks, {scan.message_count()} messages'
          + (f' ({unverified} chunks without a CRC, not verifiable)' if unverified else ''))
    for problem in scan.problems:
        print(f'damaged: {problem}')
    if not closed:
        print('not closed: no ' + ('MCAP footer' if (bag / 'metadata.yaml').is_file()
                                   else 'metadata.yaml or MCAP footer')
              + f'; `sem_bag recover {bag}` rewrites it')
    ok = closed and not scan.problems
    print('whole' if ok else 'NOT whole')
    return 0 if ok else 1


def recover(bag: Path) -> tuple[Path, McapScan, int]:
    """Rewrite ``bag`` from its whole chunks; the original goes to ``BAG.orig``.

    Returns the original's new path, the scan it was read from and the messages written.
    """
    bag = bag.resolve()
    _mcap_of(bag)
    orig = bag.with_name(bag.name + '.orig')
    if orig.exists():
        raise BagError(f'{orig} already exists; move it away first')
    reader = BagReader(bag, scan=True)
    scan = reader.scan
    if scan is None or not scan.chunks:
        raise BagError(f'nothing to recover in {bag}: no whole chunk')
    work = Path(tempfile.mkdtemp(prefix='.recover-', dir=bag.parent))
    written = 0
    try:
        out = work / bag.name              # the MCAP file is named after its directory
        digests, qos = reader.digests(), reader.offered_qos()
        with BagWriter(out) as writer:
            for t in reader.topics():
                writer.add_topic(t.name, t.msgtype, digests.get(t.name) or None,
                                 qos.get(t.name, []))
            for m in reader.messages():
                writer.write(m.topic, m.stamp_ns, m.data)
                written += 1
        bag.rename(orig)
        out.rename(bag)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return orig, scan, written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='sem_bag', description=__doc__.splitlines()[0])
    parser.add_argument('verb', choices=('info', 'check', 'recover'))
    parser.add_argument('bag', type=Path, help='the bag directory')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.verb == 'info':
            return info(args.bag)
        if args.verb == 'check':
            return check(args.bag)
        orig, scan, written = recover(args.bag)
        lost = '; '.join(scan.problems) or 'nothing was lost'
        print(f'recovered {args.bag}: {written} messages on {len(scan.channels)} topics from '
              f'{len(scan.chunks)} chunks; {lost}; the original is kept in {orig}')
        return 0
    except BagError as exc:
        print(f'sem_bag: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
