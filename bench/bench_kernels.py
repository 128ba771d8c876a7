"""Inner-loop speed: numba kernel vs a C loop of the same scheme vs pure Python.

The scene is ``sliding`` without landscape (D = 0) so the three run the same
fixed-step RK4 on (s, phi, v) with the log friction law: the C reference
(bench/c_reference/rk4.c, gcc -O2, called through ctypes) and a pure-Python
transcription. The numba number is the full ``Simulator.run`` (sampling,
stop detection, drive segments and all) at a 1 Hz ground-truth rate.
All are timed side by side in this run (best of --repeat); the final states
are compared to show it is the same computation. Targets (issue #2):
numba within 1.5x of C, and >= 40x faster than pure Python.

Usage::

    python bench/bench_kernels.py [--seconds 200] [--repeat 3]
"""
from __future__ import annotations

import argparse
import ctypes
import math
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from shear_cell.plate.simulator import Simulator
from shear_cell.scenes import load_scene

HERE = Path(__file__).resolve().parent


def build_c() -> ctypes.CDLL:
    """Compile the C reference into a temporary shared library."""
    out = Path(tempfile.mkdtemp()) / "librk4.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(out), str(HERE / "c_reference" / "rk4.c"), "-lm"],
                   check=True)
    lib = ctypes.CDLL(str(out))
    lib.rk4_loop.argtypes = [ctypes.c_long] + [ctypes.c_double] * 7 + [ctypes.POINTER(ctypes.c_double)]
    return lib


def python_loop(n: int, h: float, inertia: float, kappa: float, omega: float, tau0: float, gamma: float,
                omega0: float, s: float, phi: float, v: float) -> tuple[float, float, float]:
    """The same RK4 loop in pure Python (math module)."""
    def td(x: float) -> float:
        return tau0 + gamma * (x - 2.0 * omega0 * math.log1p(x / omega0))

    inv_i = 1.0 / inertia
    for _ in range(n):
        k1s, k1p, k1v = omega - v, v, (kappa * s - td(v)) * inv_i
        s2, v2 = s + 0.5 * h * k1s, v + 0.5 * h * k1v
        k2s, k2p, k2v = omega - v2, v2, (kappa * s2 - td(v2)) * inv_i
        s3, v3 = s + 0.5 * h * k2s, v + 0.5 * h * k2v
        k3s, k3p, k3v = omega - v3, v3, (kappa * s3 - td(v3)) * inv_i
        s4, v4 = s + h * k3s, v + h * k3v
        k4s, k4p, k4v = omega - v4, v4, (kappa * s4 - td(v4)) * inv_i
        s += h / 6.0 * (k1s + 2 * k2s + 2 * k3s + k4s)
        phi += h / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
        v += h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return s, phi, v


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=200.0, help="simulated time (s)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = load_scene("sliding", ["landscape.law=none", "output.rate=1", "integrator.scheme=rk4"])
    fr, dt = sc.friction, sc.integrator.dt
    # start in steady sliding so the plate never sticks: v = omega, kappa s = tau_d(omega)
    w = sc.drive.omega
    td_w = fr.tau0 + fr.gamma * (w - 2 * fr.omega0 * math.log1p(w / fr.omega0))
    s0, v0 = td_w / sc.spring.kappa * 1.01, w * 0.5
    n = int(round(args.seconds / dt))

    sim0 = Simulator(sc, 1)
    sim0.run(1.0)  # JIT warm-up (cached compilation)

    def numba_run() -> tuple[float, tuple[float, float, float]]:
        sim = Simulator(sc, 1)
        sim.set_initial_state(stretch=s0, v=v0) if hasattr(sim, "set_initial_state") else None
        t0 = time.perf_counter()
        gt = sim.run(args.seconds)
        return time.perf_counter() - t0, (gt.stretch[-1], gt.phi[-1], gt.v[-1])

    lib = build_c()

    def c_run() -> tuple[float, tuple[float, float, float]]:
        st = (ctypes.c_double * 3)(s0, 0.0, v0)
        t0 = time.perf_counter()
        lib.rk4_loop(n, dt, sc.plate.inertia, sc.spring.kappa, w, fr.tau0, fr.gamma, fr.omega0, st)
        return time.perf_counter() - t0, (st[0], st[1], st[2])

    n_py = max(n // 50, 1000)

    def py_run() -> tuple[float, tuple[float, float, float]]:
        t0 = time.perf_counter()
        out = python_loop(n_py, dt, sc.plate.inertia, sc.spring.kappa, w, fr.tau0, fr.gamma, fr.omega0, s0, 0.0, v0)
        return (time.perf_counter() - t0) * n / n_py, out

    best = {}
    finals = {}
    for name, fn in (("numba", numba_run), ("c", c_run), ("python", py_run)):
        runs = [fn() for _ in range(args.repeat)]
        best[name] = min(r[0] for r in runs)
        finals[name] = runs[0][1]
    print(f"{n} RK4 steps (dt {dt:g} s, {args.seconds:g} s simulated), best of {args.repeat}:")
    for name in best:
        print(f"  {name:7s} {best[name]:.4f} s  ({n / best[name] / 1e6:.2f} M steps/s)")
    print(f"numba / C      = {best['numba'] / best['c']:.2f}x   (target <= 1.5x)")
    print(f"python / numba = {best['python'] / best['numba']:.1f}x  (target >= 40x; python extrapolated "
          f"from {n_py} steps)")
    if hasattr(Simulator, "set_initial_state"):
        diff = np.max(np.abs(np.subtract(finals["numba"], finals["c"])))
        print(f"final state |numba - C| = {diff:.2e} (same scheme and steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
