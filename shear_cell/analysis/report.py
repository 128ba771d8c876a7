"""Figures (PNG) and a self-contained HTML report of an analysis.

The only module of shear_cell that imports matplotlib (Agg backend, no
display needed). Each figure is written as ``DIR/<name>.png`` with labelled
axes and SI units; ``DIR/report.html`` embeds them base64 with tables of
the results, so the single file can be mailed or archived.
"""
from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from shear_cell.analysis.pipeline import AnalysisResults
from shear_cell.analysis.spectrum import ou_spectrum
from shear_cell.analysis.torque_pdf import histogram_density, standardized_gamma_density
from shear_cell.analysis.weibull import weibull_density

__all__ = ["write_figures", "write_report"]

Figure = Any


def _fig_torque_pdf(r: AnalysisResults) -> Figure | None:
    if r.torque is None:
        return None
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for pdf, label in ((r.torque, "global (angle grid)"), (r.at_detachment, "at detachment"),
                       (r.at_stationary, "at stationary velocity (phi''=0)")):
        if pdf is None:
            continue
        c = 0.5 * (pdf.edges[1:] + pdf.edges[:-1])
        ax1.plot(c, pdf.density, drawstyle="steps-mid", label=f"{label} (n={pdf.n})")
        if pdf.gamma is not None:
            z_edges, z_dens = histogram_density(
                (np.asarray(_samples_for(r, label)) - pdf.mean) / pdf.std, bins=40)
            zc = 0.5 * (z_edges[1:] + z_edges[:-1])
            ax2.semilogy(zc, np.where(z_dens > 0, z_dens, np.nan), "o", ms=3, label=label)
    if r.torque.gamma is not None:
        g = r.torque.gamma
        x = np.linspace(r.torque.edges[0], r.torque.edges[-1], 300)
        from scipy.stats import gamma as gdist
        ax1.plot(x, gdist.pdf(x, g.shape, scale=g.scale), "k--", label=f"Gamma fit r={g.shape:.3g}")
        z = np.linspace(-4, 4, 400)
        ax2.semilogy(z, standardized_gamma_density(z, g.shape), "k-", label=f"P(z), r={g.shape:.3g}")
    ax1.set_xlabel("torque tau (N m)")
    ax1.set_ylabel("probability density (1/(N m))")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("standardized torque z = (tau - <tau>)/sigma")
    ax2.set_ylabel("probability density")
    ax2.set_ylim(1e-4, 2)
    ax2.legend(fontsize=7)
    fig.suptitle("Torque PDFs")
    return fig


def _samples_for(r: AnalysisResults, label: str) -> np.ndarray:
    if label.startswith("global"):
        return r.grid_tau
    if label.startswith("at detachment"):
        return r.events.tau_start
    return r.stationary_tau


def _fig_autocorrelation(r: AnalysisResults) -> Figure | None:
    ac = r.autocorrelation
    if ac is None:
        return None
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(ac.lags, ac.acf, label="measured C(dphi)")
    x = ac.lags[ac.lags <= max(ac.fit_range[1] * 2, ac.lags[1])]
    ax.plot(x, ac.amplitude * np.exp(-x / ac.phi_c), "k--",
            label=f"A exp(-dphi/phi_c), phi_c = {ac.phi_c:.3g} rad")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.set_xlabel("angle lag dphi (rad)")
    ax.set_ylabel("autocorrelation of tau")
    ax.legend(fontsize=8)
    ax.set_title("Torque autocorrelation vs angle")
    return fig


