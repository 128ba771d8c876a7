"""Analysis options: every stage's options in one validated, frozen mapping (``config/analysis.yaml``).

Each stage declares its own options, documented once in the field
declarations (:func:`shear_cell.analysis.option_fields.option`):

- :class:`~shear_cell.analysis.stages.record.EstimatorOptions` -- torque estimator, grid, slip threshold
- :class:`~shear_cell.analysis.uncertainty.UncertaintyOptions` -- block bootstrap, confidence level
- :class:`~shear_cell.analysis.stages.torque.TorqueOptions` -- torque PDFs
- :class:`~shear_cell.analysis.stages.correlation.CorrelationOptions` -- autocorrelation fit
- :class:`~shear_cell.analysis.stages.sum_variable.SumVariableOptions` -- Z_M
- :class:`~shear_cell.analysis.stages.friction.FrictionOptions` -- friction fits, bias correction
- :class:`~shear_cell.analysis.stages.landscape.LandscapeOptions` -- tau_s spectrum
- :class:`~shear_cell.analysis.stages.events.EventOptions` -- slip-event statistics

:class:`AnalysisOptions` inherits them all (flat names, as ``--set NAME=VALUE``
and the YAML file use them); its docstring and ``config/analysis.yaml``
are generated from the fields (``python -m shear_cell.analysis.options``
prints the file; a test checks that the shipped file is that output).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, fields
from typing import Any

import yaml

from shear_cell.analysis.option_fields import render_numpydoc, render_yaml
from shear_cell.analysis.stages.correlation import CorrelationOptions
from shear_cell.analysis.stages.events import EventOptions
from shear_cell.analysis.stages.friction import FrictionOptions
from shear_cell.analysis.stages.landscape import LandscapeOptions
from shear_cell.analysis.stages.record import EstimatorOptions
from shear_cell.analysis.stages.sum_variable import SumVariableOptions
from shear_cell.analysis.stages.torque import TorqueOptions
from shear_cell.analysis.uncertainty import UncertaintyOptions
from shear_cell.errors import ParameterError

__all__ = ["YAML_HEADER", "AnalysisOptions", "options_from_mapping", "options_yaml", "parse_option_items"]

YAML_HEADER = """Default options of `shear-cell analyze` (shear_cell.analysis.options.AnalysisOptions).
GENERATED from the option fields: python -m shear_cell.analysis.options > config/analysis.yaml
SI units: rad, rad/s, N m, s. null = take it from the bag's scene / the data."""


@dataclass(frozen=True)
class AnalysisOptions(EventOptions, LandscapeOptions, FrictionOptions, SumVariableOptions, CorrelationOptions,
                      TorqueOptions, UncertaintyOptions, EstimatorOptions):
    """Every option of the offline analysis (generated docstring below)."""


AnalysisOptions.__doc__ = render_numpydoc(AnalysisOptions, "Every option of the offline analysis (SI units), "
                                          "validated on construction (ParameterError names the option).")


def options_yaml() -> str:
    """The text of ``config/analysis.yaml``: every option, its default and its documentation."""
    return render_yaml(AnalysisOptions, YAML_HEADER)


def parse_option_items(items: list[str] | tuple[str, ...], *, flag: str = "--set") -> dict[str, Any]:
    """``OPTION=VALUE`` strings -> a mapping (values parsed as YAML scalars or lists).

    Raises
    ------
    ParameterError
        An item without ``=`` (named by ``flag``, the command-line option it came from).
    """
    data: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(flag, item, "OPTION=VALUE")
        data[key.strip()] = yaml.safe_load(value)
    return data


def _coerce(kind: str, key: str, value: Any) -> Any:
    """YAML scalars to the field's type: ints and numeric strings for floats, lists for tuples."""
    if value is None:
        return None
    try:
        if kind.startswith("float") and isinstance(value, (int, float, str)) and not isinstance(value, bool):
            return float(value)
        if kind.startswith("tuple") and isinstance(value, (list, tuple)):
            return tuple(int(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"analysis.{key}", value, f"a value of type {kind}") from err
    return value


def options_from_mapping(data: dict[str, Any] | None, **overrides: Any) -> AnalysisOptions:
    """Build options from a YAML mapping (unknown keys rejected) plus keyword overrides."""
    data = dict(data or {})
    data.update({k: v for k, v in overrides.items() if v is not None})
    kinds = {f.name: str(f.type) for f in fields(AnalysisOptions)}
    for key in data:
        if key not in kinds:
            raise ParameterError(f"analysis.{key}", data[key], f"one of the keys {sorted(kinds)}")
    return AnalysisOptions(**{k: _coerce(kinds[k], k, v) for k, v in data.items()})


if __name__ == "__main__":
    sys.stdout.write(options_yaml())
