#!/usr/bin/env bash
# The README's test command: sets up what it needs (idempotent), then runs
# the whole pytest suite (unit, physics limits, node graph, analysis).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
# shellcheck source=/dev/null
source "$root/scripts/env.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOG_DIR="${ROS_LOG_DIR:-$root/log/ros}"
exec python -m pytest -ra "$@" test
