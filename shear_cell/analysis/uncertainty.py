"""Uncertainties from the record's independent pieces: plate-angle blocks and the block bootstrap.

The landscape decorrelates over the correlation angle phi_c, so a record of
L rad holds about L / phi_c independent pieces whatever its sample rate
(physics.md, "Statistics of a finite record"). The record's angle span is
cut into K equal blocks of at least ``block_correlation_angles`` phi_c
(:func:`plan_blocks`); every statistic is reduced to per-block sufficient
statistics (sums, lagged-product sums, score sums), and the bootstrap draws
K blocks with replacement (multinomial block weights, one matrix shared by
every statistic of a record so that replicates are joint). Blocks several
phi_c long keep the within-block correlation; what is lost at the block
ends is a fraction of about phi_c / block length of the variance.

References: Carlstein, Ann. Statist. 14, 1171 (1986) (non-overlapping
blocks); Kunsch, Ann. Statist. 17, 1217 (1989) (blocks of the lagged-product
series for autocovariance and spectral statistics).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from scipy import stats

from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.results import ErrMethod, Estimate, EstimateList, Validity
from shear_cell.errors import ParameterError
from shear_cell.seeds import check_seed

__all__ = [
    "BlockPlan",
    "LagSums",
    "UncertaintyOptions",
    "block_sums",
    "interval",
    "interval_from_err",
    "lag_sums",
    "plan_blocks",
    "plan_for",
    "replicate_autocovariances",
    "replicate_estimate",
    "replicate_list",
    "sandwich_covariance",
]

#: at least this fraction of the bootstrap replicates must give a finite statistic
MIN_FINITE_REPLICATES = 0.9


@dataclass(frozen=True)
class UncertaintyOptions:
    """Options of the block bootstrap (every uncertainty of the record)."""

    block_correlation_angles: float = option(5.0, "bootstrap block length in correlation angles phi_c (the "
                                             "blocks get longer when the record holds more than max_blocks)")
    min_block_correlation_angles: float = option(2.0, "blocks shrink to this many phi_c to reach min_blocks; a "
                                                 "shorter record is not resolved (short_record)")
    min_blocks: int = option(10, "fewest plate-angle blocks for an uncertainty")
    max_blocks: int = option(100, "most plate-angle blocks (longer blocks beyond)")
    uncertainty_replicates: int = option(200, "bootstrap replicates")
    uncertainty_seed: int | None = option(None, "seed of the bootstrap's block draws; null: the bag's seed, else "
                                          "0 (recorded as uncertainty.seed)")
    confidence: float = option(0.95, "level of every X_ci interval")

    def __post_init__(self) -> None:
        require(self, "block_correlation_angles", is_pos(self.block_correlation_angles), "a number > 0")
        require(self, "min_block_correlation_angles", is_pos(self.min_block_correlation_angles)
                and self.min_block_correlation_angles <= self.block_correlation_angles,
                "a number in (0, block_correlation_angles]")
        require(self, "min_blocks", is_int(self.min_blocks, 2), "an integer >= 2")
        require(self, "max_blocks", is_int(self.max_blocks, 2) and self.max_blocks >= self.min_blocks,
                "an integer >= min_blocks")
        require(self, "uncertainty_replicates", is_int(self.uncertainty_replicates, 20), "an integer >= 20")
        if self.uncertainty_seed is not None:
            check_seed(self.uncertainty_seed, "analysis.uncertainty_seed")
        require(self, "confidence", is_pos(self.confidence) and self.confidence < 1, "a level in (0, 1)")
        chain_post_init(self, UncertaintyOptions)


@dataclass(frozen=True)
class BlockPlan:
    """Plate-angle blocks of one record and the bootstrap's block weights.

    Attributes
    ----------
    origin : float
        Plate angle where block 0 starts (rad).
    length : float
        Block length (rad).
    count : int
        Number of blocks K.
    phi_c : float
        Correlation angle the blocks were sized by (rad; NaN if unknown).
    span : float
        Angle span of the record (rad).
    weights : ndarray, shape (replicates, K)
        Bootstrap block multiplicities (each row sums to K); empty when the
        plan is not resolved.
    seed : int
        Seed of the weights (numpy Generator).
    validity : Validity
        Not resolved (``short_record``) when fewer than the minimum number of blocks fit.
    confidence : float
        Level of the intervals.
    """

    origin: float
    length: float
    count: int
    phi_c: float
    span: float
    weights: np.ndarray
    seed: int
    validity: Validity
    confidence: float = 0.95

    @property
    def resolved(self) -> bool:
        """True when the record holds enough blocks for a bootstrap."""
        return self.validity.resolved

    @property
    def correlation_angles(self) -> float:
        """Record span in correlation angles (span / phi_c)."""
        return self.span / self.phi_c if self.phi_c > 0 else math.nan

    @property
    def replicates(self) -> int:
        """Bootstrap replicates."""
        return int(self.weights.shape[0])

    @property
    def error_factor(self) -> float:
        """Factor on the bootstrap spread: sqrt(K / (K - 1) / f(length / phi_c)), f(x) = 1 - (1 - e^-x) / x.

        A block of length B keeps the fraction f(B / phi_c) of the variance
        of a sum over it when the correlation is exp(-dphi / phi_c) (the part
        lost is the correlation across the block ends), and K blocks' spread
        about their own mean lacks the factor K / (K - 1). Both are undone
        here (1.15 for 12 blocks of 5 phi_c). For a statistic whose
        influence decorrelates faster than phi_c the block-end part is
        conservative.
        """
        if self.count < 2 or not (self.phi_c > 0 and self.length > 0):
            return math.nan
        x = self.length / self.phi_c
        f = 1.0 - (1.0 - math.exp(-x)) / x
        return math.sqrt(self.count / (self.count - 1) / f)

    def index(self, phi: np.ndarray) -> np.ndarray:
        """Block of each plate angle (rad); angles outside the span go to the first / last block."""
        p = np.asarray(phi, dtype=float)
        if self.count < 1 or not self.length > 0:
            return np.zeros(p.shape, dtype=np.intp)
        b = np.floor((p - self.origin) / self.length)
        idx: np.ndarray = np.clip(np.nan_to_num(b, nan=0.0), 0, self.count - 1).astype(np.intp)
        return idx

    def bounds(self, n: int) -> np.ndarray:
        """Start index of each block (and the end) in a uniform grid of ``n`` points over the span."""
        edges = np.round(np.arange(self.count + 1) * (n / max(self.count, 1))).astype(np.intp)
        edges[-1] = n
        return edges


def plan_for(phi_first: float, phi_last: float, phi_c: float, opts: UncertaintyOptions, seed: int) -> BlockPlan:
    """:func:`plan_blocks` with the options' settings."""
    return plan_blocks(phi_first, phi_last, phi_c, block_correlation_angles=opts.block_correlation_angles,
                       min_block_correlation_angles=opts.min_block_correlation_angles, min_blocks=opts.min_blocks,
                       max_blocks=opts.max_blocks, replicates=opts.uncertainty_replicates, seed=seed,
                       confidence=opts.confidence)


