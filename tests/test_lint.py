"""The linter (ruff, settings in pyproject.toml) runs over all Python code as a test."""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = ROOT / '.venv' / 'bin' / 'ruff'
    result = subprocess.run([str(ruff), 'check', '--no-cache', 'src', 'tests', 'benchmarks',
                             'scripts'], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
