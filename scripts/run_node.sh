#!/usr/bin/env bash
# The one way to start a node:  scripts/run_node.sh PACKAGE [ros arguments...]
#
# Runs `ros2 run PACKAGE PACKAGE` where a ROS 2 CLI knows the package, else the console script
# from .venv, with `--ros-args --params-file config/PACKAGE.yaml` first; the caller's arguments
# follow inside the same --ros-args block, e.g.
#   scripts/run_node.sh sem_camera_node -p scene:=steps -r __ns:=/cam1
# SEM_PARAMS_FILE=path replaces the default parameter file (empty: none).
# Later files win over earlier ones and -p name:=value over files, as long as every file holds
# only a /** block (rcl applies a block named for the node after /**, whatever the argument
# order, and -p assignments are /** ones): config/ keeps to that (tests/test_nodes_start.py).
# ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST unless the caller set it.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ $# -lt 1 ]; then
  echo "usage: scripts/run_node.sh PACKAGE [ros arguments...]" >&2
  exit 2
fi
pkg=$1
shift
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export SEM_ROOT=${SEM_ROOT:-$ROOT}

runner=()
if command -v ros2 >/dev/null 2>&1 && ros2 pkg prefix "$pkg" >/dev/null 2>&1; then
  runner=(ros2 run "$pkg" "$pkg")
elif [ -x "$ROOT/.venv/bin/$pkg" ]; then
  runner=("$ROOT/.venv/bin/$pkg")
else
  echo "run_node.sh: no executable for package '$pkg' (is it a node package? run scripts/setup.sh)" >&2
  exit 2
fi

params=${SEM_PARAMS_FILE-$ROOT/config/$pkg.yaml}
ros_args=(--ros-args)
if [ -n "$params" ]; then
  if [ ! -f "$params" ]; then
    echo "run_node.sh: parameter file $params does not exist" >&2
    exit 2
  fi
  ros_args+=(--params-file "$params")
fi
if [ "${1:-}" = "--ros-args" ]; then
  shift
fi

exec "${runner[@]}" "${ros_args[@]}" "$@"
