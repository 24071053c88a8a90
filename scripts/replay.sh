#!/usr/bin/env bash
# scripts/replay.sh BAG [--rate R] [--clock] [--topics T...] [--remap FROM:=TO...]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
exec "$ROOT/.venv/bin/sem_replay" "$@"
