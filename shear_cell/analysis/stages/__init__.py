"""The analysis stages, one typed result each (see :mod:`shear_cell.analysis.pipeline` for the order)."""
from __future__ import annotations

from shear_cell.analysis.stages.correlation import CorrelationOptions, CorrelationResult
from shear_cell.analysis.stages.events import EventOptions, EventsResult, EventStatistics
from shear_cell.analysis.stages.friction import FrictionOptions, FrictionResult
from shear_cell.analysis.stages.landscape import LandscapeOptions, LandscapeResult
from shear_cell.analysis.stages.record import AngleSeries, EstimatorOptions, RecordInfo
from shear_cell.analysis.stages.recorded import TorqueSummary
from shear_cell.analysis.stages.sum_variable import SumVariableOptions, SumVariableResult
from shear_cell.analysis.stages.torque import TorqueMoments, TorqueOptions, TorqueResult
from shear_cell.analysis.stages.velocity import VelocityResult

__all__ = ["AngleSeries", "CorrelationOptions", "CorrelationResult", "EstimatorOptions", "EventOptions",
           "EventStatistics", "EventsResult", "FrictionOptions", "FrictionResult", "LandscapeOptions",
           "LandscapeResult", "RecordInfo", "SumVariableOptions", "SumVariableResult", "TorqueMoments",
           "TorqueOptions", "TorqueResult", "TorqueSummary", "VelocityResult"]
