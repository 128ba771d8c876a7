#!/usr/bin/env bash
# The README's main command: sets up what it needs (idempotent), then runs
# the main job (simulated cell -> node graph -> bag -> analysis report).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
# shellcheck source=/dev/null
source "$root/scripts/env.sh"
cd "$root"
exec python -m shear_cell demo "$@"
