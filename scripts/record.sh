#!/usr/bin/env bash
# scripts/record.sh OUTPUT_DIR [TOPIC...]  - record to rosbag2 (MCAP); all topics when none named.
# Stops on SIGINT/SIGTERM, finalising the bag. Extra ROS arguments go after --ros-args.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
exec "$ROOT/.venv/bin/sem_record" "$@"
