#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite. Extra arguments go to pytest.
# Two workers (pytest-xdist), each test file on one of them: 299 tests in 699 s instead of
# 1160 s on this 2-core machine (docs/MEASUREMENTS.md); `-n 0` after it runs them in one process.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$ROOT/scripts/setup.sh" --dev
cd "$ROOT"
exec "$ROOT/.venv/bin/python" -m pytest -n 2 --dist loadfile "$@"
