"""The address a viewer node (the lab page, the Foxglove bridge) logs once it serves."""

from __future__ import annotations

import time


def url_in_log(proc, marker: str, timeout: float = 30.0) -> str:
    """The first word after ``marker`` in the process' log, once it is there."""
    t_end = time.monotonic() + timeout
    while marker not in proc.log_text():
        assert time.monotonic() < t_end and proc.running(), proc.log_text()[-3000:]
        time.sleep(0.05)
    return proc.log_text().split(marker)[1].split()[0]
