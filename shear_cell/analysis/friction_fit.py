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
    Without this term the fit is biased (``recovery`` scene, true torque
    and velocity, 40 rad: gamma -15 %, omega0 +32 %): it is the
    Ito/Stratonovich difference of regressing torque increments on velocity
    increments that the landscape itself drives, and the reason why a
    Kalman likelihood without it does not give gamma back even when fed
    the true torque and velocity;
  - grid points are selected by the velocity at the *previous* grid point
    (v_{i-1} > threshold, a predictable selection); selecting on v_i, which
    depends on the current innovation, biases the fit too. Other points
    are missing data (the filter predicts through them: a stick is one
    angle, the landscape is continuous across it).

  The grid step must resolve the slips (``recovery``: slips of ~9 mrad,
  h = 2e-4 rad; on a 1 mrad grid gamma comes out -20 % even from the true
  data) and the Jacobian term is first order in h/(I v), so slow points
  (v below the threshold) are left out.

Measured on the ``recovery`` scene (bench/recovery.py, 8000 s = 40 rad, 3
seeds): from the true torque and velocity tau0, gamma, omega0, D within
about 1-2 %, a within its statistical error sqrt(2/(a L)) = 16 %; from
encoder angles (quantized 3e-5 rad, 1 kHz, Savitzky-Golay window 51) gamma
+5 %, omega0 +2 %, D -8 %. Not modelled: the estimator smooths tau and v
in *time* over its window (about 1 mrad of angle at slip speeds, several
grid points), so the estimated series is a smoothed AR(1) plus correlated,
not white, noise. Smoothing alone (exact angles, window 51) gives gamma
-17 %, D -59 %; the white-noise term fitted to the quantization noise
compensates most of it at window 51, not at 31 or 101. The pipeline
removes the remaining bias by a parametric bootstrap of the bag's scene at
the fitted parameters (:mod:`shear_cell.analysis.bootstrap`); a
state-space model of the raw encoder angles in time (state phi, v, tau_s)
would be the alternative, and is not implemented.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import curve_fit, minimize

from shear_cell.errors import AnalysisError, ParameterError

