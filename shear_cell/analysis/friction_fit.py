"""Friction law tau_d(v) and landscape (D, a) from torque and velocity.

    tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)),  v >= 0

Two estimators:

* :func:`fit_friction` -- the paper's: velocity-binned mean torque over slip
  samples, fitted by tau_d. Biased when the landscape is on: the binned mean
  is tau_d(v) + E[tau_s | v], and the plate runs faster where tau_s is low.
* :func:`fit_friction_likelihood` -- joint maximum likelihood of (tau0,
  gamma, omega0, D, a) and a white estimator-noise variance R on a fine
  uniform plate-angle grid. tau_s is an Ornstein-Uhlenbeck process in the
  angle, so y_i = tau_i - tau_d(v_i) is an AR(1) with rho = exp(-a h) and
  innovation variance (D/a)(1 - rho^2), observed with noise R: a scalar
  Kalman filter gives the exact Gaussian likelihood. Two points make it
  consistent:

  - the velocity at a grid point depends on the landscape *within* the last
    grid step (energy balance I v dv = (kappa stretch - tau) dphi), so
    tau_i -> tau_s,i has the Jacobian 1 + gamma g'(v) h / (2 I v), with
    g'(v) = (v - omega0)/(v + omega0) (trapezoid rule over the step).
    Without this term the fit is biased even on the true torque and
    velocity (test_analysis_recovery: omega0 well above the truth): it is
    the Ito/Stratonovich difference of regressing torque increments on velocity
    increments that the landscape itself drives, and the reason why a
    Kalman likelihood without it does not give gamma back even when fed
    the true torque and velocity;
  - grid points are selected by the velocity at the *previous* grid point
    (v_{i-1} > threshold, a predictable selection); selecting on v_i, which
    depends on the current innovation, biases the fit too. Other points
    are missing data (the filter predicts through them: a stick is one
    angle, the landscape is continuous across it).

  The grid step must resolve the slips (tens of points per slip: on a grid
  as coarse as the slips gamma is biased even from the true data) and the
  Jacobian term is first order in h/(I v), so slow points
  (v below the threshold) are left out.

Not modelled: the estimator smooths tau and v in *time* over its window
(about 1 mrad of angle at slip speeds, several grid points), so the
estimated series is a smoothed AR(1) plus correlated, not white, noise; the
white-noise term fitted to the quantization noise compensates part of it.
The pipeline removes the remaining bias by a parametric bootstrap of the
bag's scene at the fitted parameters (:mod:`shear_cell.analysis.bootstrap`);
measured biases with and without it: bench/README.md (``recovery.py``).

Standard errors: with ``block_index`` (the plate-angle block of each grid
point) the Huber sandwich H^-1 J H^-1, J summed over the blocks' score
contributions (robust to the unmodelled smoothing and to a misspecified
noise model), never below the inverse observed information H^-1 (with few
blocks the sandwich scatters low); without blocks H^-1 alone.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from scipy.optimize import curve_fit, minimize

from shear_cell.analysis.uncertainty import sandwich_covariance
from shear_cell.errors import AnalysisError, ParameterError

__all__ = [
    "BinnedMeans",
    "FrictionFit",
    "LikelihoodFit",
    "VelocityBins",
    "block_influence",
    "fit_friction",
    "fit_friction_likelihood",
    "likelihood_errors",
    "likelihood_nll",
    "log_friction",
    "velocity_bins",
]


def log_friction(v: np.ndarray, tau0: float, gamma: float, omega0: float) -> np.ndarray:
    """tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)) (N m); v >= 0 (rad/s)."""
    v = np.asarray(v, dtype=float)
    return tau0 + gamma * (v - 2 * omega0 * np.log1p(v / omega0))


@dataclass(frozen=True)
class VelocityBins:
    """Mean torque per velocity bin.

    Attributes
    ----------
    edges : ndarray
        Bin edges (rad/s).
    v_mean : ndarray
        Mean velocity in each bin (rad/s).
    tau_mean : ndarray
        Mean torque (N m).
    tau_sem : ndarray
        Standard error of the mean torque (N m): std / sqrt(groups), with
        groups the number of distinct slip events that contributed (samples
        of one event share one stochastic torque tau_s, so they are not
        independent); std / sqrt(count - 1) when no groups are given.
    count : ndarray of int
        Samples per bin.
    groups : ndarray of int
        Distinct events per bin (= count when no groups are given).
    """

    edges: np.ndarray
    v_mean: np.ndarray
    tau_mean: np.ndarray
    tau_sem: np.ndarray
    count: np.ndarray
    groups: np.ndarray


class BinnedMeans:
    """Streaming per-bin sums of v, tau and tau^2 on fixed velocity edges (bounded memory)."""

    def __init__(self, edges: np.ndarray) -> None:
        e = np.asarray(edges, dtype=float)
        if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
            raise ParameterError("friction.edges", e.size, "at least 2 increasing velocity edges (rad/s)")
        self.edges = e
        k = e.size - 1
        self._n = np.zeros(k)
        self._v = np.zeros(k)
        self._t = np.zeros(k)
        self._t2 = np.zeros(k)
        self._g = np.zeros(k)
        self._last_group = np.full(k, -1, dtype=np.int64)

    def push(self, v: np.ndarray, tau: np.ndarray, group: np.ndarray | None = None) -> None:
        """Add samples (only those within the edges count).

        ``group``: non-decreasing integer id of the event each sample belongs to.
        """
        v = np.asarray(v, dtype=float)
        tau = np.asarray(tau, dtype=float)
        b = np.searchsorted(self.edges, v, side="right") - 1
        ok = (b >= 0) & (b < self._n.size)
        b, v, tau = b[ok], v[ok], tau[ok]
        k = self._n.size
        if group is None:
            self._g += np.bincount(b, minlength=k)
        elif b.size:
            g = np.asarray(group, dtype=np.int64)[ok]
            pairs = np.unique(b * (int(g.max()) + 1) + g)
            pb, pg = pairs // (int(g.max()) + 1), pairs % (int(g.max()) + 1)
            new = pg > self._last_group[pb]
            self._g += np.bincount(pb[new], minlength=k)
            np.maximum.at(self._last_group, pb, pg)
        self._n += np.bincount(b, minlength=k)
        self._v += np.bincount(b, v, minlength=k)
        self._t += np.bincount(b, tau, minlength=k)
        self._t2 += np.bincount(b, tau * tau, minlength=k)

    def result(self, min_count: int = 1) -> VelocityBins:
        """Bins with at least ``min_count`` samples."""
        ok = self._n >= max(min_count, 1)
        n = self._n[ok]
        mt = self._t[ok] / n
        var = np.maximum(self._t2[ok] / n - mt * mt, 0.0)
        g = np.minimum(self._g[ok], np.maximum(n - 1, 1))
        sem = np.sqrt(var / np.maximum(g, 1))
        return VelocityBins(self.edges, self._v[ok] / n, mt, sem, n.astype(int), self._g[ok].astype(int))


def velocity_bins(v: np.ndarray, tau: np.ndarray, *, edges: np.ndarray, min_count: int = 10,
                  group: np.ndarray | None = None) -> VelocityBins:
    """Mean torque in velocity bins (pass slip-event samples only).

    Parameters
    ----------
    v : array_like
        Plate velocity (rad/s).
    tau : array_like
        Torque (N m), same length.
    edges : array_like
        Velocity bin edges (rad/s).
    min_count : int
        Bins with fewer samples are dropped.
    group : array_like of int, optional
        Event id of each sample (non-decreasing), for the standard errors.
    """
    b = BinnedMeans(edges)
    v = np.asarray(v, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if v.shape != tau.shape:
        raise ParameterError("v/tau", (v.shape, tau.shape), "arrays of equal shape")
    b.push(v.ravel(), tau.ravel(), None if group is None else np.asarray(group).ravel())
    return b.result(min_count)


@dataclass(frozen=True)
class FrictionFit:
    """Fitted log friction law with standard errors.

    Attributes
    ----------
    tau0, gamma, omega0 : float
        N m, N m s/rad, rad/s.
    tau0_err, gamma_err, omega0_err : float
        Standard errors from the weighted least-squares covariance.
    bins : VelocityBins
        The data fitted.
    omega0_resolved : bool
        False when the fitted minimum lies above the fastest velocity bin
        (slips never reach omega0): omega0 is then only a lower bound and
        tau0, gamma describe the weakening branch alone.
    """

    tau0: float
    gamma: float
    omega0: float
    tau0_err: float
    gamma_err: float
    omega0_err: float
    bins: VelocityBins
    omega0_resolved: bool = True
    method: str = "binned"

    def tau_d(self, v: np.ndarray) -> np.ndarray:
        """Fitted tau_d(v) (N m); negative v is clipped to 0 (the law is undefined at v <= -omega0)."""
        return log_friction(np.maximum(np.asarray(v, dtype=float), 0.0), self.tau0, self.gamma, self.omega0)


def fit_friction(bins: VelocityBins, *, weighted: bool = True,
                 start: tuple[float, float, float] | None = None) -> FrictionFit:
    """Fit (tau0, gamma, omega0) of the log law to binned means.

    Parameters
    ----------
    bins : VelocityBins
    weighted : bool
        Weigh each bin by its standard error.
    start : (tau0, gamma, omega0), optional
        Starting values (default: from the bins).

    Raises
    ------
    AnalysisError
        Fewer than 4 bins, or the fit does not converge.
    """
    if bins.v_mean.size < 4:
        raise AnalysisError(f"friction fit: {bins.v_mean.size} velocity bins, need >= 4 (too few slip samples?)")
    v, y = bins.v_mean, bins.tau_mean
    sigma = np.where(bins.tau_sem > 0, bins.tau_sem, np.max(bins.tau_sem) or 1.0) if weighted else None
    if start is None:
        i_min = int(np.argmin(y))
        w0 = float(max(v[i_min], v[v > 0].min() if np.any(v > 0) else 1e-3))
        fast = v > 2 * w0
        slope = float(np.polyfit(v[fast], y[fast], 1)[0]) if np.count_nonzero(fast) >= 2 else 1.0
        start = (float(y[0]), max(slope, 1e-6), w0)
    try:
        popt, pcov = curve_fit(log_friction, v, y, p0=start, sigma=sigma, absolute_sigma=False,
                               bounds=([-np.inf, 0.0, 1e-12], [np.inf, np.inf, np.inf]), maxfev=CURVE_FIT_MAXFEV)
    except (RuntimeError, ValueError) as exc:
        raise AnalysisError(f"friction fit did not converge: {exc}") from exc
    se = np.sqrt(np.abs(np.diag(pcov)))
    resolved = bool(popt[2] < v.max())
    return FrictionFit(float(popt[0]), float(popt[1]), float(popt[2]), float(se[0]), float(se[1]),
                       float(se[2]), bins, resolved)


#: curve_fit evaluations of the binned fit, at most
CURVE_FIT_MAXFEV = 20_000
#: the likelihood is refused below this many observed grid points
MIN_OBSERVED = 200
#: value of the negative log-likelihood outside the parameter domain (nats)
INVALID_NLL = 1e300
#: restarted Nelder-Mead: at most this many simplex runs, until one gains less than RESTART_GAIN nats
SIMPLEX_RESTARTS = 8
RESTART_GAIN = 1e-4
#: Nelder-Mead tolerances (fit coordinates, nats) and evaluation cap per run
SIMPLEX_XATOL = 1e-8
SIMPLEX_FATOL = 1e-5
SIMPLEX_MAXITER = 6000
#: initial simplex: SIMPLEX_REL_SCALE x |x| + SIMPLEX_REL_SCALE per coordinate (tau0: that fraction of the
#: residual std; gamma: GAMMA_SIMPLEX_SCALE x gamma + 1e-3); the first restart shrinks it by SIMPLEX_SHRINK
SIMPLEX_REL_SCALE = 0.05
GAMMA_SIMPLEX_SCALE = 0.2
SIMPLEX_SHRINK = 0.3
#: Newton steps from the simplex optimum (finite-difference Hessian)
NEWTON_POLISH_STEPS = 2
#: finite-difference steps in the fit coordinates: relative FD_REL (at least FD_MIN); tau0 relative FD_TAU0_REL
#: (at least FD_TAU0_MIN N m); gamma at least FD_GAMMA_MIN N m s/rad
FD_REL = 1e-3
FD_MIN = 1e-6
FD_TAU0_REL = 1e-5
FD_TAU0_MIN = 1e-9
FD_GAMMA_MIN = 1e-7


@njit(cache=True, error_model="numpy")
def _kalman(tau: np.ndarray, v: np.ndarray, obs: np.ndarray, h: float, tau0: float, gamma: float,
            omega0: float, a: float, D: float, R: float, inertia: float, jacobian: bool,
            terms: np.ndarray, store: bool) -> float:
    """Negative log-likelihood (nats); with ``store`` each observed point's contribution goes to ``terms``."""
    if not (omega0 > 0.0 and a > 0.0 and D > 0.0 and R >= 0.0):
        return INVALID_NLL
    rho = np.exp(-a * h)
    var0 = D / a
    q = var0 * (1.0 - rho * rho)
    if not q > 0.0:
        return INVALID_NLL
    m = 0.0
    P = var0
    nll = 0.0
    for k in range(tau.size):
        if store:
            terms[k] = 0.0
        if k > 0:
            m = rho * m
            P = rho * rho * P + q
        if obs[k]:
            vk = v[k]
            r = tau[k] - (tau0 + gamma * (vk - 2.0 * omega0 * np.log1p(vk / omega0))) - m
            S = P + R
            c = 0.5 * (np.log(2.0 * np.pi * S) + r * r / S)
            if jacobian and inertia > 0.0:
                vp = v[k - 1]
                J = 1.0 + gamma * (vp - omega0) / (vp + omega0) * h / (2.0 * inertia * vp)
                if J <= 0.0:
                    return INVALID_NLL
                # full weight: the estimated torque and velocity obey the same energy balance, so the
                # estimator noise moves v_k as the landscape does ((q / S) weighting, landscape only,
                # measured worse on encoder data: gamma -8 %, omega0 +23 % instead of +4 %, +2 %)
                c -= np.log(J)
            nll += c
            if store:
                terms[k] = c
            K = P / S
            m = m + K * r
            P = (1.0 - K) * P
    if not np.isfinite(nll):
        return INVALID_NLL
    return nll


