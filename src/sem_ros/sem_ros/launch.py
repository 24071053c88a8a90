"""The one node launcher (ROS-free): ``semros run`` and ``scripts/run_node.sh`` use it.

A node is started by its executable's name (``sem_camera_node``, ``depth_control``, …) with
its package's shipped parameter file first (``share/<package>/config/<executable>.yaml``,
``sem_core.paths.shipped``: a ``config/<executable>.yaml`` in the working directory wins),
then the caller's ROS arguments inside the same ``--ros-args`` block, so that
``-p name:=value`` overrides the file. ``SEM_PARAMS_FILE`` names another file ('' for none).

The executable is found as ``ros2 run`` finds it, in ``<prefix>/lib/<package>/`` of a package
of the ament index (a colcon install space once its ``setup.bash`` is sourced), else beside
the interpreter (the console scripts ``pip`` installs into the environment's ``bin``).
"""

from __future__ import annotations

import os
import sys
from importlib import metadata
from pathlib import Path

from sem_core.paths import shipped

__all__ = ['LaunchError', 'find_executable', 'node_argv']


class LaunchError(Exception):
    """The node cannot be started; the message says why."""


def _owner(name: str) -> str | None:
    """The distribution (= ROS package) whose console script ``name`` is."""
    for ep in metadata.entry_points(group='console_scripts', name=name):
        if ep.dist is not None:
            return ep.dist.name
    return None


def find_executable(name: str) -> tuple[Path, str]:
    """The executable ``name`` and its package; LaunchError when none is installed."""
    if os.environ.get('AMENT_PREFIX_PATH'):
        from ament_index_python.packages import get_packages_with_prefixes
        for package, prefix in get_packages_with_prefixes().items():
            candidate = Path(prefix, 'lib', package, name)
            if candidate.is_file() and os.access(candidate, os.X_OK):
                return candidate, package
    candidate = Path(sys.executable).parent / name
    owner = _owner(name)
    if owner is not None and candidate.is_file():
        return candidate, owner
    raise LaunchError(f'no executable {name!r} in the ament index nor beside {sys.executable} '
                      f'(is it a node of this workspace? run scripts/setup.sh, or source the '
                      f'install space\'s setup.bash)')


def node_argv(name: str, args: list[str]) -> list[str]:
    """The command line that starts node ``name`` with ``args`` (ROS arguments)."""
    exe, package = find_executable(name)
    params = os.environ.get('SEM_PARAMS_FILE')
    ros_args = ['--ros-args']
    if params is None:
        try:
            default = shipped(f'config/{name}.yaml', package)
        except FileNotFoundError:
            default = None
        if default is not None and default.is_file():
            ros_args += ['--params-file', str(default)]
    elif params:
        if not Path(params).is_file():
            raise LaunchError(f'parameter file {params} does not exist')
        ros_args += ['--params-file', params]
    rest = args[1:] if args[:1] == ['--ros-args'] else args
    return [str(exe), *ros_args, *rest]