__all__ = [
    "BinnedMeans",
    "FrictionFit",
    "LikelihoodFit",
    "VelocityBins",
    "fit_friction",
    "fit_friction_likelihood",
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


def fit_friction(bins: VelocityBins, *, weighted: bool = True) -> FrictionFit:
    """Fit (tau0, gamma, omega0) of the log law to binned means.

    Raises
    ------
    AnalysisError
        Fewer than 4 bins, or the fit does not converge.
    """
    if bins.v_mean.size < 4:
        raise AnalysisError(f"friction fit: {bins.v_mean.size} velocity bins, need >= 4 (too few slip samples?)")
    v, y = bins.v_mean, bins.tau_mean
    sigma = np.where(bins.tau_sem > 0, bins.tau_sem, np.max(bins.tau_sem) or 1.0) if weighted else None
    i_min = int(np.argmin(y))
    w0 = float(max(v[i_min], v[v > 0].min() if np.any(v > 0) else 1e-3))
    slope = float(np.polyfit(v[v > 2 * w0], y[v > 2 * w0], 1)[0]) if np.count_nonzero(v > 2 * w0) >= 2 else 1.0
    p0 = (float(y[0]), max(slope, 1e-6), w0)
    try:
        popt, pcov = curve_fit(log_friction, v, y, p0=p0, sigma=sigma, absolute_sigma=False,
                               bounds=([-np.inf, 0.0, 1e-12], [np.inf, np.inf, np.inf]), maxfev=20000)
    except (RuntimeError, ValueError) as err:
        raise AnalysisError(f"friction fit did not converge: {err}") from err
    err = np.sqrt(np.abs(np.diag(pcov)))
    resolved = bool(popt[2] < v.max())
    return FrictionFit(float(popt[0]), float(popt[1]), float(popt[2]), float(err[0]), float(err[1]),
                       float(err[2]), bins, resolved)


@njit(cache=True, error_model="numpy")
def _kalman_nll(tau: np.ndarray, v: np.ndarray, obs: np.ndarray, h: float, tau0: float, gamma: float,
                omega0: float, a: float, D: float, R: float, inertia: float, jacobian: bool) -> float:
    if not (omega0 > 0.0 and a > 0.0 and D > 0.0 and R >= 0.0):
        return 1e300
    rho = np.exp(-a * h)
    var0 = D / a
    q = var0 * (1.0 - rho * rho)
    if not q > 0.0:
        return 1e300
    m = 0.0
    P = var0
    nll = 0.0
    for k in range(tau.size):
        if k > 0:
            m = rho * m
            P = rho * rho * P + q
        if obs[k]:
            vk = v[k]
            r = tau[k] - (tau0 + gamma * (vk - 2.0 * omega0 * np.log1p(vk / omega0))) - m
            S = P + R
            nll += 0.5 * (np.log(2.0 * np.pi * S) + r * r / S)
            if jacobian and inertia > 0.0:
                vp = v[k - 1]
                J = 1.0 + gamma * (vp - omega0) / (vp + omega0) * h / (2.0 * inertia * vp)
                if J <= 0.0:
                    return 1e300
                # full weight: the estimated torque and velocity obey the same energy balance, so the
                # estimator noise moves v_k as the landscape does ((q / S) weighting, landscape only,
                # measured worse on encoder data: gamma -8 %, omega0 +23 % instead of +4 %, +2 %)
                nll -= np.log(J)
            K = P / S
            m = m + K * r
            P = (1.0 - K) * P
    if not np.isfinite(nll):
        return 1e300
    return nll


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
    return float(_kalman_nll(t, vv, _selection(vv, velocity_threshold), float(step), float(tau0), float(gamma),
                             float(omega0), float(a), float(D), float(R), float(inertia), bool(jacobian)))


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
        Standard error of each of the above (inverse observed information).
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

    def friction(self, bins: VelocityBins, omega0_resolved: bool = True) -> FrictionFit:
        """The friction part as a :class:`FrictionFit` (``method='likelihood'``), with ``bins`` for plots."""
        e = self.errors
        return FrictionFit(self.tau0, self.gamma, self.omega0, e["tau0"], e["gamma"], e["omega0"], bins,
                           omega0_resolved, "likelihood")


_LIK_NAMES = ("tau0", "gamma", "omega0", "a", "D", "noise_std")


def fit_friction_likelihood(tau: np.ndarray, v: np.ndarray, *, step: float, inertia: float,
                            velocity_threshold: float, start: dict[str, float] | None = None,
                            noise: bool = True, jacobian: bool = True, errors: bool = True) -> LikelihoodFit:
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
        Compute standard errors from a finite-difference Hessian.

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
    if n_obs < 200:
        raise AnalysisError(f"friction likelihood: {n_obs} observed grid points (v > {velocity_threshold:.3g} rad/s), "
                            "need >= 200")
    s = dict(start or {})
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
    s.setdefault("noise_std", np.sqrt(max(var, 1e-30)) * 0.03)

    def unpack(x: np.ndarray) -> tuple[float, ...]:
        R = float(np.exp(2 * x[5])) if noise else 0.0
        return float(x[0]), float(x[1]), float(np.exp(x[2])), float(np.exp(x[3])), float(np.exp(x[4])), R

    def f(x: np.ndarray) -> float:
        t0, g, w0, a, D, R = unpack(x)
        val = _kalman_nll(t, vv, obs, h, t0, g, w0, a, D, R, float(inertia), bool(jacobian))
        return float(val) if np.isfinite(val) else 1e300

    x = np.array([s["tau0"], s["gamma"], np.log(s["omega0"]), np.log(s["a"]), np.log(s["D"]),
                  np.log(max(s["noise_std"], 1e-30))])
    if f(x) >= 1e299:
        x[1] = 0.0
    if f(x) >= 1e299:
        raise AnalysisError("friction likelihood: no finite likelihood at the starting values")
    if not noise:
        x = x[:5]
        f_full = f
        f = lambda y: f_full(np.append(y, 0.0))  # noqa: E731
    scale = np.abs(x) * 0.05 + 0.05
    scale[0] = 0.05 * np.sqrt(var) + 1e-12
    scale[1] = 0.2 * abs(x[1]) + 1e-3
    res = None
    f_prev = f(x)
    for k in range(8):   # restarted simplex until a restart gains < 1e-4 nats (robust, no gradients needed)
        sim = np.vstack([x, x + np.diag(scale)])
        res = minimize(f, x, method="Nelder-Mead", options={"initial_simplex": sim, "xatol": 1e-8, "fatol": 1e-5,
                                                           "maxiter": 6000, "maxfev": 6000, "adaptive": True})
        x = res.x
        if k >= 1 and f_prev - res.fun < 1e-4:
            break
        f_prev = float(res.fun)
        scale = scale * (0.3 if k == 0 else 1.0)
    assert res is not None
    fx = float(res.fun)
    x, fx = _newton_polish(f, x, fx)
    t0, g, w0, a, D, R = unpack(x if noise else np.append(x, 0.0))
    vals = {"tau0": t0, "gamma": g, "omega0": w0, "a": a, "D": D, "noise_std": float(np.sqrt(R))}
    errs = {k: float("nan") for k in _LIK_NAMES}
    if errors:
        errs.update(_hessian_errors(f, x, vals, noise))
    span = float((t.size - 1) * h)
    return LikelihoodFit(t0, g, w0, D, a, vals["noise_std"], errs, h, float(velocity_threshold), n_obs, span, fx)


def _fd_steps(x: np.ndarray) -> np.ndarray:
    hs = np.maximum(np.abs(x) * 1e-3, 1e-6)
    hs[0] = max(abs(x[0]) * 1e-5, 1e-9)
    hs[1] = max(abs(x[1]) * 1e-3, 1e-7)
    return hs


def _fd_hessian(f, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference gradient and Hessian of f at x."""
    n = x.size
    hs = _fd_steps(x)
    H = np.empty((n, n))
    G = np.empty(n)
    f0 = f(x)
    for i in range(n):
        ei = np.zeros(n); ei[i] = hs[i]
        fp, fm = f(x + ei), f(x - ei)
        G[i] = (fp - fm) / (2 * hs[i])
        H[i, i] = (fp - 2 * f0 + fm) / hs[i] ** 2
        for j in range(i + 1, n):
            ej = np.zeros(n); ej[j] = hs[j]
            H[i, j] = H[j, i] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (
                4 * hs[i] * hs[j])
    return G, H


def _newton_polish(f, x: np.ndarray, fx: float, iterations: int = 2) -> tuple[np.ndarray, float]:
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


def _hessian_errors(f, x: np.ndarray, vals: dict[str, float], noise: bool) -> dict[str, float]:
    """Standard errors from a central-difference Hessian in the fitted coordinates (delta method)."""
    n = x.size
    _, H = _fd_hessian(f, x)
    try:
        cov = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return {}
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    names = _LIK_NAMES[: n]
    out = {}
    for k, name in enumerate(names):
        out[name] = float(se[k] if k < 2 else vals[name] * se[k])   # log coordinates: d exp(u) = exp(u) du
    if not noise:
        out["noise_std"] = float("nan")
    return out
