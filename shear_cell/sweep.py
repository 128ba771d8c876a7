"""Parameter sweeps: one scene, one parameter varied, several seeds.

Each point simulates the scene offline into a bag, analyses the bag, and
keeps the flat results (``AnalysisResults.to_flat`` keys). Points run in
parallel on an executor: a local process pool, or a Dask cluster
(``dask://HOST:PORT``) for labs that outgrow one machine. The built-in use
is the paper's inertia sweep: slip-duration peak mode and mean vs I, with
the fitted exponent (the paper finds sqrt(I)), and the power-law exponent
vs I (the paper: no change).

Slip-event statistics depend on the velocity threshold that delimits the
events (physics.md). At the analysis default, the encoder's noise floor
(3.3e-3 rad/s at 1 kHz, window 51), the landscape's micro-slips near the
stick are events of their own; they broaden the short side of the duration
PDF more at small I, and the Weibull fitted to the peak then has a shape
that grows with I, so its mode grows faster than sqrt(I) (measured on
``paper``: I^0.65-0.71 at the noise floor, I^0.58-0.60 at 0.01 rad/s, I^0.53
at 0.02 rad/s; 2 seeds x 2400 s). Sweeps therefore delimit events at
:data:`SWEEP_ANALYSIS_DEFAULTS` (``velocity_threshold=0.01`` rad/s: a tenth
of ``paper``'s omega0, 2 % of its fastest slips, three times the noise
floor), recorded as ``events.velocity_threshold`` in every row; an
``--analysis-set velocity_threshold=...`` of the caller (``null``: the
noise floor) replaces it.

No ROS import; usable from a notebook.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from shear_cell.analysis.options import AnalysisOptions, options_from_mapping, parse_option_items
from shear_cell.analysis.pipeline import analyze_bag
from shear_cell.errors import ParameterError
from shear_cell.offline import simulate_encoder, simulate_to_bag
from shear_cell.scenes import load_scene
from shear_cell.seeds import check_seed

#: Analysis options every sweep starts from (the caller's items come after and win).
SWEEP_ANALYSIS_DEFAULTS: tuple[str, ...] = ("velocity_threshold=0.01",)

#: results.json keys kept for every sweep point (SI units).
SWEEP_KEYS = (
    "events.count",
    "events.velocity_threshold",
    "events.duration.peak_mode",
    "events.duration.peak_mean",
    "events.duration.log_mode",
    "events.duration.median",
    "events.duration.mean",
    "events.duration.exponent",
    "events.size.peak_mode",
    "events.size.peak_mean",
    "events.size.exponent",
    "torque.mean",
    "torque.std",
    "torque.gamma_shape",
    "velocity.mean",
)


@dataclass(frozen=True)
class SweepPoint:
    """One simulation of a sweep.

    Attributes
    ----------
    scene : str
        Scene name or path.
    overrides : tuple of str
        ``section.key=value`` overrides, the swept one last.
    key : str
        The swept parameter (``section.key``).
    value : float
        Its value at this point (SI units of that key).
    seed : int
        Seed of the run (recorded in the bag).
    duration : float
        Simulated time (s).
    analysis : tuple of str
        ``option=value`` overrides of the analysis options
        (:class:`shear_cell.analysis.options.AnalysisOptions`), e.g.
        ``window=11`` for a 200 Hz encoder.
    """

    scene: str
    overrides: tuple[str, ...]
    key: str
    value: float
    seed: int
    duration: float
    analysis: tuple[str, ...] = ()


@dataclass(frozen=True)
class SweepResult:
    """Flat results of every point and the power-law fits across values.

    Attributes
    ----------
    key : str
        The swept parameter.
    rows : list of dict
        One row per point: ``key``, ``value``, ``seed``, :data:`SWEEP_KEYS` (NaN where not
        resolved) and ``validity.<key>.code`` (see :func:`row_from_results`).
    fits : dict
        For each fitted quantity, ``{"exponent", "exponent_err", "prefactor"}``
        of ``quantity = prefactor * value ** exponent`` (least squares in
        log-log over the per-value means).
    """

    key: str
    rows: list[dict[str, Any]]
    fits: dict[str, dict[str, float]] = field(default_factory=dict)


class Executor(Protocol):
    """What the sweep needs of an executor: ``map(fn, iterable)`` in order."""

    def map(self, fn: Callable[[SweepPoint], dict[str, Any]],
            items: Sequence[SweepPoint]) -> Iterator[dict[str, Any]]: ...


class _DaskExecutor:
    """Runs points on a Dask distributed cluster at ``address``."""

    def __init__(self, address: str) -> None:
        # distributed is optional (only dask:// sweeps need it) and untyped
        from distributed import Client  # noqa: PLC0415

        self._client = Client(address)  # type: ignore[no-untyped-call]

    def map(self, fn: Callable[[SweepPoint], dict[str, Any]],
            items: Sequence[SweepPoint]) -> Iterator[dict[str, Any]]:
        futures = self._client.map(fn, list(items), pure=False)
        return iter(self._client.gather(futures))  # type: ignore[no-untyped-call]

    def close(self) -> None:
        self._client.close()  # type: ignore[no-untyped-call]


@contextmanager
def open_executor(spec: str, *, workers: int | None = None) -> Iterator[Executor]:
    """Open the executor named by ``spec``.

    Parameters
    ----------
    spec : str
        ``local`` (a process pool of ``workers`` processes, default: the
        number of cores) or ``dask://HOST:PORT`` (a running Dask scheduler).
    workers : int, optional
        Pool size for ``local`` (>= 1).

    Raises
    ------
    ParameterError
        Unknown executor spec or bad worker count.
    """
    if spec == "local":
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ParameterError("--workers", n, "an integer >= 1")
        with ProcessPoolExecutor(max_workers=n) as pool:
            yield pool
    elif spec.startswith(("dask://", "tcp://")):
        address = "tcp://" + spec.split("://", 1)[1]
        ex = _DaskExecutor(address)
        try:
            yield ex
        finally:
            ex.close()
    else:
        raise ParameterError("--executor", spec, "'local' or 'dask://HOST:PORT'")


def parse_vary(text: str) -> tuple[str, list[float]]:
    """Parse ``section.key=v1,v2,...`` into the key and its float values.

    Raises
    ------
    ParameterError
        Malformed text or non-numeric values.
    """
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or "." not in key or not values.strip():
        raise ParameterError("--vary", text, "section.key=v1,v2,... (at least one value)")
    try:
        vals = [float(v) for v in values.split(",") if v.strip()]
    except ValueError as err:
        raise ParameterError("--vary", text, "comma-separated numbers after '='") from err
    if not vals:
        raise ParameterError("--vary", text, "at least one value")
    return key, vals


def analysis_options(overrides: Sequence[str]) -> AnalysisOptions:
    """AnalysisOptions from ``option=value`` strings (values parsed as YAML scalars).

    Raises
    ------
    ParameterError
        Malformed item or an option the analysis rejects.
    """
    return options_from_mapping(parse_option_items(tuple(overrides), flag="--analysis-set"))


def build_points(scene: str, key: str, values: Sequence[float], seeds: Sequence[int],
                 duration: float, overrides: Sequence[str] = (),
                 analysis: Sequence[str] = ()) -> list[SweepPoint]:
    """All (value, seed) points of a sweep, validated before any work.

    ``analysis`` items (``OPTION=VALUE``) follow :data:`SWEEP_ANALYSIS_DEFAULTS`
    and override them.

    Raises
    ------
    ParameterError
        Non-positive duration, no seeds, or a value the scene rejects
        (each point's scene is loaded and validated here).
    """
    if not duration > 0:
        raise ParameterError("--duration", duration, "a simulated time > 0 s")
    if not seeds:
        raise ParameterError("--seeds", list(seeds), "at least one integer seed")
    seeds = [check_seed(s, "--seeds") for s in seeds]
    analysis = (*SWEEP_ANALYSIS_DEFAULTS, *analysis)
    analysis_options(analysis)  # fail before any work
    points: list[SweepPoint] = []
    for value in values:
        ovr = (*overrides, f"{key}={value!r}")
        load_scene(scene, ovr)  # fail before any work
        points.extend(SweepPoint(scene, tuple(ovr), key, float(value), int(s), float(duration),
                                 tuple(analysis)) for s in seeds)
    return points


def run_point(point: SweepPoint) -> dict[str, Any]:
    """Simulate one point into a temporary bag, analyse it, return its row.

    Module-level so process pools and Dask workers can pickle it.
    """
    scene = load_scene(point.scene, point.overrides)
    work = Path(tempfile.mkdtemp(prefix="shear_cell_sweep_"))
    try:
        bag = work / "bag"
        simulate_to_bag(scene, point.seed, point.duration, bag, progress=False)
        flat = analyze_bag(bag, options=analysis_options(point.analysis), simulate=simulate_encoder).to_flat()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return row_from_results(point, flat)


def row_from_results(point: SweepPoint, flat: dict[str, Any]) -> dict[str, Any]:
    """The sweep row of one point: ``key``, ``value``, ``seed``, the :data:`SWEEP_KEYS` (NaN where not
    resolved) and, for each, ``validity.<key>.code``: why it is not resolved ("" when it is; the codes
    of :mod:`shear_cell.analysis.results`)."""
    row: dict[str, Any] = {"key": point.key, "value": point.value, "seed": point.seed}
    for k in SWEEP_KEYS:
        v = flat.get(k)
        row[k] = math.nan if v is None else v
        rec = flat.get(f"validity.{k}")
        row[f"validity.{k}.code"] = (rec.get("code") or "") if isinstance(rec, dict) and not rec.get("resolved") \
            else ""
    return row


def fit_power_law(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    """Least-squares fit of ``y = prefactor * x ** exponent`` in log-log.

    Points with non-finite or non-positive x or y are ignored.

    Returns
    -------
    dict
        ``exponent``, ``exponent_err`` (standard error; NaN with 2 points),
        ``prefactor``, ``n`` (points used).
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    ok = np.isfinite(xa) & np.isfinite(ya) & (xa > 0) & (ya > 0)
    lx, ly = np.log(xa[ok]), np.log(ya[ok])
    n = int(lx.size)
    if n < 2 or np.ptp(lx) == 0:
        return {"exponent": math.nan, "exponent_err": math.nan, "prefactor": math.nan, "n": n}
    slope, icpt = np.polyfit(lx, ly, 1)
    err = math.nan
    if n > 2:
        resid = ly - (slope * lx + icpt)
        s2 = float(resid @ resid) / (n - 2)
        err = math.sqrt(s2 / float(((lx - lx.mean()) ** 2).sum()))
    return {"exponent": float(slope), "exponent_err": err, "prefactor": float(math.exp(icpt)), "n": n}


FITTED = ("events.duration.peak_mode", "events.duration.peak_mean", "events.duration.log_mode",
          "events.duration.median",
          "events.size.peak_mode", "events.size.peak_mean")


def summarize(key: str, rows: list[dict[str, Any]]) -> SweepResult:
    """Average rows over seeds per value and fit each :data:`FITTED` quantity vs the value."""
    values = sorted({r["value"] for r in rows})
    fits = {}
    for q in FITTED:
        means = [np.nanmean([r[q] for r in rows if r["value"] == v]) if any(
            np.isfinite(r[q]) for r in rows if r["value"] == v) else math.nan for v in values]
        fits[q] = fit_power_law(values, means)
    for q in ("events.duration.exponent", "events.size.exponent"):
        vals = [r[q] for r in rows if np.isfinite(r[q])]
        fits[q] = {"mean": float(np.mean(vals)) if vals else math.nan,
                   "std": float(np.std(vals)) if vals else math.nan,
                   "spread": float(np.ptp(vals)) if vals else math.nan}
    return SweepResult(key, sorted(rows, key=lambda r: (r["value"], r["seed"])), fits)


def run_sweep(points: Sequence[SweepPoint], executor: Executor,
              runner: Callable[[SweepPoint], dict[str, Any]] = run_point) -> SweepResult:
    """Run every point on ``executor`` and summarise (see :func:`summarize`)."""
    if not points:
        raise ParameterError("points", [], "at least one sweep point")
    rows = list(executor.map(runner, points))
    return summarize(points[0].key, rows)


def write_sweep(result: SweepResult, out: str | Path) -> dict[str, Path]:
    """Write ``sweep.csv`` and ``sweep.json`` under ``out``.

    Returns the paths written, by kind. The figure is drawn by
    :func:`shear_cell.analysis.sweep_plot.plot_sweep` from ``result.rows`` and
    ``result.fits`` (the command line calls both; this module imports no
    plotting).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = ["key", "value", "seed", *SWEEP_KEYS, *(f"validity.{k}.code" for k in SWEEP_KEYS)]
    csv = out / "sweep.csv"
    with csv.open("w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in result.rows:
            fh.write(",".join(repr(r[c]) if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n")
    js = out / "sweep.json"

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    js.write_text(json.dumps(clean({"key": result.key, "rows": result.rows, "fits": result.fits}),
                             indent=2))
    return {"csv": csv, "json": js}
