"""Benchmark: numba rk4 slip loop vs the same loop in C (gcc -O2) vs pure Python.

Run: ``python bench/bench_kernels.py [--steps N]``. The numba side is the
real simulator (:class:`shear_cell.plate.Simulator`, scheme rk4, no
landscape, one output sample per 1000 steps, a sliding scene so every step
is a slip step); C and Python integrate the same equations with the same
scheme and step. Prints time per step and the ratios (targets of issue #2:
numba / C <= 1.5, Python / numba >= 40).
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shear_cell.plate import Simulator
from shear_cell.scenes.spec import (
    DriveSpec,
    FrictionSpec,
    IntegratorSpec,
    LandscapeSpec,
    OutputSpec,
    PlateSpec,
    Scene,
    SpringSpec,
)

DT = 1e-4
SCENE = Scene(drive=DriveSpec(omega=1.0), spring=SpringSpec(kappa=0.36), plate=PlateSpec(inertia=0.01),
              friction=FrictionSpec(law="log", tau0=0.1, gamma=0.03, omega0=0.1),
              landscape=LandscapeSpec(law="none", D=0.0), integrator=IntegratorSpec("rk4", DT),
              output=OutputSpec(rate=1.0 / (1000 * DT)))


SCENE_OU = replace(SCENE, landscape=LandscapeSpec(law="ou", D=1e-3, a=1.0))


def python_loop(n: int, h: float) -> tuple[float, float]:
    """The rk4 loop of bench/c_reference/rk4.c in pure Python."""
    kappa, inertia, tau0, gam, w0, omega = 0.36, 0.01, 0.1, 0.03, 0.1, 1.0

    def tau_d(v: float) -> float:
        return tau0 + gam * (v - 2 * w0 * math.log1p(v / w0)) if v >= 0 else tau0 - gam * v

    s, phi, v, inv_i = tau0 / kappa, 0.0, 0.0, 1.0 / inertia
    for _ in range(n):
        k1p = max(v, 0.0); k1s = omega - k1p; k1v = (kappa * s - tau_d(v)) * inv_i  # noqa: E702
        s2 = s + 0.5 * h * k1s; v2 = v + 0.5 * h * k1v  # noqa: E702
        k2p = max(v2, 0.0); k2s = omega - k2p; k2v = (kappa * s2 - tau_d(v2)) * inv_i  # noqa: E702
        s3 = s + 0.5 * h * k2s; v3 = v + 0.5 * h * k2v  # noqa: E702
        k3p = max(v3, 0.0); k3s = omega - k3p; k3v = (kappa * s3 - tau_d(v3)) * inv_i  # noqa: E702
        s4 = s + h * k3s; v4 = v + h * k3v  # noqa: E702
        k4p = max(v4, 0.0); k4s = omega - k4p; k4v = (kappa * s4 - tau_d(v4)) * inv_i  # noqa: E702
        c = h / 6.0
        s += c * (k1s + 2 * k2s + 2 * k3s + k4s)
        phi += c * (k1p + 2 * k2p + 2 * k3p + k4p)
        v += c * (k1v + 2 * k2v + 2 * k3v + k4v)
    return phi, v


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2_000_000, help="steps for numba and C")
    args = ap.parse_args()
    n = args.steps
    t_det = 0.1 / (0.36 * 1.0)
    Simulator(SCENE, 0).run(0.5)  # compile
    sim = Simulator(SCENE, 0)
    sim.run(t_det)
    t1 = time.perf_counter()
    sim.run(t_det + n * DT)
    t_numba = (time.perf_counter() - t1) / n
    gcc = shutil.which("gcc")
    t_c = float("nan")
    if gcc:
        with tempfile.TemporaryDirectory() as tmp:
            exe = Path(tmp) / "rk4"
            subprocess.run([gcc, "-O2", "-o", str(exe), str(ROOT / "bench/c_reference/rk4.c"), "-lm"],
                           check=True)
            out = subprocess.run([str(exe), str(n), str(DT)], check=True, capture_output=True, text=True)
            t_c = float(out.stdout.split()[2]) / n
    n_py = max(n // 50, 1000)
    t1 = time.perf_counter()
    python_loop(n_py, DT)
    t_py = (time.perf_counter() - t1) / n_py
    # the simulator's own kernel interpreted by CPython (numba disabled)
    n_nojit = max(n // 500, 200)
    code = ("import sys, time; sys.path.insert(0, %r); import bench_kernels as b; "
            "from shear_cell.plate import Simulator; s = Simulator(b.SCENE, 0); "
            "t0 = 0.1 / 0.36; s.run(t0); t1 = time.perf_counter(); s.run(t0 + %d * b.DT); "
            "print((time.perf_counter() - t1) / %d)") % (str(ROOT / "bench"), n_nojit, n_nojit)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=env)
    t_nojit = float(out.stdout.split()[-1])
    print(f"per step: numba {t_numba * 1e9:.1f} ns, C -O2 {t_c * 1e9:.1f} ns, "
          f"Python (hand loop) {t_py * 1e9:.1f} ns, Python (simulator kernel, no JIT) "
          f"{t_nojit * 1e9:.1f} ns")
    print(f"numba / C = {t_numba / t_c:.2f} (target <= 1.5); "
          f"Python hand loop / numba = {t_py / t_numba:.1f}, "
          f"no-JIT kernel / numba = {t_nojit / t_numba:.1f} (target >= 40)")
    # the production configuration: the same scene with the quenched OU landscape
    # (dyadic bridge refinement, hash normals), numba vs the same code interpreted
    sim = Simulator(SCENE_OU, 0)
    sim.run(t_det)
    t1 = time.perf_counter()
    sim.run(t_det + n * DT)
    t_ou = (time.perf_counter() - t1) / n
    code_ou = code.replace("b.SCENE", "b.SCENE_OU")
    out = subprocess.run([sys.executable, "-c", code_ou], check=True, capture_output=True, text=True,
                         env=env)
    t_ou_nojit = float(out.stdout.split()[-1])
    print(f"with the OU landscape, per simulated step: numba {t_ou * 1e9:.1f} ns, "
          f"no-JIT {t_ou_nojit * 1e9:.1f} ns: no-JIT / numba = {t_ou_nojit / t_ou:.1f} (target >= 40)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
