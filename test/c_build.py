"""Build a C reference program of bench/c_reference for a test (skipped where no gcc is installed)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

C_DIR = Path(__file__).resolve().parents[1] / "bench" / "c_reference"


def build_c(tmp_path_factory: pytest.TempPathFactory, source: str) -> Path:
    """``gcc -O2`` of ``bench/c_reference/<source>`` into a temporary directory; the executable's path."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip(f"gcc not found: the C reference {source} cannot be built")
    exe = tmp_path_factory.mktemp("c") / Path(source).stem
    subprocess.run([gcc, "-O2", "-o", str(exe), str(C_DIR / source), "-lm"], check=True)
    return exe
