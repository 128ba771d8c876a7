"""Calibration of the analysis' uncertainties: coverage of the 95 % intervals over seeds, against known truth.

For every quantity with a known truth, many independent seeds of a record
are analysed and the table reports, at two record lengths (in correlation
angles 1/a): how many seeds resolved the estimate, the fraction whose
reported interval ``X_ci`` covers the truth (target 85-99 %), and the mean
and rms of (X - truth) / X_err (bias against the reported error; rms 1 for
honest errors).

Cases (``shear_cell.analysis.calibration`` documents the synthetic ones):

* ``landscape``: a Gamma(10) series with correlation exp(-a dphi) (the
  ``gamma`` landscape law) fed to the torque, correlation, sum-variable and
  spectrum stages;
* ``events``: correlated slip events (Weibull durations, Pareto sizes, one
  OU process in angle modulating rate and values) fed to the event stage;
* ``likelihood``: tau_d(v) + OU + white noise with an exogenous velocity, the
  friction likelihood with its block sandwich;
* ``recovery`` (slow): the ``recovery`` scene simulated through the encoder
  model in memory (``offline.simulate_encoder``) and analysed by the whole
  pipeline with the bootstrap bias correction: tau0, gamma, omega0, D, a of
  the likelihood, and velocity.mean against omega_D.

Usage::

    nice -n 10 python bench/bench_calibration.py [--cases landscape events likelihood recovery]
        [--seeds 200] [--likelihood-seeds 60] [--lengths 30 150] [--recovery-seeds 20]
        [--recovery-durations 2000 8000]
        [--jobs 2] [--smoke] [--report DIR]
"""
from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import benchlib

from shear_cell.analysis.calibration import CASES, Coverage, Trial, coverage
from shear_cell.analysis.pipeline import analyze_simulated
from shear_cell.analysis.results import Estimate
from shear_cell.offline import simulate_encoder
from shear_cell.scenes import load_scene

BENCH_PROTOCOL = 1
#: trials taken from the cache and run by the last :func:`run` (for the report's text)
RUN_COUNTS: dict[str, int] = {"cached": 0, "run": 0}
RECOVERY_KEYS = ("friction.tau0", "friction.gamma", "friction.omega0", "stochastic_torque.likelihood.D",
                 "stochastic_torque.likelihood.a", "velocity.mean")


def recovery_case(seed: int, *, record: float) -> Trial:
    """The ``recovery`` scene for ``record`` s through the whole pipeline (in memory, bias correction on)."""
    scene = load_scene("recovery", ["integrator.dt=0.001"])
    res = analyze_simulated(scene, seed, record, simulate=simulate_encoder)
    st = res.stages
    fr, lk = st.friction.friction, st.friction.likelihood
    est: dict[str, Estimate] = {"friction.tau0": fr["tau0"], "friction.gamma": fr["gamma"],
                                "friction.omega0": fr["omega0"], "stochastic_torque.likelihood.D": lk["D"],
                                "stochastic_torque.likelihood.a": lk["a"], "velocity.mean": st.velocity.mean}
    f, ls = scene.friction, scene.landscape
    truth = {"friction.tau0": f.tau0, "friction.gamma": f.gamma, "friction.omega0": f.omega0,
             "stochastic_torque.likelihood.D": ls.D, "stochastic_torque.likelihood.a": ls.a,
             "velocity.mean": scene.drive.omega}
    return Trial(est, truth)


def _one(job: tuple[str, int, float]) -> tuple[str, float, Trial | str, float]:
    """One trial; a crash is returned as its message (counted and listed, never hidden)."""
    case, seed, record = job
    fn: Callable[..., Trial] = recovery_case if case == "recovery" else CASES[case]
    t0 = time.perf_counter()
    try:
        trial: Trial | str = fn(seed, record=record)
    except Exception as err:  # a long benchmark reports a crashed seed instead of dying
        trial = f"seed {seed}: {type(err).__name__}: {err}"
    return case, record, trial, time.perf_counter() - t0


def _dump(case: str, seed: int, record: float, trial: Trial | str, dt: float) -> str:
    if isinstance(trial, str):
        body: Any = trial
    else:
        body = {"truth": trial.truth, "estimates": {k: [e.value, e.err, list(e.ci), e.validity.code]
                                                    for k, e in trial.estimates.items()}}
    return json.dumps({"case": case, "seed": seed, "record": record, "dt": dt, "trial": body}) + "\n"


