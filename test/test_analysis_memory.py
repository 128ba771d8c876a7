"""The analysis' working memory: bounded buffers that give the same numbers as the unbounded computation."""
from __future__ import annotations

import math
import os
import tracemalloc
import types

import numpy as np
import pytest

import shear_cell.analysis.stages.record as record_stage
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.pipeline import _accumulator, analyze_arrays
from shear_cell.analysis.stages.record import Accumulator, _Column
from shear_cell.analysis.uncertainty import lag_sums, plan_blocks, replicate_autocovariances


def _ar1(n: int, rho: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = rho * x[i - 1] + math.sqrt(1 - rho * rho) * e[i]
    return 0.1 + 0.01 * x


def _plan(n: int, blocks: int, seed: int = 3):
    # phi_c chosen so that the span cuts into exactly `blocks` blocks of 5 phi_c (1 grid step = 1 mrad)
    span = (n - 1) * 1e-3
    return plan_blocks(0.0, span, span / (5.0 * blocks) * 0.999, replicates=40, seed=seed, max_blocks=blocks)


def test_replicate_autocovariances_equal_the_per_block_lag_table_and_a_direct_sum() -> None:
    x = _ar1(3000, 0.95, 1)
    plan = _plan(x.size, 12)
    assert plan.resolved and plan.count == 12
    nlag = 400
    ref = lag_sums(x, plan, nlag - 1, mean_terms=False).autocovariances(plan.weights)
    for rows in (1, 7, plan.replicates):
        got = np.full_like(ref, np.nan)
        for lo, batch in replicate_autocovariances(x, plan, nlag, rows):
            assert batch.shape[0] <= rows and batch.shape[1] == nlag
            got[lo:lo + batch.shape[0]] = batch
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-18)
    # about each replicate's own mean: lag_sums' mean terms
    own = lag_sums(x, plan, nlag - 1).autocovariances(plan.weights)
    got = np.full_like(own, np.nan)
    for lo, batch in replicate_autocovariances(x, plan, nlag, 7, own_mean=True):
        got[lo:lo + batch.shape[0]] = batch
    np.testing.assert_allclose(got, own, rtol=1e-10, atol=1e-18)
    assert np.abs(own - ref).max() > 1e-3 * np.abs(ref).max()   # the replicates' means do matter
    # independent of both: the replicate's sums of lagged products written out, block by block
    d = x - x.mean()
    edges = plan.bounds(x.size)
    w = plan.weights[5]
    for j in (0, 1, 57, nlag - 1):
        s = sum(w[b] * float(np.dot(d[edges[b]:min(edges[b + 1], x.size - j)],
                                     d[edges[b] + j:min(edges[b + 1], x.size - j) + j]))
                for b in range(plan.count))
        cnt = sum(w[b] * max(min(edges[b + 1], x.size - j) - edges[b], 0) for b in range(plan.count))
        assert ref[5, j] == pytest.approx(s / cnt, rel=1e-10)


def _peak_bytes(x: np.ndarray, plan, nlag: int, rows: int, own_mean: bool = False) -> int:
    tracemalloc.start()
    try:
        for _lo, _batch in replicate_autocovariances(x, plan, nlag, rows, own_mean=own_mean):
            pass
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_replicate_autocovariances_memory_does_not_grow_with_the_number_of_blocks() -> None:
    """The (blocks, lags) table is never formed: 4x the blocks (4x the record) adds only the series' copy."""
    nlag, rows = 2048, 8
    short = _ar1(20_000, 0.99, 2)
    long = _ar1(80_000, 0.99, 2)
    p_short, p_long = _plan(short.size, 10), _plan(long.size, 40)
    assert (p_short.count, p_long.count) == (10, 40)
    peak_short = _peak_bytes(short, p_short, nlag, rows)
    peak_long = _peak_bytes(long, p_long, nlag, rows)
    table_long = 2 * p_long.count * nlag * 8          # S and n of lag_sums for the long record
    assert peak_long - long.nbytes < table_long
    # what grows is the centred copy of the series (8 bytes a point), not the replicate buffers
    assert peak_long - peak_short < 1.5 * (long.nbytes - short.nbytes)


