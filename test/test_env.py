"""The README's environment promise: after ``source scripts/env.sh`` the CLI is on PATH."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_env_sh_puts_shear_cell_on_path(tmp_path: Path) -> None:
    # a login-like environment: no venv, no PYTHONPATH, run from elsewhere
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "AMENT_PREFIX_PATH")}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    script = f'source "{ROOT}/scripts/env.sh" && cd "{tmp_path}" && command -v shear-cell && shear-cell --help'
    proc = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    exe, _, help_text = proc.stdout.partition("\n")
    assert Path(exe).resolve().is_relative_to(ROOT.resolve() / "install")
    assert "usage: shear-cell" in help_text
    for verb in ("simulate", "analyze", "bringup", "demo"):
        assert verb in help_text