_NO_TERMS = np.empty(0)


def _selection(v: np.ndarray, velocity_threshold: float) -> np.ndarray:
    obs = np.zeros(v.size, dtype=np.bool_)
    obs[1:] = v[:-1] > velocity_threshold
    return obs


def likelihood_nll(tau: np.ndarray, v: np.ndarray, *, step: float, inertia: float, velocity_threshold: float,
                   tau0: float, gamma: float, omega0: float, D: float, a: float, R: float = 0.0,
                   jacobian: bool = True) -> float:
    """Negative log-likelihood (nats) of the model of :func:`fit_friction_likelihood` at given parameters.

    ``jacobian=False`` drops the velocity-sensitivity term (the biased
    likelihood, kept for comparison).
    """
    t, vv = _grid_arrays(tau, v, step)
    return float(_kalman(t, vv, _selection(vv, velocity_threshold), float(step), float(tau0), float(gamma),
                         float(omega0), float(a), float(D), float(R), float(inertia), bool(jacobian), _NO_TERMS,
                         False))


def _grid_arrays(tau: np.ndarray, v: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.ascontiguousarray(tau, dtype=float)
    vv = np.asarray(v, dtype=float)
    if t.ndim != 1 or t.shape != vv.shape:
        raise ParameterError("tau/v", (t.shape, vv.shape), "1-D arrays of equal length on the angle grid")
    if not (np.isfinite(step) and step > 0):
        raise ParameterError("friction.grid_step", step, "a grid step > 0 (rad)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(vv))):
        raise ParameterError("tau/v", "NaN/inf", "finite torque (N m) and velocity (rad/s)")
    # the log law is undefined at v <= -omega0: clip the estimated velocity at (almost) 0
    return t, np.ascontiguousarray(np.maximum(vv, 1e-300))


@dataclass(frozen=True)
class LikelihoodFit:
    """Joint maximum-likelihood fit of friction law, landscape and estimator noise.

    Attributes
    ----------
    tau0, gamma, omega0 : float
        Friction law (N m, N m s/rad, rad/s).
    D : float
        Landscape diffusion (N^2 m^2/rad): tau_s variance D/a, spectrum 2D/(a^2 + k^2).
    a : float
        Landscape inverse correlation angle (1/rad).
    noise_std : float
        Standard deviation of the white torque-estimator noise (N m).
    errors : dict
        Standard error of each of the above (``err_method``).
    step : float
        Grid step (rad).
    velocity_threshold : float
        Grid points i with v_{i-1} <= this were missing data (rad/s).
    n_observed : int
        Grid points used as observations.
    angle_span : float
        Plate travel covered by the grid (rad); the relative error of a is
        about sqrt(2 / (a * angle_span)).
    nll : float
        Minimized negative log-likelihood (nats).
    err_method : str
        ``sandwich`` (block-summed scores), ``hessian`` (inverse observed information) or ``none``.
    hessian_errors : dict
        The inverse-information errors (for comparison with the sandwich).
    """

    tau0: float
    gamma: float
    omega0: float
    D: float
    a: float
    noise_std: float
    errors: dict[str, float]
    step: float
    velocity_threshold: float
    n_observed: int
    angle_span: float
    nll: float
    err_method: str = "hessian"
    hessian_errors: dict[str, float] = field(default_factory=dict)

    def friction(self, bins: VelocityBins, omega0_resolved: bool = True) -> FrictionFit:
        """The friction part as a :class:`FrictionFit` (``method='likelihood'``), with ``bins`` for plots."""
        e = self.errors
        return FrictionFit(self.tau0, self.gamma, self.omega0, e["tau0"], e["gamma"], e["omega0"], bins,
                           omega0_resolved, "likelihood")


_LIK_NAMES = ("tau0", "gamma", "omega0", "a", "D", "noise_std")


class _Objective:
    """The likelihood in fit coordinates x = (tau0, gamma, ln omega0, ln a, ln D[, ln noise_std])."""

    def __init__(self, tau: np.ndarray, v: np.ndarray, obs: np.ndarray, h: float, inertia: float, noise: bool,
                 jacobian: bool) -> None:
        self.tau, self.v, self.obs, self.h = tau, v, obs, h
        self.inertia, self.noise, self.jacobian = float(inertia), noise, jacobian

    def params(self, x: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """(tau0, gamma, omega0, a, D, R) at x."""
        R = float(np.exp(2 * x[5])) if self.noise else 0.0
        return float(x[0]), float(x[1]), float(np.exp(x[2])), float(np.exp(x[3])), float(np.exp(x[4])), R

    def __call__(self, x: np.ndarray) -> float:
        t0, g, w0, a, D, R = self.params(x)
        val = _kalman(self.tau, self.v, self.obs, self.h, t0, g, w0, a, D, R, self.inertia, self.jacobian,
                      _NO_TERMS, False)
        return float(val) if np.isfinite(val) else INVALID_NLL

    def terms(self, x: np.ndarray) -> np.ndarray:
        """Per-grid-point contributions to the negative log-likelihood at x (0 for missing points)."""
        t0, g, w0, a, D, R = self.params(x)
        out = np.zeros(self.tau.size)
        val = _kalman(self.tau, self.v, self.obs, self.h, t0, g, w0, a, D, R, self.inertia, self.jacobian, out,
                      True)
        if not val < INVALID_NLL:
            out[:] = np.nan
        return out


def fit_friction_likelihood(tau: np.ndarray, v: np.ndarray, *, step: float, inertia: float,
                            velocity_threshold: float, start: dict[str, float] | None = None,
                            noise: bool = True, jacobian: bool = True, errors: bool = True,
                            block_index: np.ndarray | None = None) -> LikelihoodFit:
    """Maximum-likelihood (tau0, gamma, omega0, D, a) from torque and velocity on a uniform angle grid.

    Parameters
    ----------
    tau : array_like
        Torque at the grid angles k * step (N m), e.g. estimated from encoder angles.
    v : array_like
        Plate velocity at the grid angles (rad/s); clipped at 0.
    step : float
        Grid step h (rad); must resolve the slips (tens of points per slip).
    inertia : float
        Moment of inertia I (kg m^2) of the Jacobian term; 0 drops it.
    velocity_threshold : float
        Point i is observed when v_{i-1} > threshold (rad/s); keep it well
        above the velocity-estimator noise and such that
        gamma h / (2 I threshold) << 1.
    start : dict, optional
        Starting values (keys tau0, gamma, omega0, D, a, noise_std); default
        from the data (a least-squares fit of tau_d, the residual variance).
    noise : bool
        Fit the white estimator-noise variance (True) or fix it at 0 (exact data).
    jacobian : bool
        Include the velocity-sensitivity Jacobian (True; False is biased, for comparison).
    errors : bool
        Compute standard errors (finite-difference Hessian; sandwich with ``block_index``).
    block_index : array of int, optional
        Plate-angle block of each grid point (>= 2 blocks): the errors become
        the sandwich H^-1 J H^-1 with J from the per-block score sums.

    Returns
    -------
    LikelihoodFit

    Raises
    ------
    AnalysisError
        Fewer than 200 observed points, or no finite likelihood at the start.
    """
    t, vv = _grid_arrays(tau, v, step)
    h = float(step)
    obs = _selection(vv, velocity_threshold)
    n_obs = int(obs.sum())
    if n_obs < MIN_OBSERVED:
        raise AnalysisError(f"friction likelihood: {n_obs} observed grid points (v > {velocity_threshold:.3g} rad/s), "
                            f"need >= {MIN_OBSERVED}")
    if block_index is not None and np.asarray(block_index).shape != t.shape:
        raise ParameterError("block_index", np.asarray(block_index).shape, f"one block per grid point ({t.size})")
    s = _start(t, vv, obs, h, start)
    f = _Objective(t, vv, obs, h, inertia, noise, jacobian)
    x = np.array([s["tau0"], s["gamma"], np.log(s["omega0"]), np.log(s["a"]), np.log(s["D"]),
                  np.log(max(s["noise_std"], 1e-30))])
    if not noise:
        x = x[:5]
    if f(x) >= INVALID_NLL:
        x[1] = 0.0
    if f(x) >= INVALID_NLL:
        raise AnalysisError("friction likelihood: no finite likelihood at the starting values")
    x, fx = _minimize(f, x, s["var"])
    x, fx = _newton_polish(f, x, fx)
    t0, g, w0, a, D, R = f.params(x)
    vals = {"tau0": t0, "gamma": g, "omega0": w0, "a": a, "D": D, "noise_std": float(np.sqrt(R))}
    errs = {k: float("nan") for k in _LIK_NAMES}
    hess_errs = dict(errs)
    method = "none"
    if errors:
        errs, hess_errs, method = _errors(f, x, vals, noise, block_index)
    span = float((t.size - 1) * h)
    return LikelihoodFit(t0, g, w0, D, a, vals["noise_std"], errs, h, float(velocity_threshold), n_obs, span, fx,
                         method, hess_errs)


def likelihood_errors(fit: LikelihoodFit, tau: np.ndarray, v: np.ndarray, *, inertia: float,
                      block_index: np.ndarray | None, noise: bool = True, jacobian: bool = True) -> LikelihoodFit:
    """``fit`` with standard errors evaluated at its values on the grid data it was fitted to.

    ``tau``, ``v`` and the options must be those of the fit; with
    ``block_index`` (one plate-angle block per grid point) the errors are the
    block sandwich, else the inverse observed information.
    """
    f, x = _at_fit(fit, tau, v, inertia=inertia, block_index=block_index, noise=noise, jacobian=jacobian)
    vals = {k: float(getattr(fit, k)) for k in _LIK_NAMES}
    errs, hess, method = _errors(f, x, vals, noise, block_index)
    return replace(fit, errors=errs, hessian_errors=hess, err_method=method)


def _at_fit(fit: LikelihoodFit, tau: np.ndarray, v: np.ndarray, *, inertia: float, block_index: np.ndarray | None,
            noise: bool, jacobian: bool) -> tuple[_Objective, np.ndarray]:
    """The objective of ``fit``'s grid data and its optimum in the fit coordinates."""
    t, vv = _grid_arrays(tau, v, fit.step)
    if block_index is not None and np.asarray(block_index).shape != t.shape:
        raise ParameterError("block_index", np.asarray(block_index).shape, f"one block per grid point ({t.size})")
    f = _Objective(t, vv, _selection(vv, fit.velocity_threshold), fit.step, inertia, noise, jacobian)
    x = np.array([fit.tau0, fit.gamma, np.log(fit.omega0), np.log(fit.a), np.log(fit.D),
                  np.log(max(fit.noise_std, 1e-300))])
    return f, (x if noise else x[:5])


def block_influence(fit: LikelihoodFit, tau: np.ndarray, v: np.ndarray, *, inertia: float, block_index: np.ndarray,
                    noise: bool = True, jacobian: bool = True) -> np.ndarray:
    """First-order effect of each plate-angle block on the fit: -H^-1 s_b, shape (blocks, coordinates).

    Coordinates: (tau0, gamma, ln omega0, ln a, ln D[, ln noise_std]). The
    sum of the outer products over the blocks is the sandwich covariance;
    the difference of two fits' influences on the same blocks (a paired
    design) gives the covariance of the difference of the fits.

    Raises
    ------
    numpy.linalg.LinAlgError
        Singular Hessian.
    """
    f, x = _at_fit(fit, tau, v, inertia=inertia, block_index=block_index, noise=noise, jacobian=jacobian)
    _, H = _fd_hessian(f, x)
    scores = _fd_scores(f, x)
    ok = np.all(np.isfinite(scores), axis=1)
    K = int(np.max(block_index)) + 1
    sb = np.array([np.bincount(block_index[ok], scores[ok, i], minlength=K) for i in range(x.size)]).T
    out: np.ndarray = -(_inverse(H) @ sb.T).T
    return out


def _errors(f: _Objective, x: np.ndarray, vals: dict[str, float], noise: bool,
            block_index: np.ndarray | None) -> tuple[dict[str, float], dict[str, float], str]:
    """(errors, inverse-information errors, method) at the optimum x."""
    nan = {k: float("nan") for k in _LIK_NAMES}
    _, H = _fd_hessian(f, x)
    try:
        hess = {**nan, **_errors_from(_inverse(H), x, vals, noise)}
    except np.linalg.LinAlgError:
        return nan, nan, "none"
    if block_index is None or int(np.max(block_index)) < 1:
        return dict(hess), hess, "hessian"
    scores = _fd_scores(f, x)
    ok = np.all(np.isfinite(scores), axis=1)
    sb = np.array([np.bincount(block_index[ok], scores[ok, i], minlength=int(np.max(block_index)) + 1)
                   for i in range(x.size)]).T
    try:
        sw = _errors_from(sandwich_covariance(H, sb), x, vals, noise)
    except np.linalg.LinAlgError:
        return dict(hess), hess, "hessian"
    # the sandwich, never below the inverse information: with few blocks J is estimated from few score sums
    # and scatters low; the information bound holds when the model does
    return {**nan, **{k: max(v, hess.get(k, 0.0)) if np.isfinite(hess.get(k, np.nan)) else v
                      for k, v in sw.items()}}, hess, "sandwich"


def _start(t: np.ndarray, vv: np.ndarray, obs: np.ndarray, h: float,
           start: dict[str, float] | None) -> dict[str, float]:
    """Starting values (a least-squares tau_d, the residual variance) completed by ``start``."""
    s = dict(start or {})
    n_obs = int(obs.sum())
    if not {"tau0", "gamma", "omega0"} <= s.keys():
        to, vo = t[obs], vv[obs]
        w0 = float(np.median(vo))
        try:
            p, _ = curve_fit(log_friction, vo, to, p0=(float(np.median(to)), 0.1, w0),
                             bounds=([-np.inf, 0.0, 1e-12], [np.inf, np.inf, np.inf]), maxfev=5000)
            s = {"tau0": float(p[0]), "gamma": float(max(p[1], 1e-6)), "omega0": float(p[2]), **s}
        except (RuntimeError, ValueError):
            s = {"tau0": float(np.median(to)), "gamma": 1e-3, "omega0": w0, **s}
    var = float(np.var(t[obs] - log_friction(vv[obs], s["tau0"], s["gamma"], s["omega0"])))
    s.setdefault("a", 1.0 / max(100 * h, min(1.0, 0.1 * (n_obs * h))))
    s.setdefault("D", max(var, 1e-30) * s["a"])
    s.setdefault("noise_std", float(np.sqrt(max(var, 1e-30)) * 0.03))
    s["var"] = var
    return s


def _minimize(f: Callable[[np.ndarray], float], x: np.ndarray, var: float) -> tuple[np.ndarray, float]:
    """Restarted Nelder-Mead (robust, no gradients needed) until a restart gains < RESTART_GAIN nats."""
    scale = np.abs(x) * SIMPLEX_REL_SCALE + SIMPLEX_REL_SCALE
    scale[0] = SIMPLEX_REL_SCALE * np.sqrt(var) + 1e-12
    scale[1] = GAMMA_SIMPLEX_SCALE * abs(x[1]) + 1e-3
    f_prev = f(x)
    fx = f_prev
    opts = {"xatol": SIMPLEX_XATOL, "fatol": SIMPLEX_FATOL, "maxiter": SIMPLEX_MAXITER, "maxfev": SIMPLEX_MAXITER,
            "adaptive": True}
    for k in range(SIMPLEX_RESTARTS):
        sim = np.vstack([x, x + np.diag(scale)])
        res = minimize(f, x, method="Nelder-Mead", options={"initial_simplex": sim, **opts})
        x, fx = np.asarray(res.x, dtype=float), float(res.fun)
        if k >= 1 and f_prev - fx < RESTART_GAIN:
            break
        f_prev = fx
        scale = scale * (SIMPLEX_SHRINK if k == 0 else 1.0)
    return x, fx


def _fd_steps(x: np.ndarray) -> np.ndarray:
    hs = np.maximum(np.abs(x) * FD_REL, FD_MIN)
    hs[0] = max(abs(x[0]) * FD_TAU0_REL, FD_TAU0_MIN)
    hs[1] = max(abs(x[1]) * FD_REL, FD_GAMMA_MIN)
    return np.asarray(hs, dtype=float)


def _fd_hessian(f: Callable[[np.ndarray], float], x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference gradient and Hessian of f at x."""
    n = x.size
    hs = _fd_steps(x)
    H = np.empty((n, n))
    G = np.empty(n)
    f0 = f(x)
    for i in range(n):
        ei = np.zeros(n)
        ei[i] = hs[i]
        fp, fm = f(x + ei), f(x - ei)
        G[i] = (fp - fm) / (2 * hs[i])
        H[i, i] = (fp - 2 * f0 + fm) / hs[i] ** 2
        for j in range(i + 1, n):
            ej = np.zeros(n)
            ej[j] = hs[j]
            H[i, j] = H[j, i] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (
                4 * hs[i] * hs[j])
    return G, H


def _fd_scores(f: _Objective, x: np.ndarray) -> np.ndarray:
    """Per-grid-point score contributions d(nll_k)/dx (central differences), shape (points, len(x))."""
    hs = _fd_steps(x)
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = hs[i]
        cols.append((f.terms(x + e) - f.terms(x - e)) / (2 * hs[i]))
    return np.column_stack(cols)


def _inverse(H: np.ndarray) -> np.ndarray:
    return np.asarray(np.linalg.inv(0.5 * (H + H.T)))


def _newton_polish(f: Callable[[np.ndarray], float], x: np.ndarray, fx: float,
                   iterations: int = NEWTON_POLISH_STEPS) -> tuple[np.ndarray, float]:
    """A few Newton steps from the simplex optimum (converges it to the optimizer-independent point)."""
    for _ in range(iterations):
        G, H = _fd_hessian(f, x)
        try:
            step = np.linalg.solve(H, G)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(step)) or np.any(np.linalg.eigvalsh(0.5 * (H + H.T)) <= 0):
            break
        xn = x - step
        fn = f(xn)
        if not fn <= fx:
            break
        x, fx = xn, fn
    return x, fx


def _errors_from(cov: np.ndarray, x: np.ndarray, vals: dict[str, float], noise: bool) -> dict[str, float]:
    """Standard errors of the parameters from a covariance in the fit coordinates (delta method)."""
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    out = {}
    for k, name in enumerate(_LIK_NAMES[: x.size]):
        out[name] = float(se[k] if k < 2 else vals[name] * se[k])   # log coordinates: d exp(u) = exp(u) du
    if not noise:
        out["noise_std"] = float("nan")
    return out