def test_replicate_autocovariances_about_own_means_hold_no_array_of_the_series_length() -> None:
    """The replicates' own means need each block's pair sums: from prefix sums of the block's segment, not of
    the whole series (the series' prefix sums, its centred copy and their join were three arrays of its
    length): 8x the record adds less than a tenth of the series' bytes."""
    nlag, rows = 512, 8
    short, long = _ar1(50_000, 0.9, 5), _ar1(400_000, 0.9, 5)
    p_short, p_long = _plan(short.size, 10), _plan(long.size, 80)   # blocks of the same length
    assert (p_short.count, p_long.count) == (10, 80)
    peak_short = _peak_bytes(short, p_short, nlag, rows, own_mean=True)
    peak_long = _peak_bytes(long, p_long, nlag, rows, own_mean=True)
    assert peak_long - peak_short < 0.1 * (long.nbytes - short.nbytes)


def test_running_spread_is_np_std_of_the_rows_added_batch_by_batch() -> None:
    """The correlation stage's band (the replicates' acf spread) without the (replicates, lags) table:
    Chan's update batch by batch gives np.std of all rows, NaN where a column has one."""
    from shear_cell.analysis.stages.correlation import _RunningSpread

    rng = np.random.default_rng(8)
    rows = 0.3 + rng.standard_normal((203, 17)) * np.linspace(1e-3, 2.0, 17)
    rows[57, 4] = np.nan
    band = _RunningSpread(17)
    for lo in range(0, rows.shape[0], 52):
        band.add(rows[lo:lo + 52])
    want = np.std(rows, axis=0, ddof=1)
    got = band.std(ddof=1)
    assert np.isnan(got[4]) and np.isnan(want[4])
    ok = np.arange(17) != 4
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12)
    one = _RunningSpread(3)
    one.add(rows[:1, :3])
    assert np.all(np.isnan(one.std(ddof=1)))


def test_torque_moments_in_chunks_equal_the_whole_sample_and_hold_no_column_of_its_length(monkeypatch) -> None:
    """The torque stage forms its seven moment terms SUM_CHUNK samples at a time: the same estimates as in
    one chunk, the point values the sample's own moments, and a working memory under three float64 a sample
    (the seven columns of the sample's length, the block index and the PDF's copies took 106 bytes a sample)."""
    from scipy import stats

    import shear_cell.analysis.stages.torque as torque_stage

    rng = np.random.default_rng(9)
    n = 600_000
    x = rng.gamma(10.0, 0.01, n)
    phi = np.arange(n) * 1e-3
    plan = plan_blocks(0.0, phi[-1], phi[-1] / 100, replicates=60, seed=2, max_blocks=20)
    tracemalloc.start()
    try:
        chunked = torque_stage.moments_with_uncertainty(x, phi, plan)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 24 * n
    monkeypatch.setattr(torque_stage, "SUM_CHUNK", 1 << 30)
    whole = torque_stage.moments_with_uncertainty(x, phi, plan)
    for name in ("mean", "std", "skewness", "gamma_shape"):
        a, b = getattr(chunked, name), getattr(whole, name)
        assert a.value == pytest.approx(b.value, rel=1e-11) and a.err == pytest.approx(b.err, rel=1e-9)
    assert chunked.mean.value == pytest.approx(float(np.mean(x)), rel=1e-12)
    assert chunked.std.value == pytest.approx(float(np.std(x)), rel=1e-9)
    assert chunked.skewness.value == pytest.approx(float(stats.skew(x)), rel=1e-7)


