"""Stage: plate velocity distribution (uniform in time), mean velocity and moving fraction.

``velocity.mean`` is the plate travel over a time window divided by its
duration. The plate angle is the drive angle minus the spring stretch,
phi = theta_D - s, so the window's mean velocity differs from the drive's
mean speed by (s_end - s_start) / window: the windows start and end where
the stretch is statistically alike, and the error is the spread of that
difference (``stretch_bound``), whatever the correlation of the slips:

- stick-slip (at least ``min_events`` slips): from the second to the last
  slip start; the stretch there is (tau_start + I phi'') / kappa, its
  difference has standard deviation sqrt(2) std(tau_start) / kappa. The
  first slip start is left out: in a record that starts from rest it
  detaches from the initial position, whose static threshold is the
  landscape at an arbitrary angle (sd sqrt(D/a)), not from a stick the
  dynamics selected like every later one (their tau_start has another mean
  and a smaller spread);
- otherwise: from the first grid angle where the stretch reaches its median
  (after the spring has loaded) to the end; error std(stretch) / window.

``velocity.moving_fraction`` (the fraction of samples with v above the slip
threshold) is block-bootstrapped over plate-angle blocks (time in each block);
the value is the ratio of the same block sums (the samples the blocks hold),
so that value and replicates are one estimator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from shear_cell.analysis.results import Estimate
from shear_cell.analysis.stages.record import AngleSeries, BaseBlockSums, StretchSeries
from shear_cell.analysis.uncertainty import BlockPlan, interval
from shear_cell.analysis.velocity import VelocityPDF
from shear_cell.statistics import SlipEvents

__all__ = ["VelocityResult", "mean_velocity", "mean_velocity_events", "run_velocity"]


@dataclass(frozen=True)
class VelocityResult:
    """Velocity statistics.

    Attributes
    ----------
    pdf : VelocityPDF or None
        Histogram of the moving samples (figures).
    mean : Estimate
        Mean plate velocity (rad/s).
    moving_fraction : Estimate
        Fraction of time with v > threshold.
    """

    pdf: VelocityPDF | None
    mean: Estimate
    moving_fraction: Estimate

    def flat(self) -> dict[str, object]:
        """results.json entries (``velocity.*``)."""
        return {**self.mean.flat("velocity.mean"), **self.moving_fraction.flat("velocity.moving_fraction")}


def mean_velocity_events(min_events: int) -> int:
    """Slip events from which :func:`mean_velocity` comes from the events alone; with fewer it reads the time
    and stretch on the grid (its fallback window), which the record stage keeps only until then."""
    return max(min_events, 3)


def mean_velocity(grid: AngleSeries, stretch_series: StretchSeries, events: SlipEvents, *, kappa: float,
                  confidence: float, min_events: int) -> Estimate:
    """Mean plate velocity (rad/s) between statistically alike stretches (module docstring)."""
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    if len(events) >= mean_velocity_events(min_events):
        dt = float(events.t_start[-1] - events.t_start[1])
        if dt > 0:
            v = float(events.phi_start[-1] - events.phi_start[1]) / dt
            err = math.sqrt(2.0) * float(np.std(events.tau_start[1:])) / kappa / dt
            return Estimate.make(v, err, (v - z * err, v + z * err), "stretch_bound")
    if len(grid) < 2:
        return Estimate.unresolved("no_data", f"{len(grid)} grid points: no mean velocity")
    a = int(np.argmax(stretch_series.stretch >= np.median(stretch_series.stretch)))
    dt = float(stretch_series.t[-1] - stretch_series.t[a])
    if not dt > 0:
        return Estimate.unresolved("no_data", "the stretch reaches its median only at the end of the record")
    v = (grid.angle(-1) - grid.angle(a)) / dt
    err = float(np.std(stretch_series.stretch[a:])) / dt
    return Estimate.make(v, err, (v - z * err, v + z * err), "stretch_bound")


def run_velocity(pdf: VelocityPDF | None, grid: AngleSeries, stretch_series: StretchSeries, events: SlipEvents,
                 base: BaseBlockSums, plan: BlockPlan, *, kappa: float, confidence: float,
                 min_events: int) -> VelocityResult:
    """The velocity stage from the record's histogram, grid (with time and stretch), events and per-base-block
    sample counts."""
    mean = mean_velocity(grid, stretch_series, events, kappa=kappa, confidence=confidence, min_events=min_events)
    if pdf is None or base.samples.size == 0:
        return VelocityResult(pdf, mean, Estimate.unresolved("no_data", "no velocity samples"))
    blk = plan.index(base.centres())
    tot = np.bincount(blk, base.samples, minlength=plan.count)
    mov = np.bincount(blk, base.moving, minlength=plan.count)
    reps = np.empty(0)
    value = pdf.moving_fraction
    if plan.resolved and tot.sum() > 0:
        value = float(mov.sum() / tot.sum())
        with np.errstate(invalid="ignore", divide="ignore"):
            reps = (plan.weights @ mov) / (plan.weights @ tot)
    return VelocityResult(pdf, mean, interval(value, reps, plan))
