"""Estimates with honest uncertainties and machine-readable validity: the naming scheme of results.json.

Every number the analysis *estimates* is an :class:`Estimate`; in
``results.json`` (flat dotted keys, SI units) an estimate ``X`` (e.g.
``torque.gamma_shape``, ``friction.gamma``, ``stochastic_torque.D``) is
written as four keys:

``X``
    the value (SI units, as documented for the key), or null when not resolved;
``X_err``
    its 1-sigma standard error, which accounts for the correlation along the
    record (``err_method`` below says how it was obtained); null when not resolved;
``X_ci``
    ``[lo, hi]``, the 95 % confidence interval (the level is
    ``options.confidence``); ``[null, null]`` when not resolved;
``validity.X``
    ``{"resolved": bool, "code": str | null, "reason": str | null, "err_method": str | null,
    "raw_value": float | null}``.
    ``resolved`` true means X, X_err and X_ci are numbers; false means all
    three are null and ``code`` says why in one word (below) and ``reason``
    in a sentence with the numbers that decided it. ``raw_value`` is the
    number the fit produced for an estimate that is *not* resolved (a
    rejected, out-of-range or wrong-model fit), machine-readable for
    diagnosis and never a result; null when the estimate is resolved or no
    number was produced.

List-valued estimates (``sum_variable.measured_r`` and ``sum_variable.kotz_r``,
one entry per block length M) follow the same scheme with lists: ``X`` and
``X_err`` are lists, ``X_ci`` a list of pairs, and one ``validity.X`` record
covers the list (an entry that alone is not resolved is null); its
``raw_value`` is a list with one entry per M.

Codes (``validity.X.code``)
---------------------------
``short_record``
    the record holds too few independent pieces: fewer than
    ``options.min_blocks`` plate-angle blocks of at least
    ``options.min_block_correlation_angles`` correlation angles each (below
    about 10 correlation angles most landscape statistics are not resolved,
    physics.md), or a fit range the record cannot cover (a spectrum whose
    corner lies below its lowest wavenumber);
``few_events``
    too few slip events, stationary points or samples for the statistic
    (the minimum is named in ``reason``);
``model_rejected``
    the data do not support the model the estimate assumes (a power-law
    exponent that is not preferred to the alternatives by Vuong's test; a
    Gamma fit of a series with too many non-positive samples; the binned
    friction fit where the landscape biases the binned means);
``wrong_landscape``
    the fit's model of the landscape is not the record's (the friction
    likelihood models an OU landscape; the scene carried by the bag has
    another law);
``at_bound``
    the optimum lies at a bound of the parameter space or outside the range
    of the data (omega0 above the fastest slip, a noise or diffusion
    strength driven to zero): a bound, not a measurement;
``fit_failed``
    the numerical fit did not converge or was not defined;
``no_data``
    the input of the statistic is absent (no encoder topic, no slip);
``not_computed``
    switched off by an option (e.g. ``friction_method: binned``);
``no_uncertainty``
    a value was computed but its uncertainty could not be (the bootstrap
    replicates failed): not reported, because a number without an error bar
    is not a result.

Uncertainty methods (``validity.X.err_method``)
-----------------------------------------------
``block_bootstrap``
    non-overlapping block bootstrap over plate-angle blocks (Carlstein /
    Kunsch): the record's angle span is cut into ``record.blocks`` equal
    blocks of ``record.block_length`` rad (``options.block_correlation_angles``
    times ``record.phi_c``, the longer of the correlation angles of the
    torque and of tau_s; at least ``options.min_block_correlation_angles``
    of them), the blocks are drawn with replacement
    ``options.uncertainty_replicates`` times (seed ``uncertainty.seed``), and
    the statistic is recomputed from the resampled blocks' sufficient
    statistics. Slip events, detachment and stationary points are assigned
    to blocks by their plate angle. Statistics of lagged products
    (autocorrelation, spectrum, sum variable) resample the blocks of the
    lagged-product series ("blocks of blocks"). ``X_err`` is the replicates'
    spread (half their central 68 %) times sqrt(K / (K - 1) / f), f the
    fraction of the variance of an exponentially correlated sum a block
    keeps (:attr:`shear_cell.analysis.uncertainty.BlockPlan.error_factor`);
    ``X_ci`` is centred on the bias-corrected value (the basic bootstrap's
    centre), ``-+ t X_err`` with the Student quantile of ``blocks - 1``
    degrees of freedom, on the log scale for positive quantities.
``sandwich``
    the friction likelihood: the Huber sandwich covariance H^-1 J H^-1 with
    J summed over the same plate-angle blocks (per-grid-point score
    contributions added within each block), H the observed information;
    never below H^-1 (with few blocks J scatters low).
``stretch_bound``
    ``velocity.mean``: the plate angle is the drive angle minus the spring
    stretch, so the mean velocity over a window differs from the drive's
    by the stretch difference at its ends over its duration; the window runs
    from the second to the last slip start (the spring loaded, the stretch
    alike at both ends) and the error is the spread of that difference
    (:mod:`shear_cell.analysis.stages.velocity`).

What each uncertainty was checked against (coverage of the 95 % interval
over seeds of records with known truth) is measured by
``bench/bench_calibration.py`` (table in bench/README.md) and, shortened,
by ``test/test_calibration.py``.

Numbers without an uncertainty are descriptive, not estimates: counts
(``events.count``, ``torque.n``), the record's length and block plan
(``record.*``), options, thresholds, histograms, and the Kolmogorov-Smirnov
distances ``sum_variable.ks_to_M1`` (a description of how close the
rescaled PDFs are, not an estimate of a parameter).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

__all__ = [
    "CODES",
    "ERR_METHODS",
    "Code",
    "ErrMethod",
    "Estimate",
    "EstimateList",
    "Validity",
    "flat_estimate",
]

Code = Literal["short_record", "few_events", "model_rejected", "wrong_landscape", "at_bound", "fit_failed",
               "no_data", "not_computed", "no_uncertainty"]
ErrMethod = Literal["block_bootstrap", "sandwich", "stretch_bound"]
#: every validity code (see the module docstring)
CODES: tuple[str, ...] = ("short_record", "few_events", "model_rejected", "wrong_landscape", "at_bound",
                          "fit_failed", "no_data", "not_computed", "no_uncertainty")
#: every uncertainty method (see the module docstring)
ERR_METHODS: tuple[str, ...] = ("block_bootstrap", "sandwich", "stretch_bound")

_NAN = float("nan")


@dataclass(frozen=True)
class Validity:
    """Whether an estimate is resolved, and if not, why (``code``) and how we know (``reason``).

    Attributes
    ----------
    resolved : bool
        True: the value, its error and interval are reported.
    code : str or None
        One of :data:`CODES` when not resolved.
    reason : str or None
        A sentence with the numbers that decided it.
    err_method : str or None
        How the uncertainty was obtained (one of :data:`ERR_METHODS`).
    """

    resolved: bool
    code: Code | None = None
    reason: str | None = None
    err_method: ErrMethod | None = None

    def as_dict(self, raw_value: float | list[float | None] | None = None) -> dict[str, Any]:
        """The ``validity.X`` record of results.json (``raw_value``: the unresolved fit's number, or None)."""
        return {"resolved": self.resolved, "code": self.code, "reason": self.reason, "err_method": self.err_method,
                "raw_value": raw_value}


@dataclass(frozen=True)
class Estimate:
    """A value with its 1-sigma error and confidence interval, or an unresolved estimate.

    Attributes
    ----------
    value : float
        The estimate (SI units); NaN when not resolved.
    err : float
        1-sigma standard error (same units); NaN when not resolved.
    ci : tuple of float
        Confidence interval (lo, hi); NaNs when not resolved.
    validity : Validity
    raw : float
        The number the fit produced, also when it is not resolved (for the
        reason text and for diagnosis; never written as a result).
    """

    value: float
    err: float
    ci: tuple[float, float]
    validity: Validity
    raw: float = _NAN

    @property
    def resolved(self) -> bool:
        """True when value, err and ci are reported."""
        return self.validity.resolved

    @staticmethod
    def make(value: float, err: float, ci: tuple[float, float], method: ErrMethod) -> Estimate:
        """A resolved estimate; unresolved (``no_uncertainty`` / ``fit_failed``) if a number is not finite."""
        value, err = float(value), float(err)
        lo, hi = float(ci[0]), float(ci[1])
        if not math.isfinite(value):
            return Estimate.unresolved("fit_failed", "the estimate is not a finite number", raw=value)
        if not (math.isfinite(err) and err >= 0 and math.isfinite(lo) and math.isfinite(hi)):
            return Estimate.unresolved("no_uncertainty", f"value {value:.4g}: its uncertainty could not be "
                                       "estimated", raw=value)
        return Estimate(value, err, (lo, hi), Validity(True, err_method=method), value)

    @staticmethod
    def unresolved(code: Code, reason: str, raw: float = _NAN) -> Estimate:
        """An estimate that is not reported, with its code and reason."""
        return Estimate(_NAN, _NAN, (_NAN, _NAN), Validity(False, code, reason), float(raw))

    def gate(self, ok: bool, code: Code, reason: str) -> Estimate:
        """This estimate if ``ok`` (or already unresolved), else unresolved with ``code`` and ``reason``."""
        if ok or not self.resolved:
            return self
        return Estimate.unresolved(code, reason, raw=self.value)

    def with_method(self, method: ErrMethod) -> Estimate:
        """The same estimate with another ``err_method`` recorded."""
        if not self.resolved:
            return self
        return replace(self, validity=replace(self.validity, err_method=method))

    @property
    def raw_value(self) -> float | None:
        """The unresolved fit's number (``validity.X.raw_value``); None when resolved or when there is none."""
        return None if self.resolved or not math.isfinite(self.raw) else float(self.raw)

    def flat(self, key: str) -> dict[str, Any]:
        """``{X, X_err, X_ci, validity.X}`` entries (NaN where not resolved; JSON writes null)."""
        return {key: self.value, f"{key}_err": self.err, f"{key}_ci": [self.ci[0], self.ci[1]],
                f"validity.{key}": self.validity.as_dict(self.raw_value)}


@dataclass(frozen=True)
class EstimateList:
    """One estimate per entry of a list (e.g. per block length M), with one validity record for the list."""

    items: tuple[Estimate, ...]
    validity: Validity

    @property
    def resolved(self) -> bool:
        """True when the list is reported (single entries may still be unresolved)."""
        return self.validity.resolved

    @property
    def values(self) -> list[float]:
        """Values (NaN for unresolved entries or an unresolved list)."""
        return [e.value if self.resolved else _NAN for e in self.items]

    @staticmethod
    def of(items: Sequence[Estimate], validity: Validity | None = None) -> EstimateList:
        """The list; its validity defaults to resolved when any entry is (with that entry's method)."""
        its = tuple(items)
        if validity is None:
            ok = [e for e in its if e.resolved]
            if ok:
                validity = Validity(True, err_method=ok[0].validity.err_method)
            elif its:
                validity = its[0].validity
            else:
                validity = Validity(False, "no_data", "no entries")
        return EstimateList(its, validity)

    @staticmethod
    def unresolved(n: int, code: Code, reason: str) -> EstimateList:
        """``n`` unresolved entries under one reason."""
        e = Estimate.unresolved(code, reason)
        return EstimateList((e,) * n, e.validity)

    def flat(self, key: str) -> dict[str, Any]:
        """``{X: [...], X_err: [...], X_ci: [[lo, hi], ...], validity.X}`` entries."""
        on = self.resolved
        return {key: [e.value if on else _NAN for e in self.items],
                f"{key}_err": [e.err if on else _NAN for e in self.items],
                f"{key}_ci": [[e.ci[0], e.ci[1]] if on else [_NAN, _NAN] for e in self.items],
                f"validity.{key}": self.validity.as_dict(self._raw_values())}

    def _raw_values(self) -> list[float | None] | None:
        """Per entry, the number not reported (an unresolved entry's raw fit; every entry's value when the
        list is not resolved); None when there is none."""
        on = self.resolved
        raws = [e.raw_value if (on or not e.resolved) else e.value for e in self.items]
        return raws if any(r is not None for r in raws) else None


def flat_estimate(key: str, est: Estimate | EstimateList | None, *, absent: tuple[Code, str] | None = None
                  ) -> dict[str, Any]:
    """Flat entries of ``est`` under ``key``; ``None`` becomes an unresolved estimate (``absent`` or no_data)."""
    if est is None:
        code, reason = absent or ("no_data", "not computed: its input is absent")
        est = Estimate.unresolved(code, reason)
    return est.flat(key)