def test_replicate_autocovariances_memory_does_not_grow_with_the_number_of_batches() -> None:
    """The batch buffers are allocated once and reused: 40 replicates in 5 batches of 8 rows take the memory
    of one batch of 8 (a new batch allocated while the last one is still held would add a third more)."""
    nlag, rows = 4096, 8
    x = _ar1(40_000, 0.99, 4)
    span = (x.size - 1) * 1e-3
    many = plan_blocks(0.0, span, span / 50.0 * 0.999, replicates=40, seed=1, max_blocks=10)
    one = plan_blocks(0.0, span, span / 50.0 * 0.999, replicates=rows, seed=1, max_blocks=10)
    assert many.count == one.count == 10
    batch = rows * nlag * 8
    peak_many, peak_one = _peak_bytes(x, many, nlag, rows), _peak_bytes(x, one, nlag, rows)
    assert peak_one > 3 * batch                       # the three (rows, nlag) buffers are there
    assert peak_many < peak_one + 0.25 * batch


def _encoder(seed: int, n: int, rate: float = 1000.0):
    """Stick-slip-like plate motion (bursts of velocity), quantized encoder angles (rad)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    v = np.maximum(0.0, np.sin(2 * np.pi * t / 3.0) + 0.3 * rng.standard_normal(n).cumsum() / np.sqrt(n)) * 0.05
    phi = np.concatenate([[0.0], np.cumsum(v[1:] / rate)])
    theta_d = phi + (0.1 + 0.01 * np.sin(phi * 7.0)) / 0.36
    q = 3e-5
    return t, np.round(theta_d / q) * q, np.round(phi / q) * q


def test_base_block_pieces_add_up_to_the_sums_of_one_pass() -> None:
    """Per-chunk pieces of the base-block sums equal the same sums taken over the whole record at once; the
    series are joined once; the likelihood grid is float32 and can be released."""
    t, th, ph = _encoder(4, 60_000)
    opts = AnalysisOptions(velocity_threshold=0.005)
    whole = _accumulator(0.36, 0.01, 1000.0, 0.005, opts)
    whole.push(t, th, ph)
    whole.finish()
    pieces = _accumulator(0.36, 0.01, 1000.0, 0.005, opts)
    for i in range(0, t.size, 7_001):
        pieces.push(t[i:i + 7_001], th[i:i + 7_001], ph[i:i + 7_001])
    pieces.finish()
    a, b = whole.base_blocks(), pieces.base_blocks()
    assert a.samples.size > 20 and len(pieces._binned.pieces) == 1        # joined into one piece
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_array_equal(a.moving, b.moving)
    # the pieces are float32: sums agree to its rounding, counts exactly
    np.testing.assert_array_equal(a.binned[..., 0], b.binned[..., 0])
    np.testing.assert_allclose(a.binned, b.binned, rtol=3e-7, atol=1e-12)
    assert a.binned.dtype == np.float64
    assert 0 < a.samples.sum() <= whole.n
    # the series are joined once (no second copy when asked again)
    assert pieces.series().tau is pieces.series().tau
    ftau, fv, _ = pieces.friction_grid()
    assert ftau.dtype == np.float32 and fv.dtype == np.float32
    pieces.release_friction_grid()
    assert pieces.friction_grid()[0].size == 0


@pytest.fixture(scope="module")
def synthetic():
    from test_analysis_pipeline import _synthetic

    t, th, ph, _, _ = _synthetic(0)
    return t, th, ph


def _analyse(t: np.ndarray, th: np.ndarray, ph: np.ndarray) -> dict[str, object]:
    # blocks of 1 phi_c so that this short record resolves its uncertainties (every estimate has an error)
    opts = AnalysisOptions(friction_bias_correction="none", min_blocks=4, min_block_correlation_angles=0.5,
                           block_correlation_angles=1.0)
    return analyze_arrays(t, th, ph, kappa=0.99, inertia=0.05, rate=1000.0, resolution=3e-5, options=opts).to_flat()


def test_float32_likelihood_grid_changes_no_estimate_visibly(synthetic, monkeypatch) -> None:
    """The likelihood grid kept in float32 gives every estimate within 1e-3 of its error bar of the float64 run."""
    t, th, ph = synthetic
    f32 = _analyse(t, th, ph)
    proxy = types.SimpleNamespace(**{k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
    proxy.float32 = np.float64
    with monkeypatch.context() as m:
        m.setattr(record_stage, "np", proxy)        # the accumulator's float32 becomes float64
        f64 = _analyse(t, th, ph)
    assert f32["friction.method"] == f64["friction.method"] == "likelihood"
    compared = 0
    for k, v in f64.items():
        err = f64.get(k + "_err")
        if isinstance(v, float) and isinstance(err, float) and math.isfinite(err) and err > 0:
            got = f32[k]
            assert isinstance(got, float) and abs(got - v) <= 1e-3 * err, k
            compared += 1
    assert compared >= 10


def test_correlation_replicates_equal_the_per_block_lag_table_and_take_no_memory_per_block() -> None:
    """The correlation stage's replicates (autocovariances about each replicate's own mean, streamed batch by
    batch) refit to the phi_c that the (blocks, lags) tables of lag_sums give; its working memory does not
    grow with the number of blocks (those tables did: 160 kB per block at 5001 lags)."""
    from shear_cell.analysis.stages.correlation import _refit, correlation_point, run_correlation

    opts = AnalysisOptions()
    x = _ar1(60_000, math.exp(-1e-3 / 0.3), 5)          # phi_c 0.3 rad on the 1 mrad grid
    point = correlation_point(x, 1e-3, opts)
    span = (x.size - 1) * 1e-3
    peaks = {}
    for K in (10, 40):
        plan = plan_blocks(0.0, span, span / (5.0 * K) * 0.999, replicates=40, seed=2, max_blocks=K)
        assert plan.resolved and plan.count == K
        tracemalloc.start()
        try:
            corr = run_correlation(x, 1e-3, plan, opts, point)
            peaks[K] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        table = lag_sums(x, plan, point.lags.size - 1).autocovariances(plan.weights)
        ref = np.array([_refit(c / c[0], point.lags, opts)[0] for c in table])
        np.testing.assert_allclose(corr.phi_c_replicates, ref, rtol=1e-9)
        assert np.isfinite(ref).mean() > 0.9
    per_block = 4 * point.lags.size * 8                   # S, n, A, B of one block in lag_sums
    assert peaks[40] - peaks[10] < 0.25 * 30 * per_block, peaks


def test_column_equals_the_joined_pieces_through_its_growth() -> None:
    rng = np.random.default_rng(2)
    pieces = [rng.standard_normal(int(k)) for k in rng.integers(0, 3000, 60)]
    f64, f32 = _Column(np.float64), _Column(np.float32)
    views = []
    for p in pieces:
        f64.extend(p)
        f32.extend(p)
        views.append(f64.array())
    whole = np.concatenate(pieces)
    assert whole.size > 10 * 4096  # grown (doubled) several times past its first page
    assert f64.array().dtype == np.float64 and np.array_equal(f64.array(), whole)
    assert f32.array().dtype == np.float32 and np.array_equal(f32.array(), whole.astype(np.float32))
    assert f64.array() is f64.array()                   # one view until the next extend
    ends = np.cumsum([p.size for p in pieces])
    for view, end in zip(views, ends, strict=True):     # views taken before a growth keep their values
        assert np.array_equal(view, whole[:end])
    f64.clear()
    assert f64.array().size == 0 and np.array_equal(views[-1], whole)


def _fed(t: np.ndarray, th: np.ndarray, ph: np.ndarray, chunk: int, min_events: int = 10**9) -> Accumulator:
    # min_events: the time and stretch on the grid are kept until that many slip events (by default: always)
    acc = _accumulator(0.36, 0.01, 1000.0, 0.005, AnalysisOptions(velocity_threshold=0.005, min_events=min_events))
    for i in range(0, t.size, chunk):
        acc.push(t[i:i + chunk], th[i:i + chunk], ph[i:i + chunk])
    acc.finish()
    return acc


def test_kept_series_events_and_grids_equal_a_single_pass() -> None:
    """Fed in chunks of 7001 samples, every kept array equals that of the whole record pushed at once."""
    t, th, ph = _encoder(4, 60_000)
    whole, chunked = _fed(t, th, ph, t.size), _fed(t, th, ph, 7_001)
    a, b = whole.series(), chunked.series()
    assert len(a) > 1000
    for name in ("phi", "tau", "v"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("t", "stretch"):
        assert np.array_equal(getattr(whole.stretch_series(), name), getattr(chunked.stretch_series(), name)), name
    # the grid angles are not kept: computed, they are the resampler's k * step on consecutive k
    step = whole.grid_step
    grid = whole.grid.__class__(step, 3)
    est = whole.est.__class__(0.36, 0.01, 51, 3, 1000.0)
    e = est.push(t, th, ph)
    tail = est.flush()
    direct = np.concatenate([grid.push(e.phi, e.t, e.tau, e.v, e.stretch).phi,
                             grid.push(tail.phi, tail.t, tail.tau, tail.v, tail.stretch).phi])
    assert np.array_equal(a.phi, direct)
    assert a.angle(0) == direct[0] and a.angle(-1) == direct[-1] and a.angle(7) == direct[7]
    ea, eb = whole.slip_events(), chunked.slip_events()
    assert len(ea) > 5 and len(ea) == len(eb)
    for name in ("t_start", "duration", "size", "torque_drop", "peak_velocity", "phi_start", "tau_start", "tau_end"):
        x, y = getattr(ea, name), getattr(eb, name)
        assert x.dtype == y.dtype == np.float64 and np.array_equal(x, y), name
    assert ea.velocity_threshold == eb.velocity_threshold == 0.005
    for x, y in zip(whole.stationary(), chunked.stationary(), strict=True):
        assert x.size > 0 and np.array_equal(x, y)
    fa, fb = whole.friction_grid(), chunked.friction_grid()
    assert fa[0].dtype == np.float32 and np.array_equal(fa[0], fb[0]) and np.array_equal(fa[1], fb[1])
    assert fa[2] == fb[2]


@pytest.mark.parametrize("chunk", [5_000])
def test_what_is_kept_does_not_grow_the_malloc_heap(chunk: int) -> None:
    """The kept arrays grow with the record in memory maps: the memory malloc holds for the accumulator
    (traced by tracemalloc) grows by a small fraction of what it keeps."""
    t, th, ph = _encoder(7, 400_000)
    sizes = {}
    for n in (40_000, 400_000):
        tracemalloc.start()
        try:
            acc = _fed(t[:n], th[:n], ph[:n], chunk)
            traced = tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()
        s, d = acc.series(), acc.stretch_series()
        kept = sum(x.nbytes for x in (s.tau, s.v, d.t, d.stretch, *acc.friction_grid()[:2],
                                      *acc.stationary()))
        kept += sum(p.nbytes for _, p in acc._binned.pieces)
        sizes[n] = (traced, kept)
    (t_short, k_short), (t_long, k_long) = sizes[40_000], sizes[400_000]
    assert k_long - k_short > 500_000                       # the kept arrays grew by most of an MB
    assert t_long - t_short < 0.1 * (k_long - k_short), sizes


def test_stretch_series_dropped_once_the_mean_velocity_has_its_slip_events() -> None:
    """With min_events slip events complete the mean velocity comes from the events alone: the accumulator
    stops keeping the time and stretch on the grid there, and the mean velocity is the same as with them kept."""
    from shear_cell.analysis.stages.velocity import mean_velocity

    t, th, ph = _encoder(4, 60_000)
    kept, dropped = _fed(t, th, ph, 7_001), _fed(t, th, ph, 7_001, min_events=5)
    events = dropped.slip_events()
    assert len(events) >= 5
    assert kept.stretch_series().t.size == len(kept.series()) > 1000
    assert dropped.stretch_series().t.size == dropped.stretch_series().stretch.size == 0
    assert dropped.g_t.n == 0 and dropped.g_s.n == 0
    a = mean_velocity(kept.series(), kept.stretch_series(), events, kappa=0.36, confidence=0.95, min_events=5)
    b = mean_velocity(dropped.series(), dropped.stretch_series(), events, kappa=0.36, confidence=0.95, min_events=5)
    assert a.resolved and (a.value, a.err, a.ci) == (b.value, b.err, b.ci)
    # fewer events than min_events: kept to the end, for the fallback window
    few = _fed(t, th, ph, 7_001, min_events=len(events) + 1)
    assert np.array_equal(few.stretch_series().stretch, kept.stretch_series().stretch)


def test_mean_velocity_without_slips_from_the_stretch_series_and_the_computed_grid_angles() -> None:
    """Steady sliding (no slip events): the fallback window from the stretch's median to the end gives the
    drive velocity, within its stretch bound, from the released-after-use StretchSeries and AngleSeries.angle."""
    from shear_cell.analysis.stages.record import AngleSeries, StretchSeries
    from shear_cell.analysis.stages.velocity import mean_velocity
    from shear_cell.statistics import SlipEvents

    omega, step = 0.02, 1e-3
    rng = np.random.default_rng(8)
    k = np.arange(1000, 21_000)
    phi = k * step
    stretch = 0.3 * (1 - np.exp(-phi / 0.5)) + 1e-4 * rng.standard_normal(k.size)   # the spring loads, then holds
    t = (phi + stretch) / omega                                   # theta_D = omega t = phi + stretch
    grid = AngleSeries(np.zeros(k.size), np.full(k.size, omega), step, int(k[0]))
    assert np.array_equal(grid.phi, phi) and grid.angle(-1) == phi[-1]
    est = mean_velocity(grid, StretchSeries(t, stretch), SlipEvents.empty(), kappa=0.36, confidence=0.95,
                        min_events=5)
    assert est.validity.err_method == "stretch_bound"
    assert abs(est.value - omega) < 3 * est.err and est.err < 1e-3 * omega


_HOLES = """
import numpy as np
from shear_cell.analysis.heap import release_free_heap

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096

