"""The compiled model: slip loop vs C, landscape cost per query, O(1) sticks, overdamped vs rk4.

Everything measured side by side in this one process (process CPU time):

1. The RK4 slip loop: numba (the real :class:`~shear_cell.plate.Simulator`,
   no landscape, one sample per 1000 steps, a sliding scene) vs the same
   loop in C (``bench/c_reference/rk4.c``, gcc -O2) vs a hand-written
   pure-Python loop; then the production configuration with the OU landscape.
2. The landscape: CPU per query of ``ou`` and ``gamma`` of shapes 0.5 to 100
   at the angle spacing of an integrator (5e-6 rad), and ``paper_gamma`` /
   ``paper`` per simulated second.
3. Sticks cost O(1): one simulated day at omega_D = 1e-5 rad/s (ground truth
   at 1 Hz), and the cost of one ground-truth sample inside a stick.
4. The overdamped stepper (I = 0, linear friction) vs rk4 on the same
   paper-like parameters (I = 0.01), CPU per simulated second.

Run: ``python bench/bench_kernels.py [--smoke] [--report DIR]``.
"""
from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import benchlib

from shear_cell.plate import Simulator
from shear_cell.plate.convergence import simulate_stick_slip
from shear_cell.plate.landscape import Landscape
from shear_cell.scenes import SceneWarning, load_scene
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

BENCH_PROTOCOL = 1
DT = 1e-4
SCENE = Scene(drive=DriveSpec(omega=1.0), spring=SpringSpec(kappa=0.36), plate=PlateSpec(inertia=0.01),
              friction=FrictionSpec(law="log", tau0=0.1, gamma=0.03, omega0=0.1),
              landscape=LandscapeSpec(law="none", D=0.0), integrator=IntegratorSpec("rk4", DT),
              output=OutputSpec(rate=1.0 / (1000 * DT)))
SCENE_OU = replace(SCENE, landscape=LandscapeSpec(law="ou", D=1e-3, a=1.0))
DAY = 86400.0


def python_loop(n: int, h: float) -> tuple[float, float]:
    """The rk4 loop of bench/c_reference/rk4.c in pure Python."""
    kappa, inertia, tau0, gam, w0, omega = 0.36, 0.01, 0.1, 0.03, 0.1, 1.0

    def tau_d(v: float) -> float:
        return tau0 + gam * (v - 2 * w0 * math.log1p(v / w0)) if v >= 0 else tau0 - gam * v

    s, phi, v, inv_i = tau0 / kappa, 0.0, 0.0, 1.0 / inertia
    for _ in range(n):
        k1p = max(v, 0.0)
        k1s, k1v = omega - k1p, (kappa * s - tau_d(v)) * inv_i
        s2, v2 = s + 0.5 * h * k1s, v + 0.5 * h * k1v
        k2p = max(v2, 0.0)
        k2s, k2v = omega - k2p, (kappa * s2 - tau_d(v2)) * inv_i
        s3, v3 = s + 0.5 * h * k2s, v + 0.5 * h * k2v
        k3p = max(v3, 0.0)
        k3s, k3v = omega - k3p, (kappa * s3 - tau_d(v3)) * inv_i
        s4, v4 = s + h * k3s, v + h * k3v
        k4p = max(v4, 0.0)
        k4s, k4v = omega - k4p, (kappa * s4 - tau_d(v4)) * inv_i
        c = h / 6.0
        s += c * (k1s + 2 * k2s + 2 * k3s + k4s)
        phi += c * (k1p + 2 * k2p + 2 * k3p + k4p)
        v += c * (k1v + 2 * k2v + 2 * k3v + k4v)
    return phi, v


