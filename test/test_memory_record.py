"""What the record stage keeps: growing columns in memory maps of their own, equal to the joined pieces."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.pipeline import _accumulator
from shear_cell.analysis.stages.record import Accumulator, _Column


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


def _encoder(n: int, seed: int = 4, rate: float = 1000.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stick-slip-like plate motion (bursts of velocity), quantized encoder angles (rad)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    v = np.maximum(0.0, np.sin(2 * np.pi * t / 3.0) + 0.3 * rng.standard_normal(n).cumsum() / np.sqrt(n)) * 0.05
    phi = np.concatenate([[0.0], np.cumsum(v[1:] / rate)])
    theta_d = phi + (0.1 + 0.01 * np.sin(phi * 7.0)) / 0.36
    q = 3e-5
    return t, np.round(theta_d / q) * q, np.round(phi / q) * q


def _fed(t: np.ndarray, th: np.ndarray, ph: np.ndarray, chunk: int) -> Accumulator:
    acc = _accumulator(0.36, 0.01, 1000.0, 0.005, AnalysisOptions(velocity_threshold=0.005))
    for i in range(0, t.size, chunk):
        acc.push(t[i:i + chunk], th[i:i + chunk], ph[i:i + chunk])
    acc.finish()
    return acc


def test_kept_series_events_and_grids_equal_a_single_pass() -> None:
    """Fed in chunks of 7001 samples, every kept array equals that of the whole record pushed at once."""
    t, th, ph = _encoder(60_000)
    whole, chunked = _fed(t, th, ph, t.size), _fed(t, th, ph, 7_001)
    a, b = whole.series(), chunked.series()
    assert len(a) > 1000
    for name in ("phi", "t", "tau", "v", "stretch"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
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
    t, th, ph = _encoder(400_000, seed=7)
    sizes = {}
    for n in (40_000, 400_000):
        tracemalloc.start()
        try:
            acc = _fed(t[:n], th[:n], ph[:n], chunk)
            traced = tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()
        s = acc.series()
        kept = sum(x.nbytes for x in (s.phi, s.t, s.tau, s.v, s.stretch, *acc.friction_grid()[:2],
                                      *acc.stationary()))
        kept += sum(p.nbytes for _, p in acc._binned.pieces)
        sizes[n] = (traced, kept)
    (t_short, k_short), (t_long, k_long) = sizes[40_000], sizes[400_000]
    assert k_long - k_short > 500_000                       # the kept arrays grew by most of an MB
    assert t_long - t_short < 0.1 * (k_long - k_short), sizes
