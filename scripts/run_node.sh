#!/usr/bin/env bash
# The one way to start a node from the checkout:  scripts/run_node.sh NODE [ros arguments...]
#
# `semros run NODE` (sem_ros.launch) from .venv with this checkout's config/NODE.yaml as the
# parameter file, wherever it is started; the caller's arguments follow inside the same
# --ros-args block, e.g.
#   scripts/run_node.sh sem_camera_node -p scene:=steps -r __ns:=/cam1
# SEM_PARAMS_FILE=path replaces the parameter file (empty: none).
# Later files win over earlier ones and -p name:=value over files, as long as every file holds
# only a /** block (rcl applies a block named for the node after /**, whatever the argument
# order, and -p assignments are /** ones): config/ keeps to that (tests/test_nodes_start.py).
# ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST unless the caller set it.
# From an install space (colcon build), `semros run NODE` alone does the same with the
# installed share/<package>/config/NODE.yaml.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ $# -lt 1 ]; then
  echo "usage: scripts/run_node.sh NODE [ros arguments...]" >&2
  exit 2
fi
pkg=$1
shift
if [ ! -x "$ROOT/.venv/bin/semros" ]; then
  echo "run_node.sh: no $ROOT/.venv/bin/semros (run scripts/setup.sh)" >&2
  exit 2
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
SEM_PARAMS_FILE=${SEM_PARAMS_FILE-$ROOT/config/$pkg.yaml} exec "$ROOT/.venv/bin/semros" run "$pkg" "$@"
