"""Joint maximum-likelihood fit of friction law and landscape (Kalman filter in angle).

On the uniform angle grid phi_k = k h the torque is

    y_k = tau_d(v_k; tau0, gamma, omega0) + s_k + e_k,     e_k ~ N(0, R)
    s_k = rho s_{k-1} + w_k,   rho = exp(-a h),  w_k ~ N(0, (D/a)(1 - rho^2))

with s the Ornstein-Uhlenbeck landscape tau_s (exact transition over h,
stationary start N(0, D/a)) and e the estimator's noise. Grid points where
the plate is slow (v <= threshold) are treated as missing (the filter
predicts through them). The likelihood is computed exactly by a scalar
Kalman filter and maximized over (tau0, gamma, omega0, D, a, R).

Why, in addition to the paper's velocity-binned fit: the plate runs faster
where the landscape is low, so the binned mean torque is tau_d(v) +
E[tau_s | v], and E[tau_s | v] varies with v by about as much as tau_d
does in the stick-slip regime (measured on the ``recovery`` scene). The
state-space likelihood conditions on the velocity, which depends only on
the landscape already traversed, so it stays consistent under this
selection. It also gives D and a from the same fit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import minimize

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["StateSpaceFit", "fit_state_space", "kalman_nll"]


@njit(cache=True)
def _nll(y: np.ndarray, v: np.ndarray, obs: np.ndarray, tau0: float, gamma: float, omega0: float,
         D: float, a: float, R: float, h: float) -> float:
    rho = np.exp(-a * h)
    var0 = D / a
    q = var0 * (1.0 - rho * rho)
    m = 0.0
    P = var0
    nll = 0.0
    for k in range(y.size):
        if k > 0:
            m = rho * m
            P = rho * rho * P + q
        if obs[k]:
            mu = tau0 + gamma * (v[k] - 2.0 * omega0 * np.log1p(v[k] / omega0))
            r = y[k] - mu - m
            S = P + R
            nll += 0.5 * (np.log(2.0 * np.pi * S) + r * r / S)
            K = P / S
            m = m + K * r
            P = (1.0 - K) * P
    return nll


def kalman_nll(y: np.ndarray, v: np.ndarray, observed: np.ndarray, *, tau0: float, gamma: float, omega0: float,
               D: float, a: float, R: float, step: float) -> float:
    """Negative log-likelihood of the model above (nats)."""
    return float(_nll(np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(np.maximum(v, 0.0), dtype=float),
                      np.ascontiguousarray(observed, dtype=np.bool_), tau0, gamma, omega0, D, a, R, step))


@dataclass(frozen=True)
class StateSpaceFit:
    """Maximum-likelihood estimates and standard errors (inverse Hessian).

    Attributes
    ----------
    tau0, gamma, omega0 : float
        Friction law (N m, N m s/rad, rad/s).
    D, a : float
        Landscape (N^2 m^2/rad, 1/rad).
    R : float
        Measurement-noise variance (N^2 m^2).
    errors : dict
        Standard error of each parameter (same units).
    n_observed : int
        Grid points used as observations.
    nll : float
        Minimized negative log-likelihood.
    """

    tau0: float
    gamma: float
    omega0: float
    D: float
    a: float
    R: float
    errors: dict[str, float]
    n_observed: int
    nll: float


_NAMES = ("tau0", "gamma", "omega0", "D", "a", "R")


def _unpack(p: np.ndarray) -> tuple[float, ...]:
    return (p[0], p[1], float(np.exp(p[2])), float(np.exp(p[3])), float(np.exp(p[4])), float(np.exp(p[5])))


def fit_state_space(tau: np.ndarray, v: np.ndarray, *, step: float, velocity_threshold: float,
                    start: dict[str, float] | None = None) -> StateSpaceFit:
    """Fit (tau0, gamma, omega0, D, a, R) by maximum likelihood.

    Parameters
    ----------
    tau : array_like
        Torque on the angle grid (N m).
    v : array_like
        Plate velocity on the grid (rad/s).
    step : float
        Grid step (rad).
    velocity_threshold : float
        Grid points with v <= threshold are not observed (rad/s).
    start : dict, optional
        Starting values (keys as the attributes); default from the data.

    Raises
    ------
    AnalysisError
        Fewer than 50 observed grid points, or no convergence.
    """
    y = np.asarray(tau, dtype=float)
    vv = np.asarray(v, dtype=float)
    if y.shape != vv.shape or y.ndim != 1:
        raise ParameterError("tau/v", (y.shape, vv.shape), "1-D arrays of equal length on the angle grid")
    if not step > 0:
        raise ParameterError("state_space.step", step, "a grid step > 0 (rad)")
    obs = (vv > velocity_threshold) & np.isfinite(y) & np.isfinite(vv)
    n_obs = int(obs.sum())
    if n_obs < 50:
        raise AnalysisError(f"state-space fit: {n_obs} observed grid points, need >= 50")
    yo, vo = y[obs], vv[obs]
    var = float(np.var(yo))
    s = dict(tau0=float(np.median(yo)), gamma=float(max(np.polyfit(vo, yo, 1)[0], 1e-3 * var ** 0.5 / max(vo.mean(), 1e-12))),
             omega0=float(np.median(vo)), D=var * 1.0, a=1.0, R=var * 1e-2)
    if start:
        s.update(start)
    x0 = np.array([s["tau0"], s["gamma"], np.log(s["omega0"]), np.log(s["D"]), np.log(s["a"]), np.log(s["R"])])
    yc = np.ascontiguousarray(np.where(obs, y, 0.0))
    vc = np.ascontiguousarray(np.maximum(np.where(obs, vv, 0.0), 0.0))

    def f(p: np.ndarray) -> float:
        val = _nll(yc, vc, obs, *_unpack(p), step)
        return float(val) if np.isfinite(val) else 1e300

    res = minimize(f, x0, method="Nelder-Mead",
                   options={"xatol": 1e-7, "fatol": 1e-7, "maxiter": 8000, "maxfev": 12000, "adaptive": True})
    res = minimize(f, res.x, method="BFGS", options={"gtol": 1e-6, "maxiter": 500})
    p = res.x
    if not np.isfinite(res.fun):
        raise AnalysisError("state-space fit did not converge")
    # Standard errors from a central-difference Hessian in the fitted coordinates.
    hstep = np.maximum(np.abs(p) * 1e-4, 1e-6)
    n = p.size
    H = np.empty((n, n))
    f0 = f(p)
    for i in range(n):
        for j in range(i, n):
            ei = np.zeros(n); ei[i] = hstep[i]
            ej = np.zeros(n); ej[j] = hstep[j]
            if i == j:
                H[i, i] = (f(p + ei) - 2 * f0 + f(p - ei)) / hstep[i] ** 2
            else:
                H[i, j] = H[j, i] = (f(p + ei + ej) - f(p + ei - ej) - f(p - ei + ej) + f(p - ei - ej)) / (
                    4 * hstep[i] * hstep[j])
    vals = _unpack(p)
    try:
        cov = np.linalg.inv(H)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
        # log-parametrized entries: delta method
        errs = [se[0], se[1]] + [vals[k] * se[k] for k in range(2, 6)]
    except np.linalg.LinAlgError:
        errs = [float("nan")] * 6
    return StateSpaceFit(*(float(x) for x in vals), dict(zip(_NAMES, (float(e) for e in errs))), n_obs, float(res.fun))
