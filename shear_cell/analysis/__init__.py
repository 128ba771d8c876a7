"""Offline analysis of shear-cell data: every statistic of the study (physics.md), with uncertainties.

Pure functions on arrays and frozen dataclasses:

- :mod:`~shear_cell.analysis.results` -- the naming scheme of results.json (``X``, ``X_err``, ``X_ci``,
  ``validity.X``), :class:`Estimate`, validity codes
- :mod:`~shear_cell.analysis.uncertainty` -- plate-angle blocks and the block bootstrap
- :mod:`~shear_cell.analysis.calibration` -- synthetic records with known truth, coverage of the intervals
- :mod:`~shear_cell.analysis.stages` -- the stages (record, torque, correlation, sum variable, friction,
  landscape, events, velocity), one typed result each, each with its options
- :mod:`~shear_cell.analysis.options` -- every stage's options in one validated mapping
- :mod:`~shear_cell.analysis.pipeline` -- arrays or a bag -> :class:`AnalysisResults`, results.json
- statistics on arrays: :mod:`~shear_cell.analysis.torque_pdf` (histogram, Gamma MLE, P(z)),
  :mod:`~shear_cell.analysis.autocorrelation` (C(dphi), exponential fit),
  :mod:`~shear_cell.analysis.sum_variable` (Z_M, Kotz r(M)), :mod:`~shear_cell.analysis.friction_fit`
  (binned and likelihood tau_d fits), :mod:`~shear_cell.analysis.bootstrap` (bias correction of the
  likelihood), :mod:`~shear_cell.analysis.spectrum` (S(k), 2D/(a^2+k^2)), :mod:`~shear_cell.analysis.powerlaw`
  (Clauset power law, Vuong tests), :mod:`~shear_cell.analysis.weibull`, :mod:`~shear_cell.analysis.peak`,
  :mod:`~shear_cell.analysis.velocity`
- :mod:`~shear_cell.analysis.report` -- figures and report.html (the only matplotlib user; not imported here)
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
from shear_cell.analysis.results import Estimate, EstimateList, Validity

__all__ = ["AnalysisOptions", "AnalysisResults", "BiasCorrection", "BootstrapCorrector", "Estimate",
           "EstimateList", "Validity", "analyze_arrays", "analyze_bag", "analyze_chunks", "options_from_mapping",
           "write_results_json"]
