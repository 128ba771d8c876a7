"""Style and type checks as tests, the way ros2 packages run flake8/mypy tests.

Configuration: ``pyproject.toml`` (``[tool.ruff]``: the whole tree;
``[tool.mypy]``: ``shear_cell/`` in strict mode); the tool versions are
pinned in requirements.txt.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, check=False)


def test_ruff() -> None:
    proc = _run("ruff", "check", "--no-cache", "--output-format", "concise", ".")
    assert proc.returncode == 0, f"ruff found problems:\n{proc.stdout}{proc.stderr}"


def test_mypy_strict() -> None:
    proc = _run("mypy")
    assert proc.returncode == 0, f"mypy (strict, shear_cell/) found problems:\n{proc.stdout}{proc.stderr}"
