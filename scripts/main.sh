#!/usr/bin/env bash
# Set up (idempotent) and run the main job on the simulated SEM and robot.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$ROOT/scripts/setup.sh"
exec "$ROOT/scripts/experiment.sh" calibration "$@"
