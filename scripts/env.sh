# Source me (bash): puts the venv and the colcon install tree on the paths,
# as `source install/setup.bash` would on a real ROS machine. On a fresh
# clone it first sets them up (scripts/bootstrap.sh, a few minutes once).
_sc_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ ! -x "$_sc_root/.venv/bin/python" ] || [ ! -d "$_sc_root/install/shear_cell" ]; then
  bash "$_sc_root/scripts/bootstrap.sh" >&2
fi
export VIRTUAL_ENV="$_sc_root/.venv"
export PATH="$_sc_root/.venv/bin:$_sc_root/install/shear_cell/bin:$PATH"
export AMENT_PREFIX_PATH="$_sc_root/install/shear_cell:$_sc_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
_sc_site=$(ls -d "$_sc_root"/install/shear_cell/lib/python3*/site-packages 2>/dev/null | head -1)
export PYTHONPATH="${_sc_site}${PYTHONPATH:+:$PYTHONPATH}"
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$_sc_root/.cache/numba}"
unset _sc_root _sc_site
