"""The linter (ruff) over all Python code and the type checker (mypy) over the ROS-free code,
as tests; both take their settings from pyproject.toml."""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = ROOT / '.venv' / 'bin' / 'ruff'
    result = subprocess.run([str(ruff), 'check', '--no-cache', 'src', 'tests', 'benchmarks',
                             'scripts'], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_types_check():
    """mypy (pinned in requirements-dev.txt) over the ROS-free code: sem_core and every law
    module of the node packages (the list and the settings are in pyproject.toml)."""
    mypy = ROOT / '.venv' / 'bin' / 'mypy'
    result = subprocess.run([str(mypy), '--cache-dir', str(ROOT / '.venv' / '.mypy_cache')],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Success: no issues found' in result.stdout


def test_every_ros_free_module_is_type_checked():
    """A module of a node package that imports no ROS is a law module: it must be in mypy's
    list (a new one added without it would go unchecked)."""
    import re
    import tomllib
    files = tomllib.loads((ROOT / 'pyproject.toml').read_text())['tool']['mypy']['files']
    ros = re.compile(r'^\s*(from|import)\s+(rclpy|sem_ros|\w+_msgs|std_srvs|rosidl\w*)\b', re.M)
    unchecked = []
    for path in sorted((ROOT / 'src').glob('*/*/*.py')):
        rel = path.relative_to(ROOT).as_posix()
        if path.name == '__init__.py' or rel.startswith('src/sem_core/') or \
                any(rel == f or rel.startswith(f + '/') for f in files):
            continue
        if not ros.search(path.read_text()):
            unchecked.append(rel)
    assert not unchecked, f'ROS-free modules missing from [tool.mypy] files: {unchecked}'
    assert 'src/sem_core/sem_core' in files
