"""Where files are: the one helper for every path a node or a tool resolves.

The packages ship their data (parameter files, scenes, robot models) in their share
directories (``share/<package>/config/…``, installed by ``setup.py``'s ``data_files``), as
every ROS package does; ``share_dir`` finds a package's through the ament index — the
workspace's install space once its ``setup.bash`` is sourced (``AMENT_PREFIX_PATH``), else the
Python environment the package is installed into; an editable install (``scripts/setup.sh``)
reads them where ``setup.py`` takes them from.

- ``shipped(value, package)``: a file the packages ship, named as in their parameters
  (``config/robot_nominal.yaml``) — absolute, or relative to the working directory when it
  is there (a checkout, or the user's own copy), else in ``package``'s share directory;
- ``output_path(value)``: where a node writes: absolute, or relative to the working
  directory (as ``ros2 run`` users expect);
- ``find_root``: the repository checkout, for the tools that only exist there (the test
  harness, the experiments' default output directory); the nodes never need it.
"""

from __future__ import annotations

import json
import os
import sys
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

__all__ = ['find_root', 'output_path', 'share_dir', 'shipped']


def share_dir(package: str) -> Path:
    """``package``'s installed share directory; FileNotFoundError when it is not installed.

    Looked up in the ament index (``AMENT_PREFIX_PATH``: a sourced install space), then in the
    interpreter's prefix; a package installed in editable mode (``pip install -e``, as
    ``scripts/setup.sh`` does) has its data where its ``setup.py`` takes them from, the
    workspace's ``config/`` beside ``src/`` (``share/<package>/config/x`` is ``config/x``)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, OSError):     # not in AMENT_PREFIX_PATH, or it is unset
        pass
    marker = Path(sys.prefix, 'share', 'ament_index', 'resource_index', 'packages', package)
    if marker.is_file():
        return Path(sys.prefix, 'share', package)
    source = _editable_source(package)
    if source is not None:
        return source.parent.parent
    raise FileNotFoundError(f'package {package!r} is not installed (not in the ament index of '
                            f'AMENT_PREFIX_PATH nor of {sys.prefix}); source the workspace\'s '
                            f'install/setup.bash, or run scripts/setup.sh')


def _editable_source(package: str) -> Path | None:
    """The source directory of ``package`` when pip installed it in editable mode (PEP 610)."""
    try:
        text = metadata.distribution(package).read_text('direct_url.json')
    except metadata.PackageNotFoundError:
        return None
    info = json.loads(text) if text else {}
    if not info.get('dir_info', {}).get('editable'):
        return None
    return Path(unquote(urlparse(info['url']).path))


def shipped(value: str | os.PathLike, package: str) -> Path:
    """A file the packages ship, or the user's: absolute as given; relative, from the working
    directory when it exists there, else from ``package``'s share directory."""
    p = Path(value)
    if p.is_absolute() or p.exists():
        return p.resolve()
    return share_dir(package) / p


def output_path(value: str | os.PathLike) -> Path:
    """Where to write ``value``: absolute as given, relative from the working directory."""
    return Path(value).resolve()


def find_root() -> Path:
    """The repository checkout ($SEM_ROOT, else the first parent of the working directory or of
    this module holding scripts/run_node.sh); FileNotFoundError outside one."""
    if os.environ.get('SEM_ROOT'):
        return Path(os.environ['SEM_ROOT']).resolve()
    for start in (Path.cwd(), Path(__file__).resolve()):
        for d in (start, *start.parents):
            if (d / 'scripts' / 'run_node.sh').is_file():
                return d
    raise FileNotFoundError('cannot find the repository (scripts/run_node.sh); set SEM_ROOT')