def cpu_run(scene: Scene, t_end: float, seed: int = 1, t_start: float = 0.0) -> tuple[float, Simulator]:
    """Process CPU time (s) of ``Simulator(scene).run(t_end)`` after ``run(t_start)``, kernels compiled."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        Simulator(scene, seed).run(min(t_end, 0.01))
        sim = Simulator(scene, seed)
    sim.run(t_start)
    c0 = time.process_time()
    sim.run(t_end)
    return time.process_time() - c0, sim


def slip_loop(n: int) -> list[list[object]]:
    t_det = 0.1 / (0.36 * 1.0)
    c_numba, _ = cpu_run(SCENE, t_det + n * DT, t_start=t_det)
    t_numba = c_numba / n
    t_c = math.nan
    gcc = shutil.which("gcc")
    if gcc:
        with tempfile.TemporaryDirectory() as tmp:
            exe = Path(tmp) / "rk4"
            subprocess.run([gcc, "-O2", "-o", str(exe), str(ROOT / "bench/c_reference/rk4.c"), "-lm"], check=True)
            out = subprocess.run([str(exe), str(n), str(DT)], check=True, capture_output=True, text=True)
            t_c = float(out.stdout.split()[2]) / n
    n_py = max(n // 50, 1000)
    c0 = time.process_time()
    python_loop(n_py, DT)
    t_py = (time.process_time() - c0) / n_py
    c_ou, _ = cpu_run(SCENE_OU, t_det + n * DT, t_start=t_det)
    t_ou = c_ou / n
    return [["numba: Simulator, rk4, no landscape", t_numba * 1e9, 1.0],
            ["C -O2 (bench/c_reference/rk4.c)", t_c * 1e9, t_c / t_numba],
            ["pure-Python hand loop", t_py * 1e9, t_py / t_numba],
            ["numba: Simulator, rk4, OU landscape", t_ou * 1e9, t_ou / t_numba]]


def landscape_costs(n: int) -> list[list[object]]:
    rows = []
    phi = 0.1 + np.arange(n) * 5e-6
    for law, shape in [("ou", 1.0), ("gamma", 0.5), ("gamma", 2.0), ("gamma", 10.0), ("gamma", 50.0),
                       ("gamma", 100.0)]:
        ls = Landscape(LandscapeSpec(law=law, D=1e-3, a=1.0, shape=shape), 1)
        ls(phi[:10])
        c0 = time.process_time()
        ls(phi)
        per = (time.process_time() - c0) / n
        rows.append([law if law == "ou" else f"gamma, shape {shape:g} ({round(2 * shape)} OU components)",
                     per * 1e9])
    ou = rows[0][1]
    for r in rows:
        r.append(float(r[1]) / float(ou))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--steps", type=int, default=2_000_000, help="steps of the slip-loop comparison")
    args = ap.parse_args()
    smoke = args.smoke
    n = 20_000 if smoke else args.steps
    loop = slip_loop(n)
    for r in loop:
        print(r, flush=True)
    lcost = landscape_costs(5_000 if smoke else 400_000)
    for r in lcost:
        print(r, flush=True)
    t_scene = 30.0 if smoke else 2000.0
    c_paper, _ = cpu_run(load_scene("paper"), t_scene)
    c_gamma, _ = cpu_run(load_scene("paper_gamma"), t_scene)
    print("paper / paper_gamma", c_paper, c_gamma, flush=True)
    # sticks: one day at 1e-5 rad/s
    day = 2000.0 if smoke else DAY
    sticks = []
    for name in ("paper", "paper_gamma", "coulomb"):
        sc = load_scene(name, ["drive.omega=1e-5", "output.rate=1"])
        c, _ = cpu_run(sc, day)
        sim = Simulator(sc, 1, record_transitions=True)
        gt = sim.run(day)
        tr = sim.pop_transitions()
        sticks.append([name, day, c, int(tr.detach.sum()), float(np.mean(gt.stuck))])
        print("stick", sticks[-1], flush=True)
    # the same day at other schemes and steps: which slips the step decides
    day_runs = []
    for scheme, dt in ((("rk4", 1e-4), ("euler", 8e-4)) if smoke else
                       (("rk4", 2.5e-5), ("rk4", 1e-4), ("rk2", 4e-4), ("euler", 4e-4), ("euler", 8e-4))):
        sc = load_scene("paper", ["drive.omega=1e-5", "output.rate=1"])
        r = simulate_stick_slip(sc, day, seed=1, scheme=scheme, dt=dt)
        day_runs.append([scheme, dt, r.cpu, r.sizes.size, int(np.count_nonzero(r.sizes >= 1e-4)),
                         int(np.count_nonzero(r.sizes >= 1e-3)),
                         float(np.mean(r.durations[r.sizes >= 1e-3])) if np.any(r.sizes >= 1e-3) else math.nan])
        print("day", day_runs[-1], flush=True)
    stick_only = load_scene("coulomb", ["drive.omega=1e-5", "output.rate=1000"])
    t_hold = 200.0 if smoke else 2000.0  # the first detachment is at 3056 s: all stuck
    c_hold, _ = cpu_run(stick_only, t_hold)
    per_sample = c_hold / (t_hold * 1000.0)
    # overdamped vs rk4 on the same paper-like parameters
    t_od = 30.0 if smoke else 2000.0
    rk4 = load_scene("paper", ["friction.law=linear"])
    od = load_scene("paper", ["plate.inertia=0", "friction.law=linear", "integrator.scheme=overdamped"])
    c_rk4, _ = cpu_run(rk4, t_od)
    c_od, _ = cpu_run(od, t_od)
    abbm = load_scene("abbm")
    c_abbm, _ = cpu_run(abbm, t_od)
    print("od", c_rk4, c_od, c_abbm, flush=True)

    paper_day = sticks[0]
    body = "\n".join([
        (f"1. The RK4 slip loop, {n} steps of {DT:g} s on a sliding scene (omega_D = 1 rad/s, log law), "
        "CPU per step:"),
        "",
        benchlib.md_table(["loop", "ns per step", "/ numba"], loop),
        "",
        ("The compiled loop runs at C speed; with the landscape the cost per step is the landscape's "
        "(three new exact queries per rk4 step, the first stage reusing tau_s at the step's start: section 2)."),
        "",
        ("2. The quenched landscape: CPU per query at a spacing of 5e-6 rad (an rk4 stage at 0.05 rad/s and "
        "dt = 1e-4 s). The gamma law samples the geometry of the n-dimensional OU vector (two normals and a "
        "chi-square per refinement level) instead of its n components, so its cost does not grow with the "
        "shape:"),
        "",
        benchlib.md_table(["law", "ns per query", "/ ou"], lcost),
        "",
        (f"Scenes, {t_scene:g} s simulated: `paper` {c_paper:.3g} s, `paper_gamma` {c_gamma:.3g} s of CPU: "
        f"paper_gamma / paper = {c_gamma / c_paper:.2f} (the issue measured 6.5 with 20 separate components; "
        "the two scenes' trajectories differ, so this ratio also holds their different slip activity)."),
        "",
        (f"3. Sticks: one simulated day ({day:g} s) at omega_D = 1e-5 rad/s, ground truth at 1 Hz. A stick "
        "costs O(1) (closed-form detachment); what remains is the slips:"),
        "",
        benchlib.md_table(["scene", "simulated (s)", "CPU (s)", "slips", "stuck fraction"], sticks),
        "",
        ("The same day of `paper` at other schemes and steps (slips: every interval of v > 0; the creep "
         "micro-slips below 1e-4 rad are decided by the step, the larger slips agree within their counting "
         "noise):"),
        "",
        benchlib.md_table(["scheme", "dt (s)", "CPU (s)", "slips", "size >= 1e-4 rad", "size >= 1e-3 rad",
                           "mean duration, size >= 1e-3 (s)"], day_runs),
        "",
        (f"One ground-truth sample inside a stick costs {per_sample * 1e9:.0f} ns (coulomb scene, 1 kHz, "
        f"{t_hold:g} s all stuck), so a day at 1 kHz is {per_sample * DAY * 1000:.1f} s of output alone, "
        "whatever the integrator."),
        "",
        (f"4. The overdamped stepper: {t_od:g} s of the paper parameters with linear friction, "
        f"I = 0.01 and rk4 (dt 1e-4 s): {c_rk4:.3g} s; I = 0 and the overdamped stepper (dt 1e-4 s): "
        f"{c_od:.3g} s (ratio overdamped / rk4 = {c_od / c_rk4:.2f}); the `abbm` scene (dt 1e-3 s): "
        f"{c_abbm:.3g} s. The stepper was ~70x slower before: it located every stop by 12 bisections of the "
        "step, and on the rough landscape of the ABBM regime the plate stops at almost every step and "
        "re-detached at once, so time advanced by as little as dt/4096 per cycle (Zeno-like); the "
        "left-point rule now sticks the plate at the step's end (its frozen velocity is never negative "
        "inside the step) and the closed-form stick takes over."),
    ])
    targets = [
        benchlib.Target(11, 3, "stick phases O(1): one day at omega_D = 1e-5 rad/s (paper, ground truth 1 Hz)",
                        "< 1 s of compute", f"{paper_day[2]:.3g} s ({paper_day[3]} slips, stuck "
                        f"{100 * paper_day[4]:.2f} %)", None if smoke else paper_day[2] < 1.0,
                        "the sticks cost O(1); the time left is the slips (rk4, dt 1e-4 s, 3 new landscape queries "
                        "per step); " + "; ".join(f"{r[0]} dt {r[1]:g} s: {r[2]:.3g} s" for r in day_runs
                                                   if (r[0], r[1]) != ("rk4", 1e-4))),
        benchlib.Target(11, 4, "overdamped stepper vs rk4 on the same slip (CPU per simulated second)",
                        "<= 1x", f"{c_od / c_rk4:.2f}x", None if smoke else c_od / c_rk4 <= 1.0,
                        "was ~70x: stop location by bisection and Zeno-like re-detachments"),
    ]
    benchlib.write_section(args.report, __file__, "The compiled model: slip loop, landscape, sticks, overdamped",
                           body, targets=targets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
