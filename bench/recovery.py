"""Parameter recovery of (tau0, gamma, omega0, D, a): full-length runs, several seeds.

Two stages, side by side, per seed:

* ``truth``: the simulator's ground truth (true torque and velocity)
  resampled on the fine angle grid, fitted by
  ``friction_fit.fit_friction_likelihood`` without estimator noise -- the
  consistency check of the estimator itself (and, for comparison, the same
  likelihood without the velocity-sensitivity Jacobian);
* ``bag``: the scene simulated through the encoder model (quantized,
  sampled) into a rosbag2 bag and analysed by ``analyze_bag`` from the data
  only (``friction.*`` = likelihood with the parametric-bootstrap bias
  correction, ``friction.likelihood.uncorrected.*`` = without it,
  ``friction.binned.*`` = the paper's binned fit).

Relative errors against the scene's parameters are printed; the relative
error expected for a from the record length L (rad of plate travel) is
sqrt(2 / (a L)).

Usage::

    python bench/recovery.py [--scene recovery] [--duration 8000] [--seeds 1 2 3] [--out bench/out]
        [--set integrator.dt=0.001 ...] [--analysis-set bootstrap_factor=3 ...] [--no-truth] [--no-bag]
        [--in-memory] [--tag TAG]

Writes ``recovery_<scene>[_TAG].json`` under ``--out``. The issue's bounds
(tau0, gamma within 5 %, omega0, D, a within 15 %) need a record of many
correlation angles for a: ``--set landscape.a=20 --tag a20`` (phi_c = 0.05
rad: 800 correlation angles in 8000 s, sd of a ~5 %), while with the scene's
a = 2 the 40 rad of travel leave a with a ~16 % statistical error.
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from shear_cell.analysis.friction_fit import fit_friction_likelihood
from shear_cell.analysis.options import AnalysisOptions, options_from_mapping, parse_option_items
from shear_cell.analysis.pipeline import analyze_bag, analyze_simulated
from shear_cell.estimator.resample import resample_on_angle
from shear_cell.offline import simulate_encoder, simulate_to_bag
from shear_cell.plate.simulator import Simulator
from shear_cell.scenes import load_scene

KEYS = ("tau0", "gamma", "omega0", "D", "a")


def truth_values(scene) -> dict[str, float]:
    """The scene's (tau0, gamma, omega0, D, a)."""
    f, s = scene.friction, scene.landscape
    return {"tau0": f.tau0, "gamma": f.gamma, "omega0": f.omega0, "D": s.D, "a": s.a}


def fit_truth(scene, seed: int, duration: float, step: float, threshold: float) -> dict[str, dict]:
    """Likelihood fit on the ground truth (with and without the Jacobian)."""
    gt = Simulator(scene, seed).run(duration)
    g = resample_on_angle(gt.phi, gt.t, gt.tau, gt.v, step=step)
    out = {}
    for label, jac in (("truth", True), ("truth_no_jacobian", False)):
        r = fit_friction_likelihood(g.values[0], g.values[1], step=step, inertia=scene.plate.inertia,
                                    velocity_threshold=threshold, noise=False, jacobian=jac, errors=jac)
        out[label] = {**{k: getattr(r, k) for k in KEYS}, "errors": r.errors, "L": r.angle_span}
    return out


def analyze_in_memory(scene, seed: int, duration: float, options: AnalysisOptions):
    """The bag path without the bag: ``offline.simulate_encoder`` yields the samples the bag would record
    (test_analysis_recovery::test_in_memory_samples_equal_the_bag); same bootstrap seed as analyze_bag."""
    return analyze_simulated(scene, seed, duration, simulate=simulate_encoder, options=options)


