"""Figure of a parameter sweep (matplotlib, Agg; imported only for plotting)."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from shear_cell.sweep import SweepResult

_UNITS = {"plate.inertia": "kg m$^2$", "spring.kappa": "N m/rad", "drive.omega": "rad/s"}


def plot_sweep(result: SweepResult, path: str | Path) -> Path:
    """Log-log plot of slip-duration peak mode/mean vs the swept value, with fits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    x = np.array([r["value"] for r in result.rows])
    for q, marker in (("events.duration.peak_mode", "o"), ("events.duration.peak_mean", "s")):
        y = np.array([r[q] for r in result.rows], dtype=float)
        f = result.fits.get(q, {})
        label = f"{q.rsplit('.', 1)[-1]}: exponent {f.get('exponent', np.nan):.2f}"
        ax1.loglog(x, y, marker, label=label, alpha=0.7)
        if np.isfinite(f.get("exponent", np.nan)):
            xs = np.geomspace(x.min(), x.max(), 50)
            ax1.loglog(xs, f["prefactor"] * xs ** f["exponent"], "-", alpha=0.6)
    unit = _UNITS.get(result.key, "SI")
    ax1.set_xlabel(f"{result.key} ({unit})")
    ax1.set_ylabel("slip duration (s)")
    ax1.legend()
    y = np.array([r["events.duration.exponent"] for r in result.rows], dtype=float)
    ax2.semilogx(x, y, "o")
    ax2.set_xlabel(f"{result.key} ({unit})")
    ax2.set_ylabel("duration power-law exponent (1)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