np.ones(2**20)                    # an 8 MB array freed: glibc raises its mmap threshold above 512 kB
big, keep = [], []
for i in range(40):               # 40 x 512 kB from the heap, each pinned by a small array allocated after it
    big.append(np.ones(65_536))
    keep.append(np.ones(200 + i))     # 1.6 kB: from malloc (numpy caches data below 1 kB)
before = rss()
del big
freed = rss()
trimmed = release_free_heap()
print(before - freed, freed - rss(), trimmed)
"""


def test_release_free_heap_returns_the_holes_that_freed_arrays_leave() -> None:
    """Arrays freed between live ones leave holes in the malloc heap that stay resident; malloc_trim gives
    them back (in a fresh interpreter; skipped without malloc_trim). Measured here: free() returns 16 of the
    20 MB, malloc_trim 5 MB more."""
    import subprocess
    import sys

    from shear_cell.analysis.heap import _malloc_trim

    if _malloc_trim() is None:
        pytest.skip("no malloc_trim in this C library")
    out = subprocess.run([sys.executable, "-c", _HOLES], capture_output=True, text=True, check=True).stdout.split()
    by_free, by_trim, trimmed = int(out[-3]), int(out[-2]), out[-1]
    assert by_free < 20 * 2**20, out      # free() leaves some of the 40 x 512 kB resident ...
    assert by_trim > 2 * 2**20, out       # ... malloc_trim returns them (a no-op would return ~0)
    assert trimmed == "True"


def test_ks_distance_is_scipy_ks_2samp_statistic() -> None:
    """The sum variable's KS distance, chunk by chunk on sorted samples, is scipy's two-sample statistic
    (ties and unequal sizes included), with chunks smaller than the samples."""
    from scipy import stats

    import shear_cell.analysis.sum_variable as sv

    rng = np.random.default_rng(3)
    for na, nb in ((50, 70), (200_000, 150_000), (1000, 1000)):
        a = np.sort(rng.standard_normal(na))
        b = np.sort(np.round(rng.standard_t(5, nb), 2))      # ties
        assert sv.ks_distance(a, b) == pytest.approx(stats.ks_2samp(a, b).statistic, rel=1e-12, abs=1e-15)
    assert sv.ks_distance(a, a) == 0.0


def test_sum_variable_holds_at_most_three_series() -> None:
    """Z_M one M at a time, standardized and sorted in place, and the KS distance without scipy's pooled copy
    and index arrays: under 32 bytes a grid value (was 96)."""
    from shear_cell.analysis.sum_variable import sum_variable

    x = 0.1 + np.random.default_rng(9).gamma(10.0, 0.001, 400_000)
    tracemalloc.start()
    try:
        sum_variable(x, step=1e-3, phi_c=0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 * x.size


def test_likelihood_grid_spilled_and_read_back_thinned(monkeypatch) -> None:
    """The likelihood grid goes to a temporary file as the record is read, not into resident memory; read back
    every m-th point, the first n, it is the float32 grid's [::m][:n] (across read blocks), and its largest
    velocity is the whole grid's."""
    t, th, ph = _encoder(4, 60_000)
    monkeypatch.setattr(record_stage, "_READ_POINTS", 7)        # many read blocks
    acc = _accumulator(0.36, 0.01, 1000.0, 0.005, AnalysisOptions(velocity_threshold=0.005))
    for i in range(0, t.size, 5_000):
        acc.push(t[i:i + 5_000], th[i:i + 5_000], ph[i:i + 5_000])
    acc.finish()
    spill = acc.f_grid._file
    spill.flush()
    assert os.fstat(spill.fileno()).st_size == 8 * acc.friction_points     # in the file, 8 bytes a point
    tau, v, phi0 = acc.friction_grid()
    assert tau.dtype == v.dtype == np.float32 and tau.size == acc.friction_points > 2_000
    assert acc.friction_v_max == float(v.max())
    for m, n in ((1, None), (3, None), (8, 1000), (7, 10**9)):
        a, b, p0 = acc.friction_grid(m, n)
        assert p0 == phi0
        assert np.array_equal(a, tau[::m][:n]) and np.array_equal(b, v[::m][:n]), (m, n)
    acc.release_friction_grid()
    assert acc.friction_grid()[0].size == 0 and acc.friction_points == 0


