"""Stage: the stochastic torque tau_s = tau - tau_d(phi') on the angle grid: spectrum (D, a), std, phi_c.

The spectrum is fitted by 2D / (a^2 + k^2) (:mod:`shear_cell.analysis.spectrum`).
The estimate is Welch's Hann-segment estimator written on the
autocovariance (:func:`~shear_cell.analysis.spectrum.lag_window_spectrum`),
so that the block bootstrap can resample it: each replicate's
autocovariance (blocks of lagged products) gives a replicate spectrum,
refitted the same way. ``stochastic_torque.a`` is not resolved
(``short_record``) when the fitted corner lies below the lowest wavenumber
of the segment; D then comes from the 2D/k^2 asymptote.
``stochastic_torque.a_from_autocorrelation`` is 1/phi_c of tau_s's own
autocorrelation (same bootstrap).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.autocorrelation import AutocorrelationFit, autocovariance
from shear_cell.analysis.friction_fit import FrictionFit
from shear_cell.analysis.heap import release_free_heap
from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.results import Code, Estimate
from shear_cell.analysis.spectrum import SpectrumFit, fit_ou_spectrum, lag_window_spectrum
from shear_cell.analysis.stages.correlation import CorrelationOptions, correlation_point, run_correlation
from shear_cell.analysis.uncertainty import BlockPlan, interval, replicate_autocovariances
from shear_cell.errors import AnalysisError

__all__ = ["CORNER_MAX_FRACTION", "LandscapeOptions", "LandscapeResult", "estimator_wavenumber_limit",
           "run_landscape", "spectrum_estimates"]

#: the fitted corner a must lie below this fraction of the largest fitted wavenumber (a decade of 2D/k^2 above
#: it at the default k range); else the spectrum is flat (white noise) and D, a are at the range's bound
CORNER_MAX_FRACTION = 0.3


@dataclass(frozen=True)
class LandscapeOptions:
    """Options of the stochastic-torque spectrum."""

    welch_nperseg: int = option(32768, "spectrum segment (grid points; 32.8 rad at 1 mrad): the lowest "
                                "wavenumber is 2 pi / (welch_nperseg grid_step)")
    spectrum_k_max: float | None = option(None, "largest wavenumber fitted; null = min(Nyquist/5, the "
                                          "estimator's bandwidth)", "1/rad")

    def __post_init__(self) -> None:
        require(self, "welch_nperseg", is_int(self.welch_nperseg, 16), "an integer >= 16")
        require(self, "spectrum_k_max", is_pos(self.spectrum_k_max, allow_none=True), "null or a value > 0")
        chain_post_init(self, LandscapeOptions)


def estimator_wavenumber_limit(rate: float, window: int, polyorder: int, v: np.ndarray) -> float:
    """Largest angle wavenumber (rad^-1) the torque estimate resolves: 0.3 * 2 pi f_c / v_90.

    f_c ~ rate (polyorder + 1) / (3.2 window - 4.6) is the -3 dB frequency of
    the SG smoother (Schafer, IEEE Signal Proc. Mag. 28, 111 (2011)); at
    plate velocity v a time frequency f maps to the wavenumber 2 pi f / v.
    v_90 is the 90th percentile of the grid velocities.
    """
    f_c = rate * (polyorder + 1) / (3.2 * window - 4.6)
    v90 = float(np.percentile(v, 90)) if v.size else 0.0
    return 0.3 * 2 * np.pi * f_c / v90 if v90 > 0 else float("inf")


@dataclass(frozen=True)
class LandscapeResult:
    """tau_s statistics with uncertainties.

    Attributes
    ----------
    D : Estimate
        N^2 m^2/rad (spectrum).
    a : Estimate
        1/rad (spectrum corner).
    std : Estimate
        Standard deviation of tau_s (N m).
    a_from_autocorrelation : Estimate
        1/phi_c of tau_s (1/rad).
    tau_s : ndarray or None
        tau_s on the grid (N m).
    spectrum : SpectrumFit or None
        The data's spectrum and fit (figures).
    autocorrelation : AutocorrelationFit or None
        tau_s's autocorrelation fit.
    notes : tuple of str
    """

    D: Estimate
    a: Estimate
    std: Estimate
    a_from_autocorrelation: Estimate
    tau_s: np.ndarray | None
    spectrum: SpectrumFit | None
    autocorrelation: AutocorrelationFit | None
    notes: tuple[str, ...] = ()

    def flat(self) -> dict[str, object]:
        """results.json entries (``stochastic_torque.*``)."""
        out: dict[str, object] = {}
        for k in ("D", "a", "std", "a_from_autocorrelation"):
            out.update(getattr(self, k).flat(f"stochastic_torque.{k}"))
        sp = self.spectrum
        out["stochastic_torque.k_range"] = list(sp.k_range) if sp else [math.nan, math.nan]
        return out

    @staticmethod
    def absent(code: Code, reason: str) -> LandscapeResult:
        """No tau_s."""
        e = Estimate.unresolved(code, reason)
        return LandscapeResult(e, e, e, e, None, None, None, (reason,))


def _fit(c: np.ndarray, step: float, n: int, k_max: float, start: tuple[float, float] | None = None) -> SpectrumFit:
    return fit_ou_spectrum(lag_window_spectrum(c, step=step, n_total=n), k_max=k_max, start=start)


#: values (replicates x lags) of the replicates' autocovariances held at once (memory bound, 8 bytes each)
REPLICATE_BATCH_VALUES = 1 << 20


def spectrum_estimates(tau_s: np.ndarray, step: float, plan: BlockPlan, *, nperseg: int,
                       k_max: float) -> tuple[Estimate, Estimate, Estimate, SpectrumFit, tuple[str, ...]]:
    """(D, a, std) of the series ``tau_s`` (N m on a ``step`` rad grid) from its spectrum, block-bootstrapped.

    Raises
    ------
    AnalysisError
        The spectrum cannot be fitted (too few wavenumbers in range).
    """
    notes: list[str] = []
    n = tau_s.size
    nlag = min(nperseg, n // 2)   # a replicate needs every lag from several blocks
    sp = _fit(autocovariance(tau_s, max_lag=nlag - 1), step, n, k_max)   # in blocks for a long series
    reps = np.full((plan.replicates, 3), np.nan)
    if plan.resolved:
        # replicates' autocovariances a batch of rows at a time: (rows, nlag) arrays, bounded whatever the length
        rows = max(1, REPLICATE_BATCH_VALUES // max(nlag, 1))
        release_free_heap()   # the data's autocovariance and fit: their pages would stay resident under the batches
        for lo, batch in replicate_autocovariances(tau_s, plan, nlag, rows):
            cs = np.nan_to_num(batch, copy=False)
            for i, c in enumerate(cs, start=lo):
                try:
                    f = _fit(c, step, n, k_max, start=(sp.D, sp.a) if sp.resolved else None)
                except (AnalysisError, ValueError):
                    continue
                reps[i] = (f.D, f.a, math.sqrt(max(c[0], 0.0)))
    D = interval(sp.D, reps[:, 0], plan, positive=True)
    if sp.resolved:
        a = interval(sp.a, reps[:, 1], plan, positive=True)
    else:
        why = (f"corner a below the lowest wavenumber {sp.k_range[0]:.3g} 1/rad of the {nlag * step:.3g} rad "
               "segment: a not resolved, D from the 2D/k^2 asymptote")
        a = Estimate.unresolved("short_record", why)
        notes.append(f"spectrum: {why}")
    k_hi = sp.k_range[1]
    if sp.resolved and sp.a > CORNER_MAX_FRACTION * k_hi:
        why = (f"the spectrum of tau_s is flat up to the largest fitted wavenumber (corner a {sp.a:.3g} 1/rad > "
               f"{CORNER_MAX_FRACTION:g} x {k_hi:.3g} 1/rad): white noise, no 2D/k^2 decay to fit D and a from")
        a = Estimate.unresolved("at_bound", why, raw=sp.a)
        D = Estimate.unresolved("at_bound", why, raw=sp.D)
        notes.append(f"spectrum: {why}")
    std = interval(float(np.std(tau_s)), reps[:, 2], plan, positive=True)
    return D, a, std, sp, tuple(notes)


def run_landscape(grid_tau: np.ndarray, grid_v: np.ndarray, step: float, tau_d: FrictionFit | None,
                  plan: BlockPlan, opts: LandscapeOptions, corr_opts: CorrelationOptions, *, rate: float,
                  window: int, polyorder: int) -> LandscapeResult:
    """The landscape stage: tau_s from the grid torque and velocity and the friction fit ``tau_d``."""
    if tau_d is None or grid_tau.size < 32:
        return LandscapeResult.absent("no_data", "no friction fit or too short an angle grid: no tau_s")
    tau_s = grid_tau - tau_d.tau_d(grid_v)
    k_max = opts.spectrum_k_max
    if k_max is None:
        k_max = min(math.pi / step / 5, estimator_wavenumber_limit(rate, window, polyorder, grid_v))
    try:
        D, a, std, sp, sp_notes = spectrum_estimates(tau_s, step, plan, nperseg=opts.welch_nperseg, k_max=k_max)
    except AnalysisError as err:
        e = Estimate.unresolved("fit_failed", f"spectrum: {err}")
        return LandscapeResult(e, e, e, e, tau_s, None, None, (f"spectrum: {err}",))
    notes = list(sp_notes)
    a_acf = Estimate.unresolved("fit_failed", "no autocorrelation of tau_s")
    acf_fit = None
    try:
        acf_fit = correlation_point(tau_s, step, corr_opts)
        cr = run_correlation(tau_s, step, plan, corr_opts, acf_fit)
        if cr.phi_c.resolved:
            a_acf = interval(1.0 / acf_fit.phi_c, 1.0 / cr.phi_c_replicates, plan, positive=True)
        else:
            v = cr.phi_c.validity
            a_acf = Estimate.unresolved(v.code or "fit_failed", v.reason or "", raw=1.0 / acf_fit.phi_c)
    except AnalysisError as err:
        notes.append(f"autocorrelation of tau_s: {err}")
    return LandscapeResult(D, a, std, a_acf, tau_s, sp, acf_fit, tuple(notes))

