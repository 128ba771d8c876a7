"""Figure of a parameter sweep (matplotlib, Agg): plain rows and fits in, a PNG out.

Takes the rows and fits of a sweep as plain mappings (the ``rows`` and
``fits`` of :class:`shear_cell.sweep.SweepResult`, or of ``sweep.json``), so
it imports nothing of the sweep machinery: the sweep module computes, this
module draws, and the command line calls both.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_sweep"]

_UNITS = {"plate.inertia": "kg m$^2$", "spring.kappa": "N m/rad", "drive.omega": "rad/s"}
#: Quantities drawn against the swept value, with their markers.
_PEAK = (("events.duration.peak_mode", "o"), ("events.duration.peak_mean", "s"))
_EXPONENT = "events.duration.exponent"


def _column(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    """``rows[i][key]`` as floats (missing or null -> NaN)."""
    return np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)


def plot_sweep(key: str, rows: Sequence[Mapping[str, Any]], fits: Mapping[str, Mapping[str, float]],
               path: str | Path) -> Path:
    """Log-log plot of the slip-duration peak (mode, mean) vs the swept value, with the fitted power laws.

    Parameters
    ----------
    key : str
        The swept parameter (``section.key``, SI units of that key).
    rows : sequence of mappings
        One per point, with ``value`` and the results keys plotted
        (``events.duration.peak_mode``, ``events.duration.peak_mean``,
        ``events.duration.exponent``); NaN or None where not resolved.
    fits : mapping
        ``{quantity: {"exponent", "prefactor", ...}}`` of the power-law fits
        across values (NaN exponent: no fit line is drawn).
    path : str or Path
        PNG to write.

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    The right panel shows the power-law exponent of the durations per point
    only where it is finite (resolved); with none it says so instead.
    """
    path = Path(path)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    x = _column(rows, "value")
    unit = _UNITS.get(key, "SI")
    for q, marker in _PEAK:
        y = _column(rows, q)
        ok = np.isfinite(y) & (y > 0) & (x > 0)
        exponent = float(fits.get(q, {}).get("exponent", math.nan))
        name = q.rsplit(".", 1)[-1]
        label = f"{name}: exponent {exponent:.2f}" if math.isfinite(exponent) else f"{name}: no fit"
        if ok.any():
            ax1.loglog(x[ok], y[ok], marker, label=label, alpha=0.7)
        if math.isfinite(exponent) and ok.sum() >= 2:
            xs = np.geomspace(x[ok].min(), x[ok].max(), 50)
            ax1.loglog(xs, float(fits[q]["prefactor"]) * xs ** exponent, "-", alpha=0.6)
    ax1.set_xlabel(f"{key} ({unit})")
    ax1.set_ylabel("slip duration (s)")
    if ax1.get_legend_handles_labels()[0]:
        ax1.legend()
    y = _column(rows, _EXPONENT)
    ok = np.isfinite(y) & (x > 0)
    if ok.any():
        ax2.semilogx(x[ok], y[ok], "o")
    else:
        ax2.text(0.5, 0.5, "duration power-law exponent\nnot resolved at any point", ha="center", va="center",
                 transform=ax2.transAxes)
    ax2.set_xlabel(f"{key} ({unit})")
    ax2.set_ylabel("duration power-law exponent (1)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
