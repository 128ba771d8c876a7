#!/usr/bin/env bash
# Idempotent environment setup for a fresh machine with no ROS installed:
#   1. .venv (Python 3.11) with the pinned ROS 2 Jazzy wheels and the rest
#      of requirements.txt (constrained by constraints.txt);
#   2. an ament install tree built by colcon (install/shear_cell/...), so that
#      executables live in install/shear_cell/lib/shear_cell/ as `ros2 run`
#      expects.
# A second run only rebuilds what changed (pip is skipped when the pins are
# unchanged). Source scripts/env.sh afterwards to use the tree.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3

if [ ! -x .venv/bin/python ]; then
  echo "[bootstrap] creating .venv with $PY"
  "$PY" -m venv .venv
fi
stamp=.venv/.shear_cell_pins
want=$(cat requirements.txt constraints.txt | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "[bootstrap] installing pinned requirements (first run takes a few minutes)"
  .venv/bin/python -m pip install -q --disable-pip-version-check \
      -r requirements.txt -c constraints.txt 2>&1 | grep -v "is ignored: it is neither" || true
  .venv/bin/python -c "import rclpy, rosbags, numba, scipy" 
  echo "$want" > "$stamp"
fi

# colcon build into install/ (ament_python: lib/shear_cell/<exe>, share/...).
# (only files that exist: a tracked file deleted in the work tree must not stop the build)
src_hash=$( (git ls-files -co --exclude-standard 2>/dev/null || find . -type f) \
  | grep -v -E '^(\.venv|build|install|log)/' | sort \
  | while IFS= read -r f; do [ -f "$f" ] && printf '%s\n' "$f"; done \
  | xargs -d '\n' sha256sum | sha256sum | cut -d' ' -f1)
if [ "$(cat install/.shear_cell_src 2>/dev/null)" != "$src_hash" ]; then
  echo "[bootstrap] colcon build"
  (
    export PATH="$root/.venv/bin:$PATH"
    colcon --log-base log build --base-paths "$root" --build-base build \
        --install-base install --event-handlers console_direct- >/dev/null
  )
  # modules removed from the source must not linger in the install tree (colcon only adds files)
  for site in install/shear_cell/lib/python3*/site-packages/shear_cell build/shear_cell/build/lib/shear_cell; do
    [ -d "$site" ] || continue
    (cd "$site" && find . -name '*.py' -print) | while IFS= read -r f; do
      [ -f "shear_cell/$f" ] || rm -f "$site/$f"
    done
  done
  echo "$src_hash" > install/.shear_cell_src
fi
