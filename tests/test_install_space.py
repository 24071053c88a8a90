"""The workspace built by colcon runs from its install space, away from the checkout.

colcon (pinned in requirements-dev.txt) builds every package into a temporary install space;
then, in an environment with nothing but that install space sourced (no SEM_ROOT, no .venv on
PATH, the working directory outside the repository), every node is started by the install
space's ``semros run`` until it publishes its first message: its executable, its parameter
file and the data it reads (scenes, robot models) all come from ``share/<package>/``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState

from sem_core.processes import ProcessGroup

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / 'colcon'

# every node executable of the workspace, and a topic it publishes without any peer
NODES = {
    'sem_camera_node': ('/sem/image', Image),
    'robot_driver_node': ('/joint_states', JointState),
    'autofocus_node': ('/autofocus/status', DiagnosticStatus),
    'depth_control': ('/depth_control/status', DiagnosticStatus),
    'visual_servo_node': ('/visual_servo/status', DiagnosticStatus),
    'target_trajectory': ('/visual_servo/target', PointStamped),
    'calibration_node': ('/calibration/status', DiagnosticStatus),
    'sem_clock': ('/clock', Clock),
    'sem_dashboard': ('/dashboard/status', DiagnosticStatus),
    'sem_foxglove_bridge': ('/foxglove_bridge/status', DiagnosticStatus),
}
# servers on a free port (their defaults, 8080 and 8765, may be taken on a shared machine)
ARGS = {'sem_dashboard': ' --ros-args -p port:=0',
        'sem_foxglove_bridge': ' --ros-args -p port:=0'}


def _clean_env() -> dict[str, str]:
    """Nothing of the checkout: the install space is sourced by the command itself."""
    return {'HOME': os.environ.get('HOME', '/root'), 'PATH': '/usr/bin:/bin',
            'ROS_DOMAIN_ID': os.environ['ROS_DOMAIN_ID'],
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONUNBUFFERED': '1',
            'RCUTILS_COLORIZED_OUTPUT': '0'}


def _sourced(install: Path, command: str) -> list[str]:
    return ['bash', '-c', f'source {install}/setup.bash && {command}']


@pytest.fixture(scope='module')
def install(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp('colcon')
    t0 = time.monotonic()
    # sem_interfaces is an ament_cmake package: CMake finds ament and the rosidl generators
    # in the venv's prefix (the wheels' ament index) and is given the venv's Python
    env = {**os.environ, 'AMENT_PREFIX_PATH': sys.prefix, 'CMAKE_PREFIX_PATH': sys.prefix}
    build = subprocess.run(
        [str(COLCON), '--log-base', str(work / 'log'), 'build', '--base-paths', str(ROOT / 'src'),
         '--build-base', str(work / 'build'), '--install-base', str(work / 'install'),
         '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF'],
        cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-4000:]
    print(f'colcon build: {time.monotonic() - t0:.1f} s')
    return work / 'install'


def test_the_install_space_holds_the_packages_data_and_imports_its_own_code(install, tmp_path):
    share = install / 'sem_camera_node' / 'share' / 'sem_camera_node' / 'config'
    assert (share / 'sem_camera_node.yaml').is_file()
    assert sorted(p.name for p in (share / 'scenes').glob('*.yaml')) == \
        sorted(p.name for p in (ROOT / 'config' / 'scenes').glob('*.yaml'))
    assert (install / 'sem_core' / 'share' / 'sem_core' / 'config' / 'robot_nominal.yaml').is_file()
    probe = ('import sem_core.paths as p, sem_camera_node; print(sem_camera_node.__file__); '
             'print(p.shipped("config/robot_true.yaml", "sem_core")); '
             'from sem_interfaces.action import Autofocus; import sem_interfaces; '
             'print(sem_interfaces.__file__)')
    out = subprocess.run(_sourced(install, f'{sys.executable} -c \'{probe}\''),
                         cwd=tmp_path, env=_clean_env(), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    module, model, interfaces = out.stdout.split()
    assert all(p.startswith(str(install)) for p in (module, model, interfaces)), out.stdout


def test_every_node_starts_from_the_install_space_outside_the_repository(install, tmp_path,
                                                                         graph):
    outside = tmp_path / 'elsewhere'
    outside.mkdir()
    inboxes = {name: graph.probe.subscribe(topic, kind, latched=kind is DiagnosticStatus)
               for name, (topic, kind) in NODES.items()}
    semros = install / 'sem_ros' / 'lib' / 'sem_ros' / 'semros'
    with ProcessGroup(tmp_path / 'logs', _clean_env(), cwd=outside) as group:
        procs = {name: group.start(name, _sourced(install, f'exec {semros} run {name}'
                                                           + ARGS.get(name, '')))
                 for name in NODES}
        t_end = time.monotonic() + 60.0
        for name, inbox in inboxes.items():
            while not len(inbox):
                proc = procs[name]
                assert proc.running(), f'{name} exited: {proc.log_text()[-3000:]}'
                assert time.monotonic() < t_end, f'{name}: no {NODES[name][0]} within 60 s\n' \
                                                 f'{proc.log_text()[-3000:]}'
                time.sleep(0.1)
        for name, proc in procs.items():        # the node runs the install space's files
            argv = Path(f'/proc/{proc.pid}/cmdline').read_bytes().split(b'\0')
            args = [a.decode() for a in argv if a]
            exe = next(a for a in args if a.endswith(f'/{name}'))
            params = args[args.index('--params-file') + 1]
            assert exe.startswith(str(install)), (name, args)
            assert params.startswith(str(install)) and params.endswith(f'/{name}.yaml'), args
        print(f'{len(procs)} nodes published from {install}')
