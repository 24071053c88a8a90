"""Reserve a ROS_DOMAIN_ID that no other run on this machine is using.

A reservation is an exclusive ``flock`` on a file per domain id, held for the life of the
process that asked; parallel test sessions and experiments therefore never share a domain.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

__all__ = ['reserve_domain_id']

# Ids 1..101 are valid on Linux with the default port mapping; 0 is left to interactive use.
_FIRST, _LAST = 1, 101
_held: dict[int, object] = {}


def reserve_domain_id(preferred: int | None = None) -> int:
    """Return a domain id held exclusively by this process until it exits."""
    lock_dir = Path(tempfile.gettempdir()) / 'sem_ros_domains'
    lock_dir.mkdir(exist_ok=True)
    span = _LAST - _FIRST + 1
    start = preferred if preferred is not None else _FIRST + os.getpid() % span
    for k in range(span):
        dom = _FIRST + (start - _FIRST + k) % span
        if dom in _held:
            continue
        fh = open(lock_dir / f'{dom}.lock', 'w')  # noqa: SIM115 - held on purpose
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        fh.write(str(os.getpid()))
        fh.flush()
        _held[dom] = fh
        return dom
    raise RuntimeError(f'every ROS_DOMAIN_ID in {_FIRST}..{_LAST} is reserved by another run')
