"""The shear-cell command line as a user meets it: warnings as one line, a closed pipe is not an error."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "shear_cell", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, check=False, **kw)  # type: ignore[call-overload]


def test_scene_warning_is_one_plain_line(tmp_path: Path) -> None:
    # sqrt(D/a) = 0.71 N m against tau0 = 0.1 N m: the reaction torque is negative on much of the angle
    proc = _cli("simulate", "paper", "--duration", "1", "--set", "landscape.D=0.5", "--out", str(tmp_path / "b"))
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "warning" in ln.lower()]
    assert lines and lines[0].startswith("shear-cell simulate: warning: landscape:"), proc.stderr
    assert "SceneWarning" not in proc.stderr and "site-packages" not in proc.stderr


def test_closed_stdout_pipe_is_not_a_traceback(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    assert _cli("simulate", "paper", "--duration", "1", "--out", str(bag)).returncode == 0
    with subprocess.Popen([sys.executable, "-m", "shear_cell", "bag", "info", str(bag)], cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()            # the reader went away before the first line (`| head -0`)
        err = proc.stderr.read()
        rc = proc.wait(timeout=120)
    assert rc == 0, err
    assert "Traceback" not in err
