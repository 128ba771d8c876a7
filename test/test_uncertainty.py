"""The block bootstrap's pieces (shear_cell.analysis.uncertainty) and the results naming scheme."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shear_cell.analysis.results import Estimate, EstimateList
from shear_cell.analysis.uncertainty import interval, lag_sums, plan_blocks
from shear_cell.errors import ParameterError


def test_plan_sizes_blocks_by_the_correlation_angle() -> None:
    p = plan_blocks(0.0, 100.0, 1.0, replicates=50, seed=3)          # 100 correlation angles
    assert p.resolved and p.count == 20 and p.length == pytest.approx(5.0)
    assert p.weights.shape == (50, 20) and np.all(p.weights.sum(axis=1) == 20)
    assert p.correlation_angles == pytest.approx(100.0)
    assert plan_blocks(0.0, 1000.0, 1.0, max_blocks=100).count == 100          # longer blocks, not more
    short = plan_blocks(0.0, 30.0, 1.0)                                        # shrink to 10 blocks of 3 phi_c
    assert short.resolved and short.count == 10 and short.length == pytest.approx(3.0)
    too_short = plan_blocks(0.0, 15.0, 1.0)                                    # < 10 blocks of 2 phi_c
    assert not too_short.resolved and too_short.validity.code == "short_record"
    assert "15 rad = 15 correlation angles" in too_short.validity.reason
    assert plan_blocks(0.0, 50.0, math.nan).validity.code == "short_record"   # no correlation angle
    assert plan_blocks(1.0, 1.0, 1.0).validity.code == "no_data"               # the plate did not move
    np.testing.assert_array_equal(p.index(np.array([-1.0, 0.0, 4.99, 5.0, 99.9, 120.0])), [0, 0, 0, 1, 19, 19])
    assert np.array_equal(plan_blocks(0.0, 100.0, 1.0, seed=3).weights, plan_blocks(0.0, 100.0, 1.0, seed=3).weights)
    with pytest.raises(ParameterError, match="min_blocks"):
        plan_blocks(0.0, 100.0, 1.0, min_blocks=1)


def test_lag_sums_equal_the_brute_force_lagged_products() -> None:
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.standard_normal(503)) * 0.1 + 2.0
    plan = plan_blocks(0.0, 50.3, 1.0, min_blocks=5, replicates=20, seed=1)
    J = 40
    ls = lag_sums(x, plan, J)
    d = x - x.mean()
    edges = plan.bounds(x.size)
    for b in range(plan.count):
        for j in (0, 1, 17, J):
            i = np.arange(edges[b], min(edges[b + 1], x.size - j))
            assert ls.S[b, j] == pytest.approx(np.sum(d[i] * d[i + j]), abs=1e-9)
            assert ls.n[b, j] == i.size
    # all blocks once: the unbiased autocovariance of the series
    ref = np.array([np.mean(d[: x.size - j] * d[j:]) for j in range(J + 1)])
    np.testing.assert_allclose(ls.autocovariance(), ref, rtol=1e-10, atol=1e-12)
    # a replicate: the lagged products of the drawn blocks (each block's own i, its own i + j), centred at the
    # replicate's mean
    w = plan.weights[3]
    blocks = [np.arange(edges[b], edges[b + 1]) for b in range(plan.count) for _ in range(int(w[b]))]
    m = np.concatenate([x[i] for i in blocks]).mean()
    for j in (0, 5, J):
        num = sum(np.sum((x[i[i < x.size - j]] - m) * (x[i[i < x.size - j] + j] - m)) for i in blocks)
        den = sum(np.count_nonzero(i < x.size - j) for i in blocks)
        assert ls.autocovariance(w)[j] == pytest.approx(num / den, rel=1e-9)
    assert ls.replicate_mean(w) == pytest.approx(m)
    # every replicate at once (one matrix product) equals one at a time
    batch = ls.autocovariances(plan.weights)
    np.testing.assert_allclose(batch, [ls.autocovariance(v) for v in plan.weights], rtol=1e-12)
    np.testing.assert_allclose(ls.replicate_means(plan.weights), [ls.replicate_mean(v) for v in plan.weights])


def test_error_factor_restores_the_variance_of_the_mean_of_an_exponentially_correlated_series() -> None:
    """Exact covariance algebra, no simulation: for corr exp(-dphi/phi_c), the expected block-bootstrap variance
    of the mean, times error_factor^2, equals the true variance of the mean within a few per cent (without the
    factor it is low by the variance lost at the block ends)."""
    h, phi_c, n = 0.05, 1.0, 2000                     # 100 rad = 100 correlation angles
    i = np.arange(n)
    C = np.exp(-np.abs(i[:, None] - i[None, :]) * h / phi_c)
    true = C.sum() / n**2
    plan = plan_blocks(0.0, n * h, phi_c, replicates=20)
    K, edges = plan.count, plan.bounds(n)
    A = np.zeros((K, n))                              # block means as rows of a linear map
    for b in range(K):
        A[b, edges[b]:edges[b + 1]] = 1.0 / (edges[b + 1] - edges[b])
    cov_m = A @ C @ A.T                               # covariance of the block means
    # a replicate's mean is sum_b w_b m_b / K with multinomial w: E[var*] = (1/K^2) sum_b (m_b - mbar)^2 (x K/K)
    e_var_boot = (np.trace(cov_m) - cov_m.sum() / K) / K**2
    assert e_var_boot < 0.85 * true                  # the block ends' loss (blocks of 5 phi_c)
    assert e_var_boot * plan.error_factor**2 == pytest.approx(true, rel=0.03)


def test_interval_from_replicates() -> None:
    plan = plan_blocks(0.0, 100.0, 1.0, replicates=400, seed=2)
    rng = np.random.default_rng(0)
    reps = 10.0 * np.exp(0.1 * rng.standard_normal(400))
    e = interval(10.0, reps, plan, positive=True)
    assert e.resolved and e.validity.err_method == "block_bootstrap"
    assert e.err == pytest.approx(1.0 * plan.error_factor, rel=0.15)
    lo, hi = e.ci
    assert lo < 10.0 < hi and hi / 10.0 == pytest.approx(10.0 / lo, rel=0.1)   # symmetric on the log scale
    half = math.log(hi / lo) / 2                      # t(19 dof) x the factor x sd of log replicates
    assert half == pytest.approx(2.093 * plan.error_factor * 0.1, rel=0.15)
    bad = interval(1.0, np.full(400, np.nan), plan)
    assert not bad.resolved and bad.validity.code == "no_uncertainty"
    short = interval(1.0, reps, plan_blocks(0.0, 10.0, 1.0))
    assert short.validity.code == "short_record" and math.isnan(short.value) and short.raw == 1.0


def test_flat_naming_scheme_and_json(tmp_path) -> None:
    from shear_cell.analysis.pipeline import _jsonable

    ok = Estimate.make(2.0, 0.1, (1.8, 2.2), "block_bootstrap")
    no = Estimate.unresolved("few_events", "3 events, need >= 20", raw=7.0)
    flat = {**ok.flat("a.b"), **no.flat("a.c"), **EstimateList.of([ok, no]).flat("a.list")}
    assert flat["a.b"] == 2.0 and flat["a.b_err"] == 0.1 and flat["a.b_ci"] == [1.8, 2.2]
    assert flat["validity.a.b"] == {"resolved": True, "code": None, "reason": None, "err_method": "block_bootstrap",
                                    "raw_value": None}
    text = json.dumps(_jsonable(flat))
    back = json.loads(text)
    assert back["a.c"] is None and back["a.c_err"] is None and back["a.c_ci"] == [None, None]
    # the raw fit of an unresolved estimate is not a result: only in its validity record, machine-readable
    assert back["validity.a.c"] == {"resolved": False, "code": "few_events", "reason": "3 events, need >= 20",
                                    "err_method": None, "raw_value": 7.0}
    assert [k for k, v in back.items() if v == 7.0 or (isinstance(v, list) and 7.0 in v)] == []
    assert back["a.list"] == [2.0, None] and back["validity.a.list"]["resolved"]
    assert back["validity.a.list"]["raw_value"] == [None, 7.0]
    assert Estimate.make(1.0, math.nan, (0.0, 2.0), "sandwich").validity.code == "no_uncertainty"
    assert ok.gate(False, "at_bound", "at the bound").validity.code == "at_bound"
