"""What accuracy costs: work-precision of the slip schemes, and solve_ivp at equal accuracy.

Two parts, every run timed by process CPU time in this one process:

1. Deterministic stick-slip (``deterministic`` scene): each scheme (euler,
   rk2, rk4, rk8) over a ladder of dt against scipy ``solve_ivp`` DOP853 with
   event detection at rtol 1e-12 (closed-form sticks): the largest error of
   the slip durations, slip sizes and of the plate angle along the run.
   Measured orders. Then what a user would write instead -- ``solve_ivp``
   (RK45, DOP853) with the same events over a ladder of rtol -- and two
   speed ratios, each side doing what a user who wants those quantities
   would do: at equal slip-duration and slip-size error (solve_ivp without
   dense output, our simulator with the least output the API allows:
   samples at 0 and the end only), and at equal trajectory error (100 Hz
   samples on both sides: solve_ivp's dense output, our output.rate).
2. Stochastic ``paper`` scene on one fixed landscape (one seed): strong
   error of the first slips' sizes against the finest run (rk4 at
   1.25e-5 s) on the same landscape; weak errors over a long run (event
   rate, mean slip duration and size, the duration distribution's
   Kolmogorov-Smirnov distance, mean velocity) against the finest run, with
   the noise floor of two converged runs on the same landscape; solve_ivp
   (RK45, no dense output) with the landscape as a Python callable at equal
   strong error, against our events-only runs.

Usage::

    python bench/work_precision.py [--smoke] [--report DIR] [--weak-duration 2000]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import benchlib

from shear_cell.errors import AnalysisError
from shear_cell.plate.convergence import (
    StickSlipRun,
    reference_stick_slip,
    simulate_stick_slip,
    stick_slip_errors,
)
from shear_cell.plate.kernels import STAGES
from shear_cell.plate.landscape import Landscape
from shear_cell.plate.simulator import max_dt
from shear_cell.scenes import load_scene
from shear_cell.scenes.spec import Scene, SchemeName

BENCH_PROTOCOL = 1
SCHEMES = ("euler", "rk2", "rk4", "rk8")
#: measured orders use errors at least this factor above the rounding floor (over the schemes, the smallest
#: median error of a scheme's three finest runs: :func:`_orders`)
FLOOR_FACTOR = 10.0
#: fewest such runs an order is fitted to
MIN_ORDER_POINTS = 3
SEED = 5
WEAK_KEYS = ("strong_rel_err", "rate_per_s_rel_err", "mean_duration_s_rel_err", "mean_size_rad_rel_err",
             "duration_ks", "big_rate_per_s_rel_err", "big_mean_duration_s_rel_err", "mean_velocity_err")


def _slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x over the finite, resolved points."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if b > 1e-13 and math.isfinite(b)]
    if len(pts) < 2:
        return math.nan
    return float(np.polyfit(np.log([p[0] for p in pts]), np.log([p[1] for p in pts]), 1)[0])


def _orders(rows: list[dict]) -> tuple[dict, dict, dict]:
    """Measured orders of each scheme (slope of log error vs log dt; NaN from fewer than MIN_ORDER_POINTS
    points), the points used, and the rounding floor of each quantity (over the schemes, the smallest median
    error of a scheme's three finest runs: where the errors stop falling and scatter): runs with a trajectory
    error below 1e-3 rad and an error at least FLOOR_FACTOR x the floor."""
    metrics = ("duration_err_s", "size_err_rad", "trajectory_err_rad")
    floors = {}
    for m in metrics:
        finest = [sorted((x for x in rows if x["scheme"] == sc), key=lambda x: x["dt_s"])[:3] for sc in SCHEMES]
        floors[m] = min(float(np.median([x[m] for x in f])) for f in finest if f)
    orders: dict[str, dict[str, float]] = {}
    points: dict[str, dict[str, int]] = {}
    for scheme in SCHEMES:
        r = [x for x in rows if x["scheme"] == scheme and x["trajectory_err_rad"] < 1e-3]
        orders[scheme], points[scheme] = {}, {}
        for m in metrics:
            above = [x for x in r if x[m] >= FLOOR_FACTOR * floors[m]]
            points[scheme][m] = len(above)
            orders[scheme][m] = (_slope([x["dt_s"] for x in above], [x[m] for x in above])
                                 if len(above) >= MIN_ORDER_POINTS else math.nan)
    return orders, points, floors


def _cheapest(rows: list[dict], cost: str, bounds: dict[str, float]) -> dict | None:
    """The row of least ``cost`` among those with every ``bounds`` key <= its bound, or None."""
    ok = [r for r in rows if all(r[k] <= b for k, b in bounds.items())]
    return min(ok, key=lambda r: r[cost]) if ok else None


def ivp_events(scene: Scene, t_end: float, *, landscape: Callable[[float], float] | None = None,
               method: str = "RK45", rtol: float = 1e-6, atol: float = 1e-9) -> StickSlipRun:
    """The slips of ``scene`` by ``solve_ivp`` with the stop event and no dense output (closed-form sticks):
    what a user who wants only the slip events would write
    (:func:`~shear_cell.plate.convergence.reference_stick_slip` with ``dense_output=False``)."""
    return reference_stick_slip(scene, t_end, landscape=landscape, method=method, rtol=rtol, atol=atol,
                                dense_output=False)


def events_only(scene: Scene, t_end: float, *, seed: int = 0, scheme: SchemeName, dt: float) -> StickSlipRun:
    """Our slips with the least output the API allows: ``output.rate = 1 / t_end`` (samples at 0 and t_end).

    A lower rate would put the last sample before ``t_end`` and the run
    would stop there; the steps do not depend on the rate, so the slips are
    bitwise those of a run at any other rate.
    """
    run = simulate_stick_slip(scene, t_end, seed=seed, scheme=scheme, dt=dt, sample_rate=1.0 / t_end)
    if run.t.size != 2 or run.t[-1] != t_end:
        raise AnalysisError(f"events-only run has samples {run.t} (expected 0 and {t_end} s)")
    return run


def _same_slips(a: StickSlipRun, b: StickSlipRun) -> bool:
    """Bitwise-equal slip records (times and angles of every detachment and stop)."""
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("t_detach", "t_stop", "phi_detach", "phi_stop"))


def _evaluation_cause(ivp: list[dict]) -> str:
    """The measured cause of the events speed ratio: CPU per right-hand-side evaluation on both sides, how
    many more evaluations our fixed-step runs need where the ratio is lowest and highest, and the ratio
    without rk8."""
    pts = [r for r in ivp if math.isfinite(r["events_ratio"]) and r["events_evaluations"] > 0
           and r["ours_events_evaluations"] > 0]
    if not pts:
        return "Cost per right-hand-side evaluation: not resolved (no comparable point)."
    theirs = float(np.median([r["events_cpu_s"] / r["events_evaluations"] for r in pts]))
    ours = float(np.median([r["ours_events_cpu_s"] / r["ours_events_evaluations"] for r in pts]))
    low = min(pts, key=lambda r: r["events_ratio"])
    high = max(pts, key=lambda r: r["events_ratio"])

    def more(r: dict) -> str:
        return (f"{r['ours_events_evaluations'] / r['events_evaluations']:.3g} at {r['method']} rtol "
                f"{r['rtol']:g} (ratio {r['events_ratio']:.3g}x, ours {r['ours_events_scheme']} s)")

    pts4 = [r for r in ivp if math.isfinite(r["events_ratio_order4"])]
    o4 = [r["events_ratio_order4"] for r in pts4]
    without = (f"Without rk8 (the schemes up to rk4, side by side in this run) the ratio is {min(o4):.3g}-"
               f"{max(o4):.3g}x (median {np.median(o4):.3g}x), lowest at "
               f"{min(pts4, key=lambda r: r['events_ratio_order4'])['method']} rtol "
               f"{min(pts4, key=lambda r: r['events_ratio_order4'])['rtol']:g}." if pts4
               else "Without rk8: not resolved (no comparable point).")
    return (f"Why the ratio is what it is (measured in the same runs): one right-hand-side evaluation "
            f"costs solve_ivp {theirs * 1e6:.3g} us (median; a Python callback and its step control) and our "
            f"kernel {ours * 1e9:.3g} ns (CPU over stages x steps of the slips, a lower bound on our evaluations), "
            f"{theirs / ours:.3g}x less. The speed ratio is that factor divided by the ratio of our evaluations to "
            f"solve_ivp's for the same error: {more(high)}; {more(low)}. At tight tolerances solve_ivp's "
            "adaptive order 8 takes long steps; rk8 (the same order-8 formula at a fixed step of at most T/10, 12 "
            f"evaluations a step) matches it there. {without}")


def _evaluations(run: StickSlipRun, scheme: str, dt: float) -> int:
    """Right-hand-side evaluations of our run: stages x steps of its slips (each slip ceil(duration / dt)
    steps; the stop finder's retakes of the last step are not counted, so this is a lower bound)."""
    return STAGES[scheme] * int(np.sum(np.ceil(run.durations / dt)))


#: every timed configuration (ours and solve_ivp alike) runs at least MIN_REPS times and until its
#: runs add up to BUDGET_S of CPU (at most MAX_REPS); its cost is the fastest run
MIN_REPS, MAX_REPS, BUDGET_S = 3, 100, 0.3


def _median_range(xs: list[float]) -> str:
    """'median Mx (range A-Bx)' of the finite values, in words."""
    v = [x for x in xs if math.isfinite(x)]
    return f"median {np.median(v):.3g}x (range {min(v):.3g}-{max(v):.3g}x)" if v else "not resolved"


def _where_100x(pts: list[dict], key: str) -> str:
    """The rtols of each method at which ``key`` (a speed ratio) is >= 100x, in words."""
    ok = {m: ", ".join(format(x["rtol"], "g") for x in pts if x["method"] == m and x[key] >= 100)
          for m in ("RK45", "DOP853")}
    return "; ".join(f"{m} rtol {r or 'none'}" for m, r in ok.items())


def _best_of(f: Callable[[], StickSlipRun], smoke: bool) -> StickSlipRun:
    """The fastest of repeated runs of ``f``: the same rule for both sides of every comparison."""
    runs = [f()]
    while not smoke and len(runs) < MAX_REPS and (len(runs) < MIN_REPS or sum(r.cpu for r in runs) < BUDGET_S):
        runs.append(f())
    return min(runs, key=lambda r: r.cpu)


def deterministic(smoke: bool) -> dict:
    scene = load_scene("deterministic", ["output.rate=100"])
    t_end = 70.0 if smoke else 300.0
    ref = reference_stick_slip(scene, t_end)
    top = max_dt(scene, "rk4")
    # dt = top / sqrt(2)**k: rk4's error 4x apart; k < 0 only for rk8 (its largest step is T/10, rk4's T/20)
    ks = (-2, 0, 6) if smoke else tuple(range(-2, 17))
    rows = []
    for scheme in SCHEMES:
        for k in ks:
            dt = top / math.sqrt(2.0) ** k
            if dt > max_dt(scene, scheme) * (1.0 + 1e-12):
                continue
            dt = min(dt, max_dt(scene, scheme))  # rk8's T/10 = 2 (T/20) up to rounding
            run = _best_of(lambda scheme=scheme, dt=dt: simulate_stick_slip(scene, t_end, scheme=scheme, dt=dt),
                           smoke)
            ev = _best_of(lambda scheme=scheme, dt=dt: events_only(scene, t_end, scheme=scheme, dt=dt), smoke)
            if not _same_slips(run, ev):
                raise AnalysisError(f"{scheme} dt={dt}: the events-only run's slips differ from the 100 Hz run's")
            e = stick_slip_errors(run, ref)
            rows.append({"scheme": scheme, "dt_s": dt, "cpu_s": run.cpu, "events_cpu_s": ev.cpu,
                         "evaluations": _evaluations(ev, scheme, dt),
                         "duration_err_s": e["duration_s"], "size_err_rad": e["size_rad"],
                         "trajectory_err_rad": e["trajectory_rad"], "slips": run.t_stop.size})
            print(f"det {scheme:5s} dt={dt:.3e} cpu={run.cpu:.4f} events cpu={ev.cpu:.5f} "
                  f"traj={e['trajectory_rad']:.2e}", flush=True)
    orders, order_points, floors = _orders(rows)
    ivp = []
    rtols = (1e-4, 1e-6) if smoke else (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
    for method in ("RK45", "DOP853"):
        for rtol in rtols:
            opts = {"method": method, "rtol": rtol, "atol": rtol * 1e-3}
            run = _best_of(lambda opts=opts: reference_stick_slip(scene, t_end, **opts), smoke)
            evr = _best_of(lambda opts=opts: ivp_events(scene, t_end, **opts), smoke)
            if not _same_slips(run, evr):
                raise AnalysisError(f"solve_ivp {method} rtol={rtol}: slips differ without dense output")
            e = stick_slip_errors(run, ref)
            traj_row = _cheapest(rows, "cpu_s", {"trajectory_err_rad": e["trajectory_rad"]})
            best = traj_row["cpu_s"] if traj_row is not None else math.nan
            # the slip events: the cheapest events-only run with its duration AND size errors at most solve_ivp's
            ev_bounds = {"duration_err_s": e["duration_s"], "size_err_rad": e["size_rad"]}
            ev_row = _cheapest(rows, "events_cpu_s", ev_bounds)
            best_ev = ev_row["events_cpu_s"] if ev_row is not None else math.nan
            # the same without rk8 (what the ratio was with the schemes up to order 4)
            low_rows = [x for x in rows if x["scheme"] != "rk8"]
            ev4 = _cheapest(low_rows, "events_cpu_s", ev_bounds)
            tr4 = _cheapest(low_rows, "cpu_s", {"trajectory_err_rad": e["trajectory_rad"]})
            ivp.append({"method": method, "rtol": rtol, "cpu_s": run.cpu, "events_cpu_s": evr.cpu,
                        "trajectory_err_rad": e["trajectory_rad"], "duration_err_s": e["duration_s"],
                        "size_err_rad": e["size_rad"], "ours_cpu_s": best,
                        "ratio": run.cpu / best if best > 0 else math.nan, "ours_events_cpu_s": best_ev,
                        "events_ratio": evr.cpu / best_ev if best_ev > 0 else math.nan,
                        "events_evaluations": evr.evaluations,
                        "ours_events_evaluations": ev_row["evaluations"] if ev_row is not None else -1,
                        "ours_events_scheme": f"{ev_row['scheme']} {ev_row['dt_s']:.3g}" if ev_row is not None else "",
                        "ours_scheme": f"{traj_row['scheme']} {traj_row['dt_s']:.3g}" if traj_row is not None else "",
                        "events_ratio_order4": evr.cpu / ev4["events_cpu_s"] if ev4 is not None else math.nan,
                        "ratio_order4": run.cpu / tr4["cpu_s"] if tr4 is not None else math.nan})
            print(f"det solve_ivp {method} rtol={rtol:g} cpu={run.cpu:.3f} events cpu={evr.cpu:.3f} "
                  f"traj={e['trajectory_rad']:.2e} dur={e['duration_s']:.2e} size={e['size_rad']:.2e} "
                  f"ratio={ivp[-1]['ratio']:.3g} events ratio={ivp[-1]['events_ratio']:.3g}", flush=True)
    return {"scene": "deterministic", "t_end": t_end, "ref_cpu_s": ref.cpu, "ref_slips": int(ref.t_stop.size),
            "rows": rows, "orders": orders, "order_points": order_points, "floors": floors, "solve_ivp": ivp}


#: second event definition: slips of at least this size (rad), without the creep micro-slips
BIG_SLIP = 1e-4


def _weak_stats(run: StickSlipRun, t_end: float, omega: float) -> dict[str, float]:
    d = run.durations
    big = run.sizes >= BIG_SLIP
    return {"rate_per_s": d.size / t_end, "mean_duration_s": float(np.mean(d)) if d.size else math.nan,
            "mean_size_rad": float(np.mean(run.sizes)) if d.size else math.nan,
            "big_rate_per_s": float(np.count_nonzero(big)) / t_end,
            "big_mean_duration_s": float(np.mean(d[big])) if np.any(big) else math.nan,
            "mean_velocity_ratio": float((run.phi[-1] - run.phi[0]) / (run.t[-1] - run.t[0]) / omega)}


def _ks(a: np.ndarray, b: np.ndarray) -> float:
    if a.size == 0 or b.size == 0:
        return math.nan
    grid = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(np.sort(a), grid, side="right") / a.size
    fb = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.max(np.abs(fa - fb)))


def _weak_errors(run: StickSlipRun, ref: StickSlipRun, t_end: float, omega: float) -> dict[str, float]:
    a, b = _weak_stats(run, t_end, omega), _weak_stats(ref, t_end, omega)
    out = {f"{k}_rel_err": abs(a[k] / b[k] - 1.0)
           for k in ("rate_per_s", "mean_duration_s", "mean_size_rad", "big_rate_per_s", "big_mean_duration_s")}
    out["mean_velocity_err"] = abs(a["mean_velocity_ratio"] - b["mean_velocity_ratio"])
    out["duration_ks"] = _ks(run.durations, ref.durations)
    return out


def _strong(run: StickSlipRun, ref: StickSlipRun, n: int) -> float:
    k = min(n, run.t_stop.size, ref.t_stop.size)
    if k == 0:
        return math.nan
    return float(np.max(np.abs(run.sizes[:k] - ref.sizes[:k])) / np.mean(ref.sizes[:k]))


def _py_landscape(scene: Scene) -> Callable[[float], float]:
    """tau_s(phi) of the seed-SEED landscape as a Python callable of one angle (what solve_ivp calls)."""
    ls = Landscape(scene.landscape, SEED)
    return lambda phi: float(ls(phi))


def stochastic(smoke: bool, weak_duration: float) -> dict:
    scene: Scene = load_scene("paper", ["output.rate=10"])
    omega = scene.drive.omega
    t_strong = 80.0  # the first slips: after a few, runs part ways (a near-stop decides differently)
    t_weak = 60.0 if smoke else weak_duration
    n_strong = 3
    dt_ref = 1e-4 if smoke else 1.25e-5
    dts = (4e-4,) if smoke else (8e-4, 4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)
    ref_strong = simulate_stick_slip(scene, t_strong, seed=SEED, scheme="rk4", dt=dt_ref)
    ref_weak = simulate_stick_slip(scene, t_weak, seed=SEED, scheme="rk4", dt=dt_ref)
    twin = simulate_stick_slip(scene, t_weak, seed=SEED, scheme="rk4", dt=dt_ref * (1 - 1e-3))
    floor = _weak_errors(twin, ref_weak, t_weak, omega)
    floor["strong_rel_err"] = _strong(simulate_stick_slip(scene, t_strong, seed=SEED, scheme="rk4",
                                                          dt=dt_ref * (1 - 1e-3)), ref_strong, n_strong)
    rows = []
    for scheme in SCHEMES:
        for dt in dts:
            strong = _strong(simulate_stick_slip(scene, t_strong, seed=SEED, scheme=scheme, dt=dt), ref_strong,
                             n_strong)
            run = simulate_stick_slip(scene, t_weak, seed=SEED, scheme=scheme, dt=dt)
            row = {"scheme": scheme, "dt_s": dt, "cpu_s": run.cpu, "cpu_per_sim_s": run.cpu / t_weak,
                   "strong_rel_err": strong, "slips": int(run.t_stop.size),
                   **_weak_errors(run, ref_weak, t_weak, omega)}
            rows.append(row)
            print(f"sto {scheme:5s} dt={dt:.1e} cpu={run.cpu:.2f} strong={strong:.2e} "
                  f"rate={row['rate_per_s_rel_err']:.3f} ks={row['duration_ks']:.3f}", flush=True)
    orders = {s: _slope([r["dt_s"] for r in rows if r["scheme"] == s],
                        [r["strong_rel_err"] for r in rows if r["scheme"] == s]) for s in SCHEMES}
    ivp = []
    for rtol in ((1e-4,) if smoke else (1e-3, 1e-4, 1e-5)):
        # a fresh landscape for every run (built before the timing starts): no run reuses another's draws
        run = _best_of(lambda rtol=rtol: ivp_events(scene, t_strong, landscape=_py_landscape(scene), method="RK45",
                                                    rtol=rtol, atol=rtol * 1e-3), smoke)
        err = _strong(run, ref_strong, n_strong)
        # the two of our configurations at most this error that were cheapest in the weak-error runs, retimed
        cand = sorted((r for r in rows if r["strong_rel_err"] <= err), key=lambda r: r["cpu_per_sim_s"])[:2]
        ours = [_best_of(lambda r=r: events_only(scene, t_strong, seed=SEED, scheme=r["scheme"], dt=r["dt_s"]),
                         smoke).cpu for r in cand]
        best = min(ours) if ours else math.nan
        ivp.append({"method": "RK45", "rtol": rtol, "cpu_s": run.cpu, "strong_rel_err": err, "ours_cpu_s": best,
                    "ratio": run.cpu / best if best > 0 else math.nan, "slips": int(run.t_stop.size)})
        print(f"sto solve_ivp RK45 rtol={rtol:g} cpu={run.cpu:.2f} strong={err:.2e}", flush=True)
    return {"scene": "paper", "seed": SEED, "t_strong": t_strong, "t_weak": t_weak, "n_strong": n_strong,
            "dt_ref": dt_ref, "ref_cpu_s": ref_weak.cpu, "ref_slips": int(ref_weak.t_stop.size),
            "noise_floor": floor, "rows": rows, "strong_orders": orders, "solve_ivp": ivp}


def _det_panel(ax: Any, det: dict, cpu_key: str, err_key: str, ivp_label: str) -> None:
    """One work-precision panel of the deterministic scene: each scheme's dt ladder and solve_ivp's rtol ladder."""
    for scheme in SCHEMES:
        r = [x for x in det["rows"] if x["scheme"] == scheme]
        order = det["orders"][scheme][err_key]
        ax.loglog([x[cpu_key] for x in r], [max(x[err_key], 1e-16) for x in r], "o-",
                  label=f"{scheme} (order {'n/a' if math.isnan(order) else format(order, '.2f')})")
    for method in ("RK45", "DOP853"):
        r = [x for x in det["solve_ivp"] if x["method"] == method]
        ax.loglog([x[cpu_key] for x in r], [max(x[err_key], 1e-16) for x in r], "s--",
                  label=f"solve_ivp {method}, {ivp_label}")


def _figure(det: dict, sto: dict, report: Path | None) -> str:
    import matplotlib as mpl

    mpl.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    ax = axes[0]
    _det_panel(ax, det, "cpu_s", "trajectory_err_rad", "rtol ladder")
    ax.set_xlabel("CPU time (s)")
    ax.set_ylabel("max plate-angle error (rad)")
    ax.set_title(f"deterministic stick-slip, {det['t_end']:g} s ({det['ref_slips']} slips), 100 Hz")
    ax.legend(fontsize=8)
    ax = axes[1]
    _det_panel(ax, det, "events_cpu_s", "duration_err_s", "no dense output")
    ax.set_xlabel("CPU time, slip events only (s)")
    ax.set_ylabel("max slip-duration error (s)")
    ax.set_title("deterministic stick-slip, slip events only")
    ax.legend(fontsize=8)
    ax = axes[2]
    for scheme in SCHEMES:
        r = [x for x in sto["rows"] if x["scheme"] == scheme]
        ax.loglog([x["cpu_s"] * sto["t_strong"] / sto["t_weak"] for x in r],
                  [max(x["strong_rel_err"], 1e-16) for x in r], "o-", label=f"{scheme} strong")
    r = sto["solve_ivp"]
    ax.loglog([x["cpu_s"] for x in r], [max(x["strong_rel_err"], 1e-16) for x in r], "s--",
              label="solve_ivp RK45")
    ax.axhline(max(sto["noise_floor"]["strong_rel_err"], 1e-16), color="gray", lw=0.8, ls=":",
               label="two converged runs")
    ax.set_xlabel(f"CPU time for {sto['t_strong']:g} s (s)")
    ax.set_ylabel(f"error of the first {sto['n_strong']} slip sizes / their mean")
    ax.set_title("paper scene, one landscape")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return benchlib.save_figure(fig, report, "work_precision.png", "work-precision")


def _recommend(sto: dict) -> tuple[dict | None, str]:
    """Cheapest (scheme, dt) whose weak errors are within 2x the noise floor (and 5 % absolute)."""
    floor = sto["noise_floor"]
    keys = ("rate_per_s_rel_err", "mean_duration_s_rel_err", "mean_size_rad_rel_err", "duration_ks",
            "big_rate_per_s_rel_err", "big_mean_duration_s_rel_err")
    best = _cheapest(sto["rows"], "cpu_s", {k: max(2 * floor[k], 0.05) for k in keys})
    if best is None:
        return None, "no configuration is within the noise floor"
    return best, (f"{best['scheme']} at dt = {best['dt_s']:g} s ({best['cpu_per_sim_s'] * 1e3:.3g} ms of CPU "
                  "per simulated second)")


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--weak-duration", type=float, default=10000.0, help="simulated s of the weak-error runs")
    ap.add_argument("--out", type=Path, default=None, help="also write work_precision.json here")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="write the report from the runs of an earlier work_precision.json (no new runs)")
    args = ap.parse_args()
    if args.from_json is not None:
        res = json.loads(args.from_json.read_text())
        det, sto = res["deterministic"], res["stochastic"]
        det["orders"], det["order_points"], det["floors"] = _orders(det["rows"])
    else:
        det = deterministic(args.smoke)
        sto = stochastic(args.smoke, args.weak_duration)
        res = {"deterministic": det, "stochastic": sto}
    for d in (args.report, args.out):
        if d is not None:
            d.mkdir(parents=True, exist_ok=True)
            (d / "work_precision.json").write_text(json.dumps(res, indent=1))
    fig = _figure(det, sto, args.report)
    _best, best_text = _recommend(sto)
    ratios = [x["ratio"] for x in det["solve_ivp"] if math.isfinite(x["ratio"])]
    eratios = [x["events_ratio"] for x in det["solve_ivp"] if math.isfinite(x["events_ratio"])]
    sratios = [x["ratio"] for x in sto["solve_ivp"] if math.isfinite(x["ratio"])]
    o = det["orders"]
    body = [
        (f"Deterministic stick-slip: scene `deterministic` (log law, no landscape), {det['t_end']:g} s "
        f"({det['ref_slips']} slips), output 100 Hz; reference `solve_ivp` DOP853 with the stop event, "
        f"rtol 1e-12, closed-form sticks ({det['ref_cpu_s']:.2f} s CPU). Errors are the largest over all "
        "slips (duration, size) and over all samples (plate angle); CPU is the fastest of repeated runs (at least "
        f"{MIN_REPS}, until they add up to {BUDGET_S:g} s of CPU, at most {MAX_REPS}; the same rule for every "
        "configuration here, solve_ivp's included) with 100 Hz output and, in the column `events only`, of the "
        "same scheme and dt with the least output the API allows (output.rate = 1/duration: samples at 0 and "
        "at the end only); those runs' slips are checked to be bitwise those of the 100 Hz runs (the steps do "
        "not depend on the output rate)."),
        "",
        benchlib.md_table(["scheme", "dt (s)", "CPU, 100 Hz (s)", "CPU, events only (s)", "duration err (s)",
                           "size err (rad)", "trajectory err (rad)"],
                          [[r["scheme"], r["dt_s"], r["cpu_s"], r["events_cpu_s"], r["duration_err_s"],
                            r["size_err_rad"], r["trajectory_err_rad"]] for r in det["rows"]]),
        "",
        ("Measured orders (slope of log error vs log dt over the runs with a trajectory error below 1e-3 rad "
         f"and an error at least {FLOOR_FACTOR:g}x the rounding floor (over the schemes, the smallest median "
         "error of a scheme's three finest runs): "
         f"{det['floors']['duration_err_s']:.2g} s, {det['floors']['size_err_rad']:.2g} rad, "
         f"{det['floors']['trajectory_err_rad']:.2g} rad; runs used in brackets, n/a from fewer than "
         f"{MIN_ORDER_POINTS}): " + "; ".join(
            f"{s} " + " / ".join(("n/a" if math.isnan(o[s][m]) else f"{o[s][m]:.2f}")
                                 + f" ({det['order_points'][s][m]})"
                                 for m in ("duration_err_s", "size_err_rad", "trajectory_err_rad"))
            for s in SCHEMES) + " (duration / size / trajectory). rk8 reaches the floor within three rungs of "
         "its largest step (T/10), too few for a slope of its slip sizes and trajectory; test_integrators checks "
         "its order 8 on the slip durations at T/10 .. T/14."),
        "",
        ("What a user would write instead: `solve_ivp` with the same stop event and closed-form sticks, over "
        "a ladder of rtol (atol = 1e-3 rtol). Two comparisons, each side doing what "
        "a user who wants those quantities would do. **Slip events** (durations and sizes, what the "
        "statistics use): solve_ivp without dense output (its slips are checked to be bitwise those of the "
        "dense run) against the cheapest of our events-only runs whose duration error AND size error are "
        "both at most solve_ivp's. **Trajectory** (plate angle at 100 Hz): solve_ivp with `dense_output` "
        "sampled at 100 Hz against the cheapest of our 100 Hz runs with a trajectory error at most "
        "solve_ivp's."),
        "",
        benchlib.md_table(["method", "rtol", "duration err (s)", "size err (rad)", "CPU, events (s)",
                           "ours, events (s)", "ours (scheme, dt s)", "events ratio", "RHS evals, events",
                           "ours, RHS evals", "events ratio, up to rk4", "trajectory err (rad)",
                           "CPU, dense 100 Hz (s)", "ours, 100 Hz (s)", "ours, 100 Hz (scheme, dt s)",
                           "trajectory ratio", "trajectory ratio, up to rk4"],
                          [[r["method"], r["rtol"], r["duration_err_s"], r["size_err_rad"], r["events_cpu_s"],
                            r["ours_events_cpu_s"], r["ours_events_scheme"], r["events_ratio"],
                            r["events_evaluations"], r["ours_events_evaluations"], r["events_ratio_order4"],
                            r["trajectory_err_rad"], r["cpu_s"], r["ours_cpu_s"], r["ours_scheme"], r["ratio"],
                            r["ratio_order4"]] for r in det["solve_ivp"]]),
        "",
        (f"Speed ratio at equal slip-duration and slip-size error (events): median {np.median(eratios):.3g}x, "
         f"range {min(eratios):.3g}-{max(eratios):.3g}x; >= 100x at "
         f"{_where_100x(det['solve_ivp'], 'events_ratio')}." if eratios
         else "Speed ratio on the slip events: not resolved (no comparable point)."),
        "",
        _evaluation_cause(det["solve_ivp"]),
        "",
        (f"Speed ratio at equal trajectory error (100 Hz samples on both sides): median {np.median(ratios):.3g}x, "
         f"range {min(ratios):.3g}-{max(ratios):.3g}x; >= 100x at {_where_100x(det['solve_ivp'], 'ratio')}. "
         "rk8's samples come from its order-7 dense output (4 evaluations per step with samples); without rk8 "
         f"the ratio is {_median_range([x['ratio_order4'] for x in det['solve_ivp']])}."
         if ratios
         else "Speed ratio on the trajectory: not resolved (no comparable point)."),
        "",
        (f"Stochastic `paper` scene, one landscape (seed {SEED}), output 10 Hz. Strong error: the largest "
        f"error of the first {sto['n_strong']} slip sizes, relative to their mean size, in "
        f"{sto['t_strong']:g} s against rk4 at "
        f"{sto['dt_ref']:g} s on the same landscape (after a few slips the runs part ways: a near-stop of the "
        "plate on the rough landscape is decided differently, so later slips are not comparable one by one). "
        f"Weak errors over {sto['t_weak']:g} s ({sto['ref_slips']} slips in the finest run): relative errors "
        "of the event rate, mean slip duration and size, the Kolmogorov-Smirnov distance of the duration "
        "distributions, and the error of <phi'>/omega_D; slips are the exact intervals of v > 0 (threshold 0), "
        f"and, as a second event definition, only those of size >= {BIG_SLIP:g} rad (no creep micro-slips). "
        "The noise floor is the same comparison between two converged runs (rk4 at the reference dt and "
        "0.1 % below it): differences below it are not resolved."),
        "",
        benchlib.md_table(["scheme", "dt (s)", "CPU per sim. s (ms)", "strong rel err", "rate err", "mean dur err",
                           "mean size err", "KS durations", "rate err, size >= 1e-4", "mean dur err, size >= 1e-4",
                           "<v>/omega err"],
                          [["noise floor", sto["dt_ref"], sto["ref_cpu_s"] / sto["t_weak"] * 1e3,
                            *(sto["noise_floor"][k] for k in WEAK_KEYS)]]
                          + [[r["scheme"], r["dt_s"], r["cpu_per_sim_s"] * 1e3, *(r[k] for k in WEAK_KEYS)]
                             for r in sto["rows"]]),
        "",
        "Measured strong orders (first slip sizes): " + ", ".join(
            f"{s} {v:.2f}" for s, v in sto["strong_orders"].items()) + ".",
        "",
        (f"solve_ivp RK45 with the landscape as a Python callable (`Landscape`), {sto['t_strong']:g} s, "
        "with the stop event and no dense output, against the cheapest of our events-only runs (samples "
        "at 0 and the end only) at equal strong error:"),
        "",
        benchlib.md_table(["rtol", "CPU (s)", "strong rel err", "slips", "ours CPU (s)", "speed ratio"],
                          [[r["rtol"], r["cpu_s"], r["strong_rel_err"], r["slips"], r["ours_cpu_s"], r["ratio"]]
                           for r in sto["solve_ivp"]]),
        "",
        (f"Speed ratio at equal strong error: {', '.join(f'{x:.3g}x' for x in sratios)}." if sratios
         else "Speed ratio on the stochastic scene: not resolved (solve_ivp never reached our coarsest error)."),
        "",
        f"Cheapest configuration whose weak errors are all within twice the noise floor (or 5 %): {best_text}.",
        "",
        fig,
    ]
    targets = []
    events_how = "durations and sizes; solve_ivp without dense output, ours with samples at 0 and the end only"
    for what, key, rs, how in (("slip events", "events_ratio", eratios, events_how),
                               ("trajectory", "ratio", ratios, "plate angle at 100 Hz on both sides")):
        if rs:
            med = float(np.median(rs))
            pts = [x for x in det["solve_ivp"] if math.isfinite(x[key])]
            low = min(pts, key=lambda x: x[key])
            n_ok = sum(x[key] >= 100 for x in pts)
            where = _where_100x(pts, key)
            targets.append(benchlib.Target(
                11, 0, f"solve_ivp with events at equal accuracy (deterministic, {what})", ">= 100x",
                f"{med:.3g}x (median over the rtol ladder; {min(rs):.3g}-{max(rs):.3g}x)",
                None if args.smoke else med >= 100,
                f"{how}; >= 100x at {n_ok} of {len(pts)} rtols ({where}), lowest {low[key]:.3g}x at {low['method']} "
                f"rtol {low['rtol']:g}; the report's speed-ratio item, not a numbered target"))
    benchlib.write_section(args.report, __file__, "What accuracy costs: work-precision and solve_ivp",
                           "\n".join(body), targets=targets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