def _load(line: str) -> tuple[tuple[str, int, float], tuple[str, float, Trial | str, float]]:
    d = json.loads(line)
    body = d["trial"]
    trial: Trial | str = body
    if isinstance(body, dict):
        est = {k: (Estimate.make(v, e, (c[0], c[1]), "block_bootstrap") if code is None else
                   Estimate.unresolved(code, "")) for k, (v, e, c, code) in body["estimates"].items()}
        trial = Trial(est, body["truth"])
    return (d["case"], d["seed"], d["record"]), (d["case"], d["record"], trial, d["dt"])


def run(jobs: list[tuple[str, int, float]], n_proc: int, cache: Path | None = None
        ) -> dict[tuple[str, float], tuple[list[Trial], float, list[str]]]:
    """Run every (case, seed, record) job on ``n_proc`` processes: per (case, record) the trials, the CPU
    seconds and the crashes. With ``cache`` (a JSON-lines file) each finished trial is appended and the
    trials already there are not run again (an interrupted run resumes)."""
    out: dict[tuple[str, float], tuple[list[Trial], float, list[str]]] = {}
    done: dict[tuple[str, int, float], tuple[str, float, Trial | str, float]] = {}
    if cache is not None and cache.is_file():
        for line in cache.read_text().splitlines():
            key, val = _load(line)
            done[key] = val
    todo = [j for j in jobs if j not in done]
    results = [done[j] for j in jobs if j in done]
    print(f"bench_calibration: {len(results)} of {len(jobs)} trials from the cache, {len(todo)} to run", flush=True)
    RUN_COUNTS.update(cached=len(results), run=len(todo))
    fh = cache.open("a") if cache is not None else None
    try:
        if n_proc > 1:
            with ProcessPoolExecutor(n_proc) as ex:
                for job, res in zip(todo, ex.map(_one, todo), strict=True):
                    results.append(res)
                    if fh is not None:
                        fh.write(_dump(job[0], job[1], job[2], res[2], res[3]))
                        fh.flush()
        else:
            for job in todo:
                res = _one(job)
                results.append(res)
                if fh is not None:
                    fh.write(_dump(job[0], job[1], job[2], res[2], res[3]))
                    fh.flush()
    finally:
        if fh is not None:
            fh.close()
    for case, record, trial, dt in results:
        trials, t, crashed = out.get((case, record), ([], 0.0, []))
        if isinstance(trial, str):
            crashed = [*crashed, trial]
            print(f"{case} {record:g}: CRASHED {trial}", flush=True)
        else:
            trials = [*trials, trial]
        out[(case, record)] = (trials, t + dt, crashed)
    return out