def test_thinned_likelihood_data_gives_the_points_of_the_whole_grid() -> None:
    """LikelihoodData read back every m-th point (stride m, first n) gives the fits the same arrays and angles
    as the whole grid thinned by them, and refuses another stride or more points."""
    from shear_cell.analysis.stages.friction import LikelihoodData, _thin

    rng = np.random.default_rng(2)
    tau, v = rng.random(10_000).astype(np.float32), rng.random(10_000).astype(np.float32)
    whole = LikelihoodData(tau, v, 0.25, 2e-4)
    thin = LikelihoodData(tau[::8][:900], v[::8][:900], 0.25, 2e-4, stride=8, max_points=900, v_max_all=float(v.max()))
    for a, b in zip(_thin(whole, 8, 900), _thin(thin, 8, 900), strict=True):
        assert np.array_equal(a, b)
    assert thin.v_max == whole.v_max == float(v.max())
    with pytest.raises(ValueError, match="every 8-th point"):
        _thin(thin, 4, 900)
    with pytest.raises(ValueError, match="the first 901"):
        _thin(thin, 8, 901)


def test_likelihood_grid_spill_without_room_is_a_clear_error(monkeypatch) -> None:
    """A temporary file that cannot be made keeps the grid in memory (the same points); one that cannot be
    written is an AnalysisError naming the directory and what to do, not a traceback from deep in the stage."""
    import io
    import tempfile

    from shear_cell.errors import AnalysisError

    grid = record_stage._SpilledGrid()
    monkeypatch.setattr(tempfile, "TemporaryFile", lambda: (_ for _ in ()).throw(OSError(30, "Read-only file system")))
    grid.extend(np.arange(5.0), np.arange(5.0) / 10)
    assert isinstance(grid._file, io.BytesIO)
    assert np.array_equal(grid.read(2)[0], np.array([0, 2, 4], dtype=np.float32))

    class Full(io.BytesIO):
        def write(self, data: object) -> int:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(tempfile, "TemporaryFile", Full)
    full = record_stage._SpilledGrid()
    with pytest.raises(AnalysisError, match="TMPDIR"):
        full.extend(np.arange(5.0), np.arange(5.0))
