"""Where the repository's files are: the one helper for every path a node or a tool resolves.

``find_root`` is the repository root ($SEM_ROOT, as scripts/run_node.sh sets it, else the first
parent of the working directory or of this package holding scripts/run_node.sh); ``repo_path``
resolves a relative path from a parameter or an argument against it (or against the working
directory, outside any checkout), never against wherever a process happened to start.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['find_root', 'repo_path']


def find_root() -> Path:
    """The repository root; FileNotFoundError outside a checkout without $SEM_ROOT."""
    if os.environ.get('SEM_ROOT'):
        return Path(os.environ['SEM_ROOT']).resolve()
    for start in (Path.cwd(), Path(__file__).resolve()):
        for d in (start, *start.parents):
            if (d / 'scripts' / 'run_node.sh').is_file():
                return d
    raise FileNotFoundError('cannot find the repository (scripts/run_node.sh); set SEM_ROOT')


def repo_path(value: str | os.PathLike) -> Path:
    """``value`` if absolute, else under the repository root (the working directory when
    there is none)."""
    p = Path(value)
    if p.is_absolute():
        return p
    try:
        return find_root() / p
    except FileNotFoundError:
        return Path.cwd() / p