def _figure(rows: list[dict[str, Any]], report: Path | None) -> str:
    if report is None or not rows:
        return ""
    import matplotlib as mpl

    mpl.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({f"{r['case']}: {r['quantity']}" for r in rows})
    lengths = sorted({r["length_label"] for r in rows})
    fig, ax = plt.subplots(figsize=(9, 0.28 * len(labels) + 1.5))
    for j, ln in enumerate(lengths):
        y, x = [], []
        for i, lab in enumerate(labels):
            for r in rows:
                if f"{r['case']}: {r['quantity']}" == lab and r["length_label"] == ln and r["resolved"]:
                    y.append(i + 0.3 * (j - 0.5))
                    x.append(100 * r["covered"])
        ax.plot(x, y, "o", ms=4, label=ln)
    ax.axvspan(85, 99, color="0.9", label="target 85-99 %")
    ax.axvline(95, color="0.6", lw=0.5)
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_xlabel("coverage of the 95 % interval (%)")
    ax.set_xlim(40, 101)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    link = benchlib.save_figure(fig, report, "bench_calibration.png", "coverage per quantity")
    plt.close(fig)
    return link


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--cases", nargs="+", default=["landscape", "events", "likelihood", "recovery"],
                    choices=[*CASES, "recovery"])
    ap.add_argument("--seeds", type=int, default=200, help="seeds per synthetic case and length")
    ap.add_argument("--likelihood-seeds", type=int, default=60, help="seeds of the likelihood case per length")
    ap.add_argument("--lengths", type=float, nargs=2, default=[30.0, 150.0],
                    help="record lengths of the synthetic cases (correlation angles)")
    ap.add_argument("--recovery-seeds", type=int, default=20)
    ap.add_argument("--recovery-durations", type=float, nargs=2, default=[2000.0, 8000.0],
                    help="simulated seconds of the recovery records (the plate travels 0.005 rad/s x T: "
                         "2000 s = 10 rad = 20 correlation angles at a = 2)")
    ap.add_argument("--jobs", type=int, default=2, help="processes (at most 2 on a shared 2-core machine)")
    ap.add_argument("--out", type=Path, default=Path("bench/out"))
    ap.add_argument("--fresh", action="store_true",
                    help="ignore the trials cached in OUT/bench_calibration_trials.jsonl (after a code change)")
    args = ap.parse_args(argv)
    if args.smoke:
        args.seeds, args.likelihood_seeds, args.lengths, args.recovery_seeds = 3, 2, [30.0, 60.0], 1
        args.recovery_durations = [300.0, 600.0]
    jobs: list[tuple[str, int, float]] = []
    for case in args.cases:
        lens = args.recovery_durations if case == "recovery" else args.lengths
        n = {"recovery": args.recovery_seeds, "likelihood": args.likelihood_seeds}.get(case, args.seeds)
        jobs += [(case, s, float(ln)) for ln in lens for s in range(1, n + 1)]
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    cache = None if args.smoke else args.out / "bench_calibration_trials.jsonl"
    if cache is not None and args.fresh and cache.exists():
        cache.unlink()
    results = run(jobs, max(1, min(args.jobs, 2)), cache)
    wall = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    crashes: list[str] = []
    for (case, record), (trials, cpu, crashed) in sorted(results.items()):
        label = f"{record:g} s" if case == "recovery" else f"{record:g} phi_c"
        crashes += [f"{case} {label} {c}" for c in crashed]
        for c in coverage(trials):
            rows.append({"case": case, "record": record, "length_label": label, "cpu_s": cpu, **_row(c)})
            print(f"{case:10s} {label:>10s} {c.quantity:40s} resolved {c.resolved:3d}/{c.seeds:3d} covered "
                  f"{100 * c.covered:5.1f} %  mean z {c.mean_z:+.2f}  rms z {c.rms_z:.2f}  {c.codes}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_calibration.json").write_text(json.dumps({"rows": rows, "wall_s": wall, "crashes": crashes},
                                                                indent=1) + "\n")
    table = benchlib.md_table(
        ["case", "record", "quantity", "resolved / seeds", "coverage %", "mean z", "rms z", "not resolved"],
        [[r["case"], r["length_label"], r["quantity"], f"{r['resolved']} / {r['seeds']}",
          100 * r["covered"] if r["resolved"] else math.nan, r["mean_z"], r["rms_z"],
          ", ".join(f"{k} {v}" for k, v in r["codes"].items())] for r in rows], digits=3)
    cpu = {f"{c} {r:g}": round(t, 1) for (c, r), (_, t, _) in sorted(results.items())}
    crash_text = ("\n\nCrashed seeds (not in the table): " + "; ".join(crashes)) if crashes else ""
    body = (f"Coverage of the reported 95 % intervals over independent seeds, against known truth; target "
            f"85-99 % and |mean z| small. `record` is in correlation angles 1/a (synthetic cases) or in "
            f"simulated seconds (`recovery`: a = 2, drive 0.005 rad/s, so 2000 s ~ 20 and 8000 s ~ 80 "
            f"correlation angles). Wall time {wall:.0f} s on {min(args.jobs, 2)} processes, "
            f"{RUN_COUNTS['cached']} of {RUN_COUNTS['cached'] + RUN_COUNTS['run']} trials from the cache "
            f"(`OUT/bench_calibration_trials.jsonl`, written by the runs that made them); seconds per case and "
            f"length, summed over its trials as they ran: {cpu}.{crash_text}\n\n{table}\n\n"
            f"{_figure(rows, args.report)}\n")
    benchlib.write_section(args.report, __file__, "Calibration of the uncertainties (bench_calibration)", body)
    return 0


def _row(c: Coverage) -> dict[str, Any]:
    return {"quantity": c.quantity, "seeds": c.seeds, "resolved": c.resolved, "covered": c.covered,
            "mean_z": c.mean_z, "rms_z": c.rms_z, "codes": c.codes}


if __name__ == "__main__":
    raise SystemExit(main())
