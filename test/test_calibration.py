"""Coverage of the reported uncertainties against known truth (the short version of bench/bench_calibration.py).

Synthetic records with a closed-form truth (shear_cell.analysis.calibration)
go through the analysis stages; over independent seeds the reported 95 %
intervals must cover the truth in most seeds, and the errors must be of
the size of the reported ones (rms of (X - truth) / X_err near 1). Errors that
ignored the correlation along the record (blocks of 0.05 correlation
angles, nothing else changed) cover the truth in 0-33 % of the seeds here,
with rms 4-7. The full table, at two record lengths and 200 seeds:
bench/README.md.
"""
from __future__ import annotations

import pytest

from shear_cell.analysis.calibration import coverage, events_case, landscape_case, likelihood_case
from shear_cell.analysis.options import AnalysisOptions

OPTS = AnalysisOptions(uncertainty_replicates=100, M=(1, 16))
SEEDS = range(1, 25)


def _check(cov, *, min_resolved: float, min_covered: float) -> None:
    for c in cov:
        assert c.resolved >= min_resolved * c.seeds, (c.quantity, c.resolved, c.codes)
        assert c.covered >= min_covered, (c.quantity, c.covered, c.rms_z)
        assert 0.4 < c.rms_z < 2.5, (c.quantity, c.rms_z)          # errors neither far too small nor too large
        assert abs(c.mean_z) < 1.0, (c.quantity, c.mean_z)          # no bias large against the error


def test_landscape_statistics_cover_the_truth() -> None:
    """Gamma(10) series, correlation exp(-a dphi), 80 correlation angles: torque moments and Gamma shape,
    phi_c = 1/a, Z_M shapes (Kotz, exact here), spectrum D and a."""
    trials = [landscape_case(s, record=80, points_per_corr=20, M=(1, 16), options=OPTS) for s in SEEDS]
    _check(coverage(trials), min_resolved=0.9, min_covered=0.75)


@pytest.fixture(scope="module")
def event_trials():
    return [events_case(s, record=80, options=OPTS) for s in SEEDS]


def test_event_statistics_cover_the_truth(event_trials) -> None:
    """Correlated events (20 per correlation angle, one OU process sets rate, durations and sizes), 80
    correlation angles: rate per rad, duration mean, median, Weibull mode / mean / shape, log-mode."""
    cov = [c for c in coverage(event_trials) if c.quantity != "events.size.exponent"]
    _check(cov, min_resolved=0.9, min_covered=0.75)


def test_power_law_exponent_only_where_the_data_support_it(event_trials) -> None:
    """The Pareto sizes' exponent: reported only when the power law beats the alternatives; when it is, it
    covers the truth."""
    (c,) = [c for c in coverage(event_trials) if c.quantity == "events.size.exponent"]
    assert set(c.codes) <= {"model_rejected"}
    if c.resolved >= 5:
        assert c.covered >= 0.75, c


def test_friction_likelihood_sandwich_covers_the_truth() -> None:
    """tau_d(v) + OU landscape + white noise, exogenous velocity, 40 correlation angles, 6 seeds: the
    block-sandwich intervals of tau0, gamma, omega0, D and a contain the truth in at least 5 of the 6."""
    trials = [likelihood_case(s, record=40, step=2e-3, options=OPTS) for s in range(1, 7)]
    for c in coverage(trials):
        assert c.resolved == c.seeds and c.covered >= 5 / 6, c
        assert c.rms_z < 2.0, c
