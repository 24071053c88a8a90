#!/usr/bin/env bash
# scripts/bag.sh info|check|recover BAG  - a bag's contents, its integrity, its repair.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
exec "$ROOT/.venv/bin/sem_bag" "$@"