def fit_bag(scene, seed: int, duration: float, workdir: Path, options: AnalysisOptions,
            in_memory: bool = False) -> dict[str, dict]:
    """Simulate through the encoder into a bag (or in memory) and analyse it."""
    if in_memory:
        out = analyze_in_memory(scene, seed, duration, options)
    else:
        path = workdir / f"bag_{seed}"
        simulate_to_bag(scene, seed, duration, path, progress=False)
        out = analyze_bag(path, options=options, simulate=simulate_encoder)
    res = out.to_flat()
    # the raw fits, reported or not (this bench measures the estimators themselves; results.json shows a value
    # only where it is resolved)
    fit, bc, fb, sp = out.likelihood, out.bias_correction, out.friction_binned, out.spectrum
    nan = math.nan
    lik: dict[str, Any] = {k: getattr(fit, k) if fit else nan for k in KEYS}
    lik["errors"] = {k: res[f"friction.{k}_err"] for k in ("tau0", "gamma", "omega0")}
    lik["errors"].update(D=res["stochastic_torque.likelihood.D_err"], a=res["stochastic_torque.likelihood.a_err"])
    lik["L"] = fit.angle_span if fit else nan
    unc: dict[str, Any] = {k: (bc.fitted[k] if bc else lik[k]) for k in KEYS}
    unc["L"] = lik["L"]
    binned: dict[str, Any] = {k: getattr(fb, k) if fb else nan for k in ("tau0", "gamma", "omega0")}
    binned.update(D=sp.D if sp else nan, a=sp.a if sp else nan, L=lik["L"])
    return {"bag_likelihood": lik, "bag_likelihood_uncorrected": unc, "bag_binned_spectrum": binned}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="recovery")
    ap.add_argument("--duration", type=float, default=8000.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--set", dest="overrides", action="append", default=["integrator.dt=0.001"])
    ap.add_argument("--step", type=float, default=2e-4, help="likelihood grid step (rad)")
    ap.add_argument("--threshold", type=float, default=3.3e-3, help="truth stage: velocity threshold (rad/s)")
    ap.add_argument("--no-truth", action="store_true")
    ap.add_argument("--no-bag", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("bench/out"))
    ap.add_argument("--analysis-set", dest="analysis", action="append", default=[],
                    help="analysis OPTION=VALUE (e.g. bootstrap_factor=3), repeatable")
    ap.add_argument("--in-memory", action="store_true",
                    help="skip the bag (same samples; for records too long to store: ~0.5 GB per 1000 s)")
    ap.add_argument("--tag", default="", help="suffix of the output file name (e.g. a20 for --set landscape.a=20)")
    args = ap.parse_args(argv)
    scene = load_scene(args.scene, args.overrides)
    options = options_from_mapping(parse_option_items(args.analysis, flag="--analysis-set"))
    true = truth_values(scene)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            t0 = time.perf_counter()
            fits: dict[str, dict] = {}
            if not args.no_truth:
                fits.update(fit_truth(scene, seed, args.duration, args.step, args.threshold))
            if not args.no_bag:
                fits.update(fit_bag(scene, seed, args.duration, Path(tmp), options, args.in_memory))
            for label, f in fits.items():
                rel = {k: (f[k] - true[k]) / true[k] for k in KEYS}
                a_err = math.sqrt(2 / (true["a"] * f["L"])) if f.get("L") else math.nan
                rows.append({"seed": seed, "stage": label, **{k: f[k] for k in KEYS},
                             **{f"rel_{k}": rel[k] for k in KEYS}, "L": f.get("L"), "a_rel_expected": a_err,
                             "errors": f.get("errors", {})})
                print(f"seed {seed:3d} {label:20s} " + " ".join(f"{k} {100 * rel[k]:+6.1f}%" for k in KEYS)
                      + f"   L {f.get('L', math.nan):.1f} rad (a: +-{100 * a_err:.0f}% expected)", flush=True)
            print(f"seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)
    summary = {}
    for stage in sorted({r["stage"] for r in rows}):
        sel = [r for r in rows if r["stage"] == stage]
        summary[stage] = {k: {"mean_rel": float(np.mean([r[f"rel_{k}"] for r in sel])),
                              "std_rel": float(np.std([r[f"rel_{k}"] for r in sel], ddof=1)) if len(sel) > 1
                              else math.nan} for k in KEYS}
        print(f"{stage:20s} " + " ".join(f"{k} {100 * v['mean_rel']:+6.1f}% (sd {100 * v['std_rel']:.1f}%)"
                                          for k, v in summary[stage].items()))
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / f"recovery_{args.scene}{'_' + args.tag if args.tag else ''}.json"
    out.write_text(json.dumps({"scene": args.scene, "duration": args.duration, "overrides": args.overrides,
                               "analysis": args.analysis,
                               "true": true, "rows": rows, "summary": summary}, indent=1, default=float) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