def _fig_sum_variable(r: AnalysisResults) -> Figure | None:
    sv = r.sum_variable
    if sv is None:
        return None
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for m, z in zip(sv.M, sv.standardized):
        e, d = histogram_density(z, bins=50)
        ax1.semilogy(0.5 * (e[1:] + e[:-1]), np.where(d > 0, d, np.nan), label=f"M = {m}")
    zz = np.linspace(-4, 4, 400)
    ax1.semilogy(zz, standardized_gamma_density(zz, sv.r1), "k--", label=f"P(z), r1 = {sv.r1:.3g}")
    ax1.set_xlabel("standardized Z_M")
    ax1.set_ylabel("probability density")
    ax1.set_ylim(1e-4, 2)
    ax1.legend(fontsize=7)
    ax2.loglog(sv.M, sv.measured_r, "o", label="measured mean^2/var of Z_M")
    Mf = np.unique(np.geomspace(1, max(sv.M.max(), 2), 100).astype(int))
    from shear_cell.analysis.sum_variable import kotz_shape
    ax2.loglog(Mf, kotz_shape(sv.r1, sv.rho, Mf), "k-", label=f"Kotz r(M), rho = {sv.rho:.5f}")
    ax2.set_xlabel("M (grid points summed)")
    ax2.set_ylabel("Gamma shape r(M)")
    ax2.legend(fontsize=7)
    fig.suptitle("Sum variable Z_M")
    return fig


def _fig_friction(r: AnalysisResults) -> Figure | None:
    fr = r.friction
    if fr is None:
        return None
    b = fr.bins
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.errorbar(b.v_mean, b.tau_mean, yerr=b.tau_sem, fmt="o", ms=3, label="binned mean torque (slip samples)")
    v = np.geomspace(b.v_mean.min(), b.v_mean.max(), 300)
    ax.plot(v, fr.tau_d(v), "k-", label=(f"tau_d ({getattr(fr, 'method', 'fit')}): tau0={fr.tau0:.4g} N m, "
                                        f"gamma={fr.gamma:.3g} N m s/rad, omega0={fr.omega0:.3g} rad/s"))
    fb = r.friction_binned
    if fb is not None and fb is not fr and np.isfinite([fb.tau0, fb.gamma, fb.omega0]).all():
        ax.plot(v, fb.tau_d(v), "C1--", label=(f"binned fit: tau0={fb.tau0:.4g} N m, gamma={fb.gamma:.3g} N m s/rad, "
                                               f"omega0={fb.omega0:.3g} rad/s"))
    ax.set_xscale("log")
    ax.set_xlabel("plate velocity phi' (rad/s)")
    ax.set_ylabel("mean torque (N m)")
    ax.legend(fontsize=7)
    ax.set_title("Friction law over slip events")
    return fig


def _fig_spectrum(r: AnalysisResults) -> Figure | None:
    sp = r.spectrum
    if sp is None:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    s = sp.spectrum
    ax.loglog(s.k, s.S, lw=0.6, label=f"Welch ({s.segments} segments)")
    k = s.k[(s.k >= sp.k_range[0]) & (s.k <= sp.k_range[1])]
    ax.loglog(k, ou_spectrum(k, sp.D, sp.a), "k--", label=f"2D/(a^2+k^2): D={sp.D:.3g} N^2 m^2/rad, a={sp.a:.3g} 1/rad")
    ax.set_xlabel("angle wavenumber k (1/rad)")
    ax.set_ylabel("S(k) of tau_s (N^2 m^2 rad)")
    ax.legend(fontsize=7)
    ax.set_title("Spectrum of the stochastic torque tau_s = tau - tau_d(phi')")
    return fig


