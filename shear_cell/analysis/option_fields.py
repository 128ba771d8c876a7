"""Documented option fields: each analysis option is declared once, with its default, unit and meaning.

The stages declare their options with :func:`option` (frozen dataclass
fields carrying ``doc`` and ``unit`` metadata); :mod:`shear_cell.analysis.options`
combines them into ``AnalysisOptions`` and generates from the same fields its
docstring and ``config/analysis.yaml`` (:func:`render_yaml`; a test fails when
the file and the fields disagree).
"""
from __future__ import annotations

import math
from dataclasses import MISSING, Field, field, fields
from typing import Any, TypeVar

from shear_cell.errors import ParameterError

__all__ = ["OptionDoc", "chain_post_init", "option", "option_docs", "render_numpydoc", "render_yaml", "require"]

T = TypeVar("T")


def option(default: T, doc: str, unit: str = "") -> T:
    """A dataclass field with its documentation (``doc``, one line) and SI ``unit``."""
    result: T = field(default=default, metadata={"doc": doc, "unit": unit})
    return result


def require(obj: object, key: str, ok: bool, allowed: str) -> None:
    """Raise ``ParameterError('analysis.<key>', value, allowed)`` unless ``ok``."""
    if not ok:
        raise ParameterError(f"analysis.{key}", getattr(obj, key), allowed)


def is_int(x: object, lo: int | None = None) -> bool:
    """True for an int (not a bool) >= ``lo``."""
    return isinstance(x, int) and not isinstance(x, bool) and (lo is None or x >= lo)


def is_pos(x: object, *, allow_zero: bool = False, allow_none: bool = False) -> bool:
    """True for a finite number > 0 (or >= 0), or None when allowed."""
    if x is None:
        return allow_none
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
        return False
    return x >= 0 if allow_zero else x > 0


def chain_post_init(obj: object, cls: type) -> None:
    """Call the ``__post_init__`` of the class after ``cls`` in ``obj``'s MRO (cooperative validation)."""
    nxt = getattr(super(cls, obj), "__post_init__", None)
    if nxt is not None:
        nxt()


class OptionDoc:
    """Name, default, unit and one-line documentation of one option."""

    def __init__(self, f: Field[Any]) -> None:
        self.name = f.name
        self.default: Any = f.default if f.default is not MISSING else None
        self.doc = str(f.metadata.get("doc", ""))
        self.unit = str(f.metadata.get("unit", ""))

    def yaml_value(self) -> str:
        """The default written as YAML."""
        v = self.default
        if v is None:
            return "null"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, tuple):
            return "[" + ", ".join(str(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(v) if (abs(v) >= 1e-3 or v == 0) and abs(v) < 1e6 else f"{v:.1e}"
        return str(v)


def option_docs(cls: type) -> list[OptionDoc]:
    """Documentation of every field of an options dataclass, in field order."""
    return [OptionDoc(f) for f in fields(cls)]


def render_yaml(cls: type, header: str) -> str:
    """``config/analysis.yaml``: every option with its default and its documentation as a comment."""
    docs = option_docs(cls)
    width = max(len(f"{d.name}: {d.yaml_value()}") for d in docs) + 1
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    for d in docs:
        unit = f" ({d.unit})" if d.unit else ""
        lines.append(f"{d.name}: {d.yaml_value()}".ljust(width) + f"# {d.doc}{unit}")
    return "\n".join(lines) + "\n"


def render_numpydoc(cls: type, summary: str) -> str:
    """A numpydoc docstring (summary + Attributes) from the fields' documentation."""
    out = [summary, "", "Attributes", "----------"]
    for d in option_docs(cls):
        out.append(f"{d.name} : default {d.yaml_value()}" + (f" ({d.unit})" if d.unit else ""))
        out.append(f"    {d.doc}")
    return "\n".join(out) + "\n"