def plan_blocks(phi_first: float, phi_last: float, phi_c: float, *, block_correlation_angles: float = 5.0,
                min_block_correlation_angles: float = 2.0, min_blocks: int = 10, max_blocks: int = 100,
                replicates: int = 200, seed: int = 0, confidence: float = 0.95) -> BlockPlan:
    """Cut the span [phi_first, phi_last] (rad) into equal blocks sized by the correlation angle.

    K = floor(span / (block_correlation_angles phi_c)), at most ``max_blocks``
    (longer blocks, fewer of them: the bootstrap needs no more). When that
    leaves fewer than ``min_blocks``, blocks shrink to ``min_blocks`` as long
    as each keeps ``min_block_correlation_angles`` phi_c; shorter records are
    not resolved (``short_record``).

    Raises
    ------
    ParameterError
        On a bad option.
    """
    if not (block_correlation_angles >= min_block_correlation_angles > 0):
        raise ParameterError("analysis.block_correlation_angles", block_correlation_angles,
                             f"a number >= min_block_correlation_angles = {min_block_correlation_angles} > 0")
    if not (isinstance(min_blocks, int) and 2 <= min_blocks <= max_blocks):
        raise ParameterError("analysis.min_blocks", min_blocks, f"an integer in [2, max_blocks = {max_blocks}]")
    span = float(phi_last - phi_first)
    empty = np.empty((0, 0))
    if not (math.isfinite(span) and span > 0):
        return BlockPlan(float(phi_first), 0.0, 0, float(phi_c), max(span, 0.0), empty, seed,
                         Validity(False, "no_data", f"the plate did not move (angle span {span:.3g} rad)"),
                         confidence)
    if not (math.isfinite(phi_c) and phi_c > 0):
        return BlockPlan(float(phi_first), span, 1, math.nan, span, empty, seed,
                         Validity(False, "short_record", "no correlation angle measured: the record cannot be "
                                  "cut into independent blocks"), confidence)
    k = min(int(span // (block_correlation_angles * phi_c)), max_blocks)
    if k < min_blocks:
        k = min(min_blocks, int(span // (min_block_correlation_angles * phi_c)))
    if k < min_blocks:
        kk = max(k, 1)
        why = (f"the record spans {span:.3g} rad = {span / phi_c:.3g} correlation angles (phi_c {phi_c:.3g} rad): "
               f"fewer than {min_blocks} blocks of {min_block_correlation_angles:g} phi_c "
               f"(needs {min_blocks * min_block_correlation_angles:g} correlation angles)")
        return BlockPlan(float(phi_first), span / kk, kk, float(phi_c), span, empty, seed,
                         Validity(False, "short_record", why), confidence)
    rng = np.random.default_rng(seed)
    w = rng.multinomial(k, np.full(k, 1.0 / k), size=replicates).astype(float)
    return BlockPlan(float(phi_first), span / k, k, float(phi_c), span, w, seed,
                     Validity(True, err_method="block_bootstrap"), confidence)


def block_sums(plan: BlockPlan, phi: np.ndarray, *columns: np.ndarray) -> np.ndarray:
    """Per-block sums of each column for items at plate angles ``phi``: shape (len(columns), K)."""
    idx = plan.index(phi)
    return np.array([np.bincount(idx, np.asarray(c, dtype=float), minlength=plan.count) for c in columns])


def _spread(x: np.ndarray) -> float:
    """Half the width of the central 68.27 % of ``x`` (the standard deviation of a normal sample)."""
    lo, hi = np.percentile(x, [15.865, 84.135])
    return float(hi - lo) / 2


def _quantile(plan: BlockPlan) -> float:
    return float(stats.t.ppf(0.5 + plan.confidence / 2, df=max(plan.count - 1, 1)))


def interval(value: float, replicates: np.ndarray, plan: BlockPlan, *, positive: bool = False) -> Estimate:
    """The estimate ``value`` with the spread of its bootstrap ``replicates`` as uncertainty.

    ``err`` is the replicates' spread -- half the width of their central 68 %
    (their standard deviation for a normal distribution, robust to a few wild
    replicates) -- times :attr:`BlockPlan.error_factor`. The interval is
    centred on the bias-corrected value (value minus the replicates' median
    offset from it, as the basic bootstrap interval does): ``c -+ t err`` with
    the Student t of K - 1 degrees of freedom, on the log scale for
    ``positive`` quantities when value and replicates are > 0. The reported
    value itself is the estimator's, not bias-corrected. Unresolved
    (``no_uncertainty``) when fewer than 90 % of the replicates are finite.
    """
    if not plan.resolved:
        return Estimate.unresolved(plan.validity.code or "short_record", plan.validity.reason or "", raw=value)
    r = np.asarray(replicates, dtype=float).ravel()
    fin = r[np.isfinite(r)]
    if not math.isfinite(value):
        return Estimate.unresolved("fit_failed", "the estimate is not a finite number", raw=value)
    if r.size == 0 or fin.size < MIN_FINITE_REPLICATES * r.size or fin.size < 3:
        return Estimate.unresolved("no_uncertainty", f"value {value:.4g}: only {fin.size} of {r.size} bootstrap "
                                   "replicates were finite", raw=value)
    g = plan.error_factor
    err = g * _spread(fin)
    q = _quantile(plan)
    if positive and value > 0 and np.all(fin > 0):
        u, uu = math.log(value), np.log(fin)
        s = g * _spread(uu)
        c = u - (float(np.median(uu)) - u)
        ci = (math.exp(c - q * s), math.exp(c + q * s))
    else:
        c = value - (float(np.median(fin)) - value)
        ci = (c - q * err, c + q * err)
    return Estimate.make(value, err, ci, "block_bootstrap")


def interval_from_err(value: float, err: float, plan: BlockPlan, *, positive: bool = False,
                      method: ErrMethod = "sandwich") -> Estimate:
    """An estimate with a given 1-sigma ``err`` (e.g. a sandwich error from the plan's blocks).

    The interval is ``value -+ t err`` (Student t, K - 1 degrees of freedom),
    on the log scale (``value exp(-+ t err / value)``) for ``positive`` quantities
    with a relative error below 1.
    """
    if not plan.resolved:
        return Estimate.unresolved(plan.validity.code or "short_record", plan.validity.reason or "", raw=value)
    q = _quantile(plan)
    if positive and value > 0 and math.isfinite(err) and err <= value:
        s = err / value
        ci = (value * math.exp(-q * s), value * math.exp(q * s))
    else:                        # (a relative error beyond 1: the caller's gates decide; keep numbers finite)
        ci = (value - q * err, value + q * err)
    return Estimate.make(value, err, ci, method)


def replicate_estimate(value: float, plan: BlockPlan, statistic: Callable[[np.ndarray], float], *,
                       positive: bool = False) -> Estimate:
    """``interval`` of ``statistic(w)`` evaluated for every row ``w`` of the plan's block weights."""
    if not plan.resolved:
        return interval(value, np.empty(0), plan, positive=positive)
    reps = np.array([statistic(w) for w in plan.weights], dtype=float)
    return interval(value, reps, plan, positive=positive)


def replicate_list(values: np.ndarray, replicates: np.ndarray, plan: BlockPlan, *,
                   positive: bool = False) -> EstimateList:
    """Entry-wise :func:`interval` of a list estimate; ``replicates`` has shape (replicates, entries)."""
    vals = np.asarray(values, dtype=float)
    if not plan.resolved:
        code, reason = plan.validity.code or "short_record", plan.validity.reason or ""
        return EstimateList.unresolved(vals.size, code, reason)
    reps = np.asarray(replicates, dtype=float).reshape(-1, vals.size)
    return EstimateList.of([interval(float(v), reps[:, j], plan, positive=positive) for j, v in enumerate(vals)])


@dataclass(frozen=True)
class LagSums:
    """Per-block sums of lagged products of a centred series on a uniform grid (blocks of blocks).

    For block b with grid points [s_b, e_b) and lag j: ``S[b, j] = sum_i d_i d_{i+j}``,
    ``n[b, j]`` the number of terms, and (with ``mean_terms``) ``A[b, j] = sum_i d_i``,
    ``B[b, j] = sum_i d_{i+j}`` over the same i, so that a replicate's own
    mean can be subtracted; ``d = x - mean(x)``.
    """

    S: np.ndarray
    n: np.ndarray
    A: np.ndarray | None
    B: np.ndarray | None
    total: np.ndarray
    count: np.ndarray
    mean: float

    def autocovariance(self, w: np.ndarray | None = None) -> np.ndarray:
        """Autocovariance at lags 0..J (unbiased lag average) for block weights ``w`` (None: the data)."""
        if w is None:
            w = np.ones(self.S.shape[0])
        nj = w @ self.n
        s = w @ self.S
        if self.A is not None and self.B is not None:
            m = float(w @ self.total) / float(w @ self.count)
            s = s - m * (w @ self.A + w @ self.B) + nj * m * m
        with np.errstate(invalid="ignore", divide="ignore"):
            out: np.ndarray = np.asarray(s / nj, dtype=float)
        return out

    def replicate_mean(self, w: np.ndarray) -> float:
        """Mean of the series in a replicate (data units)."""
        return self.mean + float(w @ self.total) / float(w @ self.count)

    def autocovariances(self, W: np.ndarray, lags: int | None = None) -> np.ndarray:
        """:meth:`autocovariance` of every row of the block weights ``W`` (R, K) at once: (R, lags)."""
        J = self.S.shape[1] if lags is None else min(int(lags), self.S.shape[1])
        nj = W @ self.n[:, :J]
        s = W @ self.S[:, :J]
        if self.A is not None and self.B is not None:
            m = (W @ self.total) / (W @ self.count)
            s = s - m[:, None] * (W @ (self.A[:, :J] + self.B[:, :J])) + nj * (m * m)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            out: np.ndarray = np.asarray(s / nj, dtype=float)
        return out

    def replicate_means(self, W: np.ndarray) -> np.ndarray:
        """:meth:`replicate_mean` of every row of ``W``."""
        out: np.ndarray = self.mean + (W @ self.total) / (W @ self.count)
        return out


def _centred_segment(d: np.ndarray, start: int, end: int, max_lag: int, mean: float) -> np.ndarray:
    """d[start : end + max_lag] - mean (cut at the end of d): a block and the points its lagged pairs reach."""
    seg = d[start: min(end + max_lag, d.size)]
    return seg - mean if mean != 0.0 else seg


def _segment_lag_products(seg: np.ndarray, size: int, max_lag: int) -> np.ndarray:
    """sum_i seg_i seg_{i+j} over i < ``size`` (the block: the head of ``seg``), j = 0..max_lag (fewer near the
    segment's end)."""
    blk = seg[:size]
    nfft = 1 << math.ceil(math.log2(seg.size + blk.size))
    cc = np.fft.irfft(np.conj(np.fft.rfft(blk, nfft)) * np.fft.rfft(seg, nfft), nfft)
    out: np.ndarray = cc[: min(max_lag + 1, seg.size)]
    return out


def _pair_sums(seg: np.ndarray, start: int, hi: np.ndarray, lags: np.ndarray,
               n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(sum_i d_i, sum_i d_{i+j}) over i in [start, hi_j) for each lag j, and the block's own sum, from
    ``seg`` = d[start : end + max lag] (:func:`_centred_segment`) of the centred series d of length ``n``;
    ``hi``: the end of the block's pairs at each lag, min(end, n - j). Prefix sums of the segment only: no
    array of the series' length."""
    c = np.concatenate([[0.0], np.cumsum(seg)])        # c[k] = sum of d[start : start + k]
    top = np.maximum(hi, start) - start
    room = n - start
    return c[top], c[np.minimum(top + lags, room)] - c[np.minimum(lags, room)], float(c[int(top[0])])


def _block_terms(x: np.ndarray, start: int, end: int, J: int, mean: float, lags: np.ndarray,
                 pairs: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, float]:
    """One block [start, end) of the series ``x`` centred on ``mean``, lags 0..J: its lagged products (one FFT),
    the number of pairs at each lag, with ``pairs`` sum_i d_i and sum_i d_{i+j} over those pairs (else None),
    and the block's sum of d."""
    n = x.size
    seg = _centred_segment(x, start, end, J, mean)
    cc = _segment_lag_products(seg, end - start, J)
    hi = np.minimum(end, n - lags)                     # i in [start, hi): i + j < n
    count = np.maximum(hi - start, 0)
    if not pairs:
        return cc, count, None, None, float(np.sum(seg[:end - start]))
    a, b, total = _pair_sums(seg, start, hi, lags, n)
    return cc, count, a, b, total


def lag_sums(x: np.ndarray, plan: BlockPlan, max_lag: int, *, mean_terms: bool = True) -> LagSums:
    """:class:`LagSums` of the grid series ``x`` cut by ``plan`` into its K blocks, lags 0..max_lag."""
    x = np.asarray(x, dtype=float)
    n = x.size
    J = int(min(max_lag, n - 1))
    if J < 1:
        raise ParameterError("lag_sums.max_lag", max_lag, f"an integer in [1, {n - 1}]")
    mean = float(x.mean())
    edges = plan.bounds(n)
    K = edges.size - 1
    S = np.zeros((K, J + 1))
    nn = np.zeros((K, J + 1))
    A = np.zeros((K, J + 1)) if mean_terms else None
    B = np.zeros((K, J + 1)) if mean_terms else None
    tot = np.zeros(K)
    lags = np.arange(J + 1)
    for b in range(K):
        s, e = int(edges[b]), int(edges[b + 1])
        if e <= s:
            continue
        cc, nn[b], a_j, b_j, tot[b] = _block_terms(x, s, e, J, mean, lags, mean_terms)
        S[b, :cc.size] = cc
        if A is not None and B is not None and a_j is not None and b_j is not None:
            A[b], B[b] = a_j, b_j
    cnt_b = np.diff(edges).astype(float)
    return LagSums(S, nn, A, B, tot, cnt_b, mean)


def replicate_autocovariances(x: np.ndarray, plan: BlockPlan, nlag: int, rows: int, *,
                              own_mean: bool = False) -> Iterator[tuple[int, np.ndarray]]:
    """The block-bootstrap replicates' autocovariances of ``x`` at lags 0..nlag-1, ``rows`` replicates at a time.

    Yields ``(first replicate, (rows, nlag) array)``: for the rows ``W`` of the
    plan's weights, the values of ``lag_sums(x, plan, nlag - 1,
    mean_terms=own_mean).autocovariances(W)`` (NaN where a lag has no pair;
    ``own_mean``: each replicate's lagged products about its own mean, else
    about the series' mean), to rounding, without the (blocks, nlag) tables
    of per-block sums: each block's lagged products (one FFT) and mean terms
    are added into the batch's sums straight away and recomputed for the
    next batch. The yielded array is a buffer reused by the next batch (copy
    what is kept): the working memory is a few (rows, nlag) buffers,
    allocated once, and per-block temporaries (no array of the series'
    length: the series is centred and summed block by block), whatever the
    record's length and number of blocks (which grows with the record up to
    ``max_blocks``).
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    J = int(min(nlag - 1, n - 1))
    if J < 1:
        raise ParameterError("replicate_autocovariances.nlag", nlag, f"an integer in [2, {n}]")
    mean = float(x.mean())
    edges = plan.bounds(n)
    lags = np.arange(J + 1)
    rows = max(1, int(rows))
    shape = (min(rows, plan.replicates), J + 1)
    s_buf, n_buf, t_buf = np.empty(shape), np.empty(shape), np.empty(shape)
    if own_mean:
        m_buf = np.empty(shape)
        total = np.zeros(edges.size - 1)                   # each block's sum of the centred series
        count = np.diff(edges).astype(float)
    for lo in range(0, plan.replicates, rows):
        W = plan.weights[lo:lo + rows]
        k = W.shape[0]
        s, nj, tmp = s_buf[:k], n_buf[:k], t_buf[:k]
        s.fill(0.0)
        nj.fill(0.0)
        if own_mean:
            ab = m_buf[:k]
            ab.fill(0.0)
        for b in range(edges.size - 1):
            start, end = int(edges[b]), int(edges[b + 1])
            w = W[:, b, None]
            if end <= start or not w.any():
                continue
            # centred block by block, no copy of x
            cc, cnt, a_j, b_j, block_total = _block_terms(x, start, end, J, mean, lags, own_mean)
            m = cc.size
            s[:, :m] += np.multiply(w, cc, out=tmp[:, :m])
            nj += np.multiply(w, cnt, out=tmp)
            if own_mean and a_j is not None and b_j is not None:   # lag_sums' A + B over the block's pairs
                total[b] = block_total
                ab += np.multiply(w, a_j + b_j, out=tmp)
        if own_mean:                  # about the replicate's mean m: S - m (A + B) + n m^2
            mr = (W @ total) / (W @ count)
            s -= np.multiply(mr[:, None], ab, out=tmp)
            s += np.multiply(nj, (mr * mr)[:, None], out=tmp)
        with np.errstate(invalid="ignore", divide="ignore"):
            np.divide(s, nj, out=s)
        yield lo, s


def sandwich_covariance(hessian: np.ndarray, block_scores: np.ndarray) -> np.ndarray:
    """Huber sandwich H^-1 J H^-1 with J = K/(K-1) sum_b s_b s_b^T from per-block score sums (K, p).

    Raises
    ------
    numpy.linalg.LinAlgError
        Singular Hessian.
    """
    s = np.asarray(block_scores, dtype=float)
    K = s.shape[0]
    s = s - s.mean(axis=0)       # the total score is 0 at the optimum; centring removes optimizer residue
    J = (s.T @ s) * (K / max(K - 1, 1))
    Hinv = np.linalg.inv(0.5 * (hessian + hessian.T))
    return np.asarray(Hinv @ J @ Hinv)