def _fig_events(r: AnalysisResults) -> Figure | None:
    if r.durations is None and r.sizes is None:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, st, label, unit in ((axes[0], r.durations, "slip duration", "s"), (axes[1], r.sizes, "slip size", "rad")):
        if st is None:
            ax.set_visible(False)
            continue
        c = np.sqrt(st.edges[1:] * st.edges[:-1])
        ax.loglog(c, np.where(st.density > 0, st.density, np.nan), "o", ms=3, label="events (log bins)")
        x = np.geomspace(st.edges[0], st.edges[-1], 300)
        if st.power_law is not None:
            pl = st.power_law
            xx = x[x >= pl.xmin]
            frac = pl.n_tail / pl.n
            ax.loglog(xx, frac * (pl.alpha - 1) / pl.xmin * (xx / pl.xmin) ** (-pl.alpha), "k--",
                      label=f"power law alpha={pl.alpha:.3g}, xmin={pl.xmin:.3g} {unit}")
        if st.weibull is not None:
            w = st.weibull
            frac = w.n / max(len(r.events), 1)
            ax.loglog(x, frac * weibull_density(x, w.shape, w.scale), "r-",
                      label=f"Weibull: mode {w.mode:.3g}, mean {w.mean:.3g} {unit}")
        pos = st.density[st.density > 0]
        if pos.size:
            ax.set_ylim(pos.min() / 5, pos.max() * 5)
        ax.set_xlabel(f"{label} ({unit})")
        ax.set_ylabel(f"probability density (1/{unit})")
        ax.legend(fontsize=7)
    fig.suptitle(f"Slip events (threshold {r.velocity_threshold:.3g} rad/s, dt {1 / r.rate:.3g} s)")
    return fig


def _fig_velocity(r: AnalysisResults) -> Figure | None:
    vp = r.velocity
    if vp is None or vp.density.sum() == 0:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    c = np.sqrt(vp.edges[1:] * vp.edges[:-1])
    ax.loglog(c, np.where(vp.density > 0, vp.density, np.nan), "o-", ms=3)
    ax.set_xlabel("plate velocity phi' (rad/s)")
    ax.set_ylabel("probability density of moving samples (s/rad)")
    ax.set_title(f"Velocity PDF (moving fraction {vp.moving_fraction:.3f}, <phi'> = {r.velocity_mean:.4g} rad/s)")
    return fig


FIGURES: dict[str, Callable[[AnalysisResults], Figure | None]] = {
    "torque_pdf": _fig_torque_pdf,
    "autocorrelation": _fig_autocorrelation,
    "sum_variable": _fig_sum_variable,
    "friction_law": _fig_friction,
    "tau_s_spectrum": _fig_spectrum,
    "slip_events": _fig_events,
    "velocity_pdf": _fig_velocity,
}


def write_figures(results: AnalysisResults, out: str | Path) -> dict[str, Path]:
    """Write one PNG per available figure into ``out``; return name -> path."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, make in FIGURES.items():
        fig = make(results)
        if fig is None:
            continue
        fig.tight_layout()
        path = d / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written[name] = path
    return written


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return html.escape(str(v))


def write_report(results: AnalysisResults, out: str | Path, *, title: str = "shear_cell analysis") -> Path:
    """Write the PNGs and ``out/report.html`` (figures embedded base64, result tables)."""
    d = Path(out)
    figs = write_figures(results, d)
    flat = results.to_flat()
    groups: dict[str, list[tuple[str, Any]]] = {}
    for k in sorted(flat):
        if k == "notes":
            continue
        groups.setdefault(k.split(".")[0], []).append((k, flat[k]))
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse;margin-bottom:1em}td,th{border:1px solid #ccc;padding:2px 6px;"
             "font-size:13px}img{max-width:100%}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>",
             "<p>SI units throughout (rad, rad/s, N m, s). Torque tau = kappa (theta_D - phi) - I phi'' "
             "(minus sign, see physics.md). Event statistics depend on the velocity threshold "
             f"({results.velocity_threshold:.4g} rad/s) and the sample period ({1 / results.rate:.4g} s).</p>"]
    if results.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in results.notes) + "</ul>")
    for name, path in figs.items():
        b64 = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(f"<h2>{html.escape(name.replace('_', ' '))}</h2><img alt='{name}' src='data:image/png;base64,{b64}'>")
    for g, rows in groups.items():
        parts.append(f"<h2>{html.escape(g)}</h2><table><tr><th>key</th><th>value</th></tr>")
        parts.extend(f"<tr><td>{html.escape(k)}</td><td>{_fmt(v)}</td></tr>" for k, v in rows)
        parts.append("</table>")
    parts.append("</body></html>")
    path = d / "report.html"
    path.write_text("\n".join(parts))
    return path
