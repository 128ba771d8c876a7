"""Continuous power-law fit by maximum likelihood with xmin chosen by KS.

Clauset, Shalizi & Newman, "Power-law distributions in empirical data",
SIAM Review 51, 661 (2009): for each candidate xmin the exponent is the MLE
alpha = 1 + n / sum ln(x/xmin) over x >= xmin; xmin minimizes the KS
distance between the tail data and the fitted law. Alternatives (exponential,
lognormal, Weibull, each truncated to x >= xmin) are compared by the
normalized log-likelihood ratio with Vuong's p-value (their eq. 5.4 - 5.5);
:func:`power_law_preferred` says whether the data support the power law
against every alternative.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

from shear_cell.analysis.weibull import fit_weibull
from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["LikelihoodRatio", "PowerLawFit", "compare_power_law", "fit_power_law", "power_law_preferred",
           "tail_exponent"]


@dataclass(frozen=True)
class LikelihoodRatio:
    """Power law vs an alternative on the tail x >= xmin.

    Attributes
    ----------
    alternative : str
        'exponential', 'lognormal' or 'weibull'.
    R : float
        Log-likelihood ratio (power law minus alternative); > 0 favours the power law.
    normalized : float
        R / (sqrt(n) sigma), asymptotically standard normal.
    p : float
        Two-sided significance of the sign of R (small: the sign is meaningful).
    params : tuple of float
        Fitted parameters of the alternative.
    """

    alternative: str
    R: float
    normalized: float
    p: float
    params: tuple[float, ...]


@dataclass(frozen=True)
class PowerLawFit:
    """p(x) = (alpha - 1)/xmin (x/xmin)^-alpha for x >= xmin.

    Attributes
    ----------
    alpha : float
        Exponent.
    alpha_err : float
        Standard error (alpha - 1)/sqrt(n_tail).
    xmin : float
        Lower cutoff (data units).
    ks : float
        KS distance of the tail to the fit.
    n_tail, n : int
        Samples >= xmin, and in all.
    comparisons : tuple of LikelihoodRatio
    """

    alpha: float
    alpha_err: float
    xmin: float
    ks: float
    n_tail: int
    n: int
    comparisons: tuple[LikelihoodRatio, ...]


def _tail_fits(xs: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """alpha and KS distance for each candidate index into sorted xs."""
    logs = np.log(xs)
    csum = np.concatenate([np.cumsum(logs[::-1])[::-1], [0.0]])
    alphas = np.empty(cand.size)
    ks = np.empty(cand.size)
    for j, i in enumerate(cand):
        tail = xs[i:]
        n = tail.size
        s = csum[i] - n * logs[i]
        alpha = 1 + n / s if s > 0 else np.inf
        alphas[j] = alpha
        cdf = 1 - (tail / xs[i]) ** (1 - alpha)
        emp_hi = np.arange(1, n + 1) / n
        emp_lo = np.arange(n) / n
        ks[j] = max(np.max(np.abs(emp_hi - cdf)), np.max(np.abs(cdf - emp_lo)))
    return alphas, ks


def _pointwise_loglik_pl(x: np.ndarray, alpha: float, xmin: float) -> np.ndarray:
    return np.asarray(np.log(alpha - 1) - np.log(xmin) - alpha * np.log(x / xmin))


def compare_power_law(x: np.ndarray, alpha: float, xmin: float) -> tuple[LikelihoodRatio, ...]:
    """Vuong likelihood-ratio tests of the power law vs exponential, lognormal and Weibull on x >= xmin."""
    t = np.asarray(x, dtype=float)
    t = t[t >= xmin]
    n = t.size
    lp = _pointwise_loglik_pl(t, alpha, xmin)
    out: list[tuple[str, np.ndarray, tuple[float, ...]]] = []
    lam = 1.0 / np.mean(t - xmin) if np.mean(t - xmin) > 0 else np.inf
    le = np.log(lam) - lam * (t - xmin)
    out.append(("exponential", le, (float(lam),)))

    def ln_ll(p: np.ndarray) -> np.ndarray:
        mu, sig = p[0], np.exp(p[1])
        z0 = (np.log(xmin) - mu) / sig
        return np.asarray(-np.log(t) - np.log(sig) - 0.5 * np.log(2 * np.pi) - 0.5 * ((np.log(t) - mu) / sig) ** 2
                          - special.log_ndtr(-z0))

    lt = np.log(t)
    res = optimize.minimize(lambda p: -ln_ll(p).sum(), [lt.mean(), np.log(lt.std() + 1e-12)],
                            method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 4000})
    out.append(("lognormal", ln_ll(res.x), (float(res.x[0]), float(np.exp(res.x[1])))))
    try:
        wb = fit_weibull(t, lower=xmin)
        k, sc = wb.shape, wb.scale
        lw = np.log(k / sc) + (k - 1) * np.log(t / sc) - (t / sc) ** k + (xmin / sc) ** k
        out.append(("weibull", lw, (k, sc)))
    except AnalysisError:
        pass
    ratios = []
    for name, la, params in out:
        d = lp - la
        R = float(d.sum())
        sd = float(d.std())
        norm = R / (np.sqrt(n) * sd) if sd > 0 else 0.0
        p = float(special.erfc(abs(norm) / np.sqrt(2))) if sd > 0 else 1.0
        ratios.append(LikelihoodRatio(name, R, float(norm), p, params))
    return tuple(ratios)


def fit_power_law(x: np.ndarray, *, xmin: float | None = None, min_tail: int = 50,
                  max_candidates: int = 300, compare: bool = True) -> PowerLawFit:
    """Fit a continuous power law to the tail of positive samples.

    Parameters
    ----------
    x : array_like
        Positive samples (e.g. slip durations in s, sizes in rad).
    xmin : float, optional
        Fixed lower cutoff; default: chosen by minimum KS distance.
    min_tail : int
        Smallest tail considered when scanning xmin.
    max_candidates : int
        Candidate cutoffs scanned (quantiles of the data).
    compare : bool
        Compute likelihood ratios vs exponential and lognormal.

    Raises
    ------
    AnalysisError
        Fewer than ``min_tail`` positive samples.
    """
    xs = np.sort(np.asarray(x, dtype=float).ravel())
    xs = xs[np.isfinite(xs) & (xs > 0)]
    if min_tail < 2:
        raise ParameterError("powerlaw.min_tail", min_tail, "an integer >= 2")
    if xs.size < min_tail:
        raise AnalysisError(f"power-law fit: {xs.size} positive samples, need >= {min_tail}")
    if xmin is not None:
        if not xmin > 0:
            raise ParameterError("powerlaw.xmin", xmin, "a cutoff > 0")
        cand = np.array([int(np.searchsorted(xs, xmin, side="left"))])
        if xs.size - cand[0] < 2:
            raise AnalysisError(f"power-law fit: fewer than 2 samples >= xmin={xmin}")
    else:
        last = xs.size - min_tail
        uniq = np.flatnonzero(np.concatenate([[True], xs[1:] > xs[:-1]]))
        uniq = uniq[uniq <= last]
        if uniq.size > max_candidates:
            uniq = uniq[np.unique(np.linspace(0, uniq.size - 1, max_candidates).astype(int))]
        cand = uniq
    alphas, ks = _tail_fits(xs, cand)
    ks = np.where(np.isfinite(alphas), ks, np.inf)
    j = int(np.argmin(ks))
    i = int(cand[j])
    alpha, xm = float(alphas[j]), float(xs[i])
    n_tail = xs.size - i
    comps = compare_power_law(xs, alpha, xm) if compare else ()
    return PowerLawFit(alpha, (alpha - 1) / np.sqrt(n_tail), xm, float(ks[j]), int(n_tail), int(xs.size), comps)


def tail_exponent(x: np.ndarray, xmin: float, weights: np.ndarray | None = None) -> float:
    """Maximum-likelihood exponent 1 + sum w / sum w ln(x / xmin) over x >= xmin (weighted; NaN if empty)."""
    x = np.asarray(x, dtype=float)
    w = np.ones_like(x) if weights is None else np.asarray(weights, dtype=float)
    sel = np.isfinite(x) & (x >= xmin)
    s = float(np.sum(w[sel] * np.log(x[sel] / xmin)))
    return 1.0 + float(w[sel].sum()) / s if s > 0 else float("nan")


def power_law_preferred(fit: PowerLawFit, p: float = 0.1) -> tuple[bool, str]:
    """Whether the tail is a power law rather than each alternative: R > 0 with Vuong p < ``p`` for every one.

    Returns
    -------
    (bool, str)
        The verdict and a sentence with each likelihood ratio and p-value.
    """
    if not fit.comparisons:
        return False, "no alternative compared"
    parts = [f"{c.alternative}: R {c.R:+.3g}, p {c.p:.2g}" for c in fit.comparisons]
    ok = all(c.R > 0 and c.p < p for c in fit.comparisons)
    return ok, "; ".join(parts)
