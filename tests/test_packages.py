"""The workspace's layout as rules: every package.xml declares what its package imports, the
shared layers import no node package, no module outside tests/ imports a test helper, and all
packages carry one version."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (ROOT / 'src').glob('*/package.xml'))
NODE_PACKAGES = {'sem_camera_node', 'robot_driver_node', 'autofocus_node', 'visual_servo_node',
                 'calibration_node', 'sem_dashboard'}
CMAKE_PACKAGES = {'sem_interfaces'}     # rosidl, built by scripts/setup.sh with CMake
# third-party Python modules -> their rosdep keys (what a package.xml names)
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'cv2': 'python3-opencv',
          'yaml': 'python3-yaml', 'pinocchio': 'pinocchio', 'matplotlib': 'python3-matplotlib',
          'rosbags': 'python3-rosbags-pip', 'fibsem': 'python3-fibsem-pip',
          'aiohttp': 'python3-aiohttp', 'foxglove': 'python3-foxglove-sdk-pip'}
ROS = re.compile(r'^(rclpy|ament_index_python|\w+_msgs|\w+_interfaces|std_srvs)$')


def imports(package: str) -> dict[str, set[str]]:
    """Top-level modules imported anywhere in a package's modules (lazy imports too) ->
    the files importing them."""
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / 'src' / package / package).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                out.setdefault(name.split('.')[0], set()).add(path.name)
    return out


def declared(package: str) -> set[str]:
    root = ET.parse(ROOT / 'src' / package / 'package.xml').getroot()
    return {e.text.strip() for e in root if e.tag in ('depend', 'exec_depend') and e.text}


def test_every_package_declares_what_it_imports():
    stdlib = set(sys.stdlib_module_names)
    problems = []
    for pkg in PACKAGES:
        have = declared(pkg)
        for mod, files in sorted(imports(pkg).items()):
            if mod in stdlib or mod == pkg:
                continue
            if mod in PACKAGES or ROS.match(mod):
                key = mod
            elif mod in ROSDEP:
                key = ROSDEP[mod]
            else:
                problems.append(f'{pkg}: imports {mod} ({", ".join(sorted(files))}), which has '
                                'no rosdep key in this test')
                continue
            if key not in have:
                problems.append(f'{pkg}: imports {mod} ({", ".join(sorted(files))}) but its '
                                f'package.xml does not declare {key}')
    assert not problems, '\n'.join(problems)


def test_the_shared_layers_import_no_node_package_and_sem_core_no_ros():
    for pkg in ('sem_core', 'sem_ros'):
        used = set(imports(pkg))
        assert not used & (NODE_PACKAGES | {'sem_experiments'}), (pkg, used & NODE_PACKAGES)
        assert not declared(pkg) & NODE_PACKAGES
    # sem_core: no rclpy, no messages; the ament index reader (pure Python, no middleware)
    # finds the packages' share directories (sem_core.paths)
    assert not {m for m in imports('sem_core') if ROS.match(m) and m != 'ament_index_python'}
    for pkg in NODE_PACKAGES:
        assert 'sem_experiments' not in imports(pkg), f'{pkg} imports the experiments'


def test_no_module_outside_tests_imports_a_test_helper():
    bad = []
    for pkg in PACKAGES:
        for mod, files in imports(pkg).items():
            if mod in ('tests', 'helpers', 'conftest', 'pytest'):
                bad.append(f'{pkg}: {mod} in {sorted(files)}')
    for path in sorted((ROOT / 'benchmarks').glob('*.py')):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and \
                    node.module.split('.')[0] in ('tests', 'helpers', 'conftest'):
                bad.append(f'benchmarks/{path.name}: {node.module}')
    assert not bad, bad


def test_one_version_for_the_workspace():
    versions = {}
    for pkg in PACKAGES:
        xml = ET.parse(ROOT / 'src' / pkg / 'package.xml').getroot().findtext('version')
        versions[pkg] = xml
        if pkg in CMAKE_PACKAGES:                  # ament_cmake: package.xml alone
            continue
        setup = re.search(r"version='([^']+)'", (ROOT / 'src' / pkg / 'setup.py').read_text())
        assert setup is not None, pkg
        assert xml == setup.group(1), f'{pkg}: package.xml {xml}, setup.py {setup.group(1)}'
    assert len(set(versions.values())) == 1, versions
    assert f'## {versions["sem_core"]} ' in (ROOT / 'CHANGELOG.md').read_text()
    assert len(PACKAGES) == 10, PACKAGES
