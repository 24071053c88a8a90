#!/usr/bin/env bash
# scripts/experiment.sh NAME [options]  - run one experiment on the simulated graph.
# `scripts/experiment.sh --list` lists them; each writes into runs/<timestamp>-NAME/ (or --out).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export SEM_ROOT=$ROOT
exec "$ROOT/.venv/bin/sem_experiment" "$@"
