"""Offline analysis of shear-cell data: every statistic of the study (physics.md).

Pure functions on arrays and frozen dataclasses, one module per statistic:

- :mod:`~shear_cell.analysis.torque_pdf` -- histogram, moments, Gamma MLE with CI, P(z)
- :mod:`~shear_cell.analysis.autocorrelation` -- C(dphi) and its exponential fit (phi_c)
- :mod:`~shear_cell.analysis.sum_variable` -- Z_M, KS distances, Kotz r(M)
- :mod:`~shear_cell.analysis.friction_fit` -- tau_d fit: Kalman likelihood in angle (default) and the
  paper's velocity-binned means
- :mod:`~shear_cell.analysis.bootstrap` -- paired parametric-bootstrap bias correction of the likelihood
  fit (the estimator's smoothing), from the record's scene
- :mod:`~shear_cell.analysis.peak` -- peak of a log-binned PDF (slip durations, sizes)
- :mod:`~shear_cell.analysis.spectrum` -- Welch spectrum of tau_s, fit 2D/(a^2+k^2)
- :mod:`~shear_cell.analysis.powerlaw` -- Clauset-Shalizi-Newman power law, Vuong tests
- :mod:`~shear_cell.analysis.weibull` -- Weibull fit of the peak (mode, mean)
- :mod:`~shear_cell.analysis.velocity` -- velocity PDF
- :mod:`~shear_cell.analysis.pipeline` -- arrays or a bag -> :class:`AnalysisResults`, results.json
- :mod:`~shear_cell.analysis.report` -- figures and report.html (the only matplotlib user;
  not imported here)
"""
from __future__ import annotations

from shear_cell.analysis.bootstrap import BiasCorrection, BootstrapCorrector
from shear_cell.analysis.options import AnalysisOptions, options_from_mapping
from shear_cell.analysis.pipeline import (
                                          AnalysisResults,
                                          analyze_arrays,
                                          analyze_bag,
                                          analyze_chunks,
                                          write_results_json,
)

__all__ = ["AnalysisOptions", "AnalysisResults", "BiasCorrection", "BootstrapCorrector", "analyze_arrays",
           "analyze_bag", "analyze_chunks", "options_from_mapping", "write_results_json"]
