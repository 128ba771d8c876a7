"""Analysis options (defaults in ``config/analysis.yaml``), validated on construction."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from shear_cell.errors import ParameterError

__all__ = ["AnalysisOptions", "options_from_mapping"]


@dataclass(frozen=True)
class AnalysisOptions:
    """Every option of the offline analysis (SI units).

    Attributes
    ----------
    window : int
        Savitzky-Golay window of the torque estimator (samples, odd).
    polyorder : int
        Savitzky-Golay polynomial order.
    grid_step : float
        Uniform plate-angle grid step (rad).
    velocity_threshold : float or None
        A slip starts when v > threshold (rad/s). None: a level encoder
        quantization cannot reach (twice the velocity response to a single
        quantum step; see ``shear_cell.statistics.threshold.velocity_noise_floor``).
    release_fraction : float
        A slip event ends when v drops to ``release_fraction * velocity_threshold``
        (hysteresis against a noisy estimated velocity), in [0, 1].
    resolution : float or None
        Encoder resolution (rad) for the automatic threshold; None: from the scene.
    kappa, inertia : float or None
        Spring stiffness (N m/rad) and moment of inertia (kg m^2); None: from the bag's scene.
    rate : float or None
        Encoder sample rate (Hz); None: from the scene, else from the sample times.
    M : tuple of int
        Block lengths of the sum variable.
    overlapping_blocks : bool
        Sliding (True) or disjoint blocks for Z_M.
    bins : int
        Histogram bins of the torque PDFs.
    event_bins : int
        Log bins of the duration / size PDFs.
    acf_max_lag : float
        Largest autocorrelation lag (rad).
    acf_min_lag : float
        Smallest lag used by the exponential fit (rad).
    acf_min_acf : float
        The fit stops where the autocorrelation first drops below this.
    welch_nperseg : int
        Welch segment length (grid points).
    spectrum_k_max : float or None
        Largest wavenumber fitted (rad^-1); None: a fifth of Nyquist.
    friction_bins : int
        Log-spaced velocity bins from the threshold to ``friction_v_max``.
    friction_v_max : float
        Upper edge of the velocity bins (rad/s).
    friction_min_count : int
        Bins with fewer samples are dropped.
    friction_method : str
        ``likelihood`` (default): ``friction.*`` and ``stochastic_torque.likelihood.*``
        from the joint maximum likelihood on a fine angle grid
        (``friction_fit.fit_friction_likelihood``; consistent with the
        landscape on); ``binned``: the paper's velocity-binned fit only. The
        binned fit is always reported as ``friction.binned.*``.
    friction_grid_step : float
        Angle grid step of the likelihood fit (rad); must resolve the slips.
        Coarsened by an integer factor when the estimator's smoothing length
        in angle (90th-percentile velocity x window / rate) exceeds 8 steps.
        The likelihood runs on stick-slip records only (>= 10 slip events).
    friction_max_points : int
        The likelihood uses at most this many grid points (the first ones).
    friction_bias_correction : str
        ``bootstrap`` (default): correct the likelihood fit for the
        estimator's unmodelled smoothing by a parametric bootstrap of the
        bag's scene at the fitted parameters (``analysis.bootstrap``; needs a
        bag that carries its scene, log friction and an OU landscape);
        ``none``: report the uncorrected fit.
    bootstrap_factor : float
        Bootstrap record length / data record length (>= 1). The correction
        is a paired difference on one bootstrap record (encoder fit minus
        ground-truth fit), whose landscape noise cancels: 1 is enough.
    bootstrap_iterations : int
        1: the bias is evaluated at the fitted values; n > 1: re-evaluated at
        the previous corrected values (one more simulation each).
    bootstrap_seed : int or None
        Seed of the bootstrap run; None: derived from the bag's seed (never
        equal to it; recorded as ``friction.likelihood.bootstrap.seed``).
    powerlaw_min_tail : int
        Smallest tail of the power-law fit.
    weibull_lower : float
        Weibull fit of the peak uses durations (s) and sizes (rad) >= this.
    confidence : float
        Confidence level of the Gamma shape interval.
    chunk_size : int
        Messages decoded at a time.
    """

    window: int = 51
    polyorder: int = 3
    grid_step: float = 1e-3
    velocity_threshold: float | None = None
    release_fraction: float = 0.5
    resolution: float | None = None
    kappa: float | None = None
    inertia: float | None = None
    rate: float | None = None
    M: tuple[int, ...] = (1, 16, 256, 512)
    overlapping_blocks: bool = True
    bins: int = 60
    event_bins: int = 30
    acf_max_lag: float = 5.0
    acf_min_lag: float = 0.0
    acf_min_acf: float = 0.2
    welch_nperseg: int = 32768
    spectrum_k_max: float | None = None
    friction_bins: int = 60
    friction_v_max: float = 10.0
    friction_min_count: int = 50
    friction_method: str = "likelihood"
    friction_grid_step: float = 2e-4
    friction_max_points: int = 300_000
    friction_bias_correction: str = "bootstrap"
    bootstrap_factor: float = 1.0
    bootstrap_iterations: int = 1
    bootstrap_seed: int | None = None
    powerlaw_min_tail: int = 30
    weibull_lower: float = 0.0
    confidence: float = 0.95
    chunk_size: int = 100_000

    def __post_init__(self) -> None:
        def check(key: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ParameterError(f"analysis.{key}", getattr(self, key), allowed)

        check("window", isinstance(self.window, int) and self.window >= 5 and self.window % 2 == 1,
              "an odd integer >= 5 (samples)")
        check("polyorder", isinstance(self.polyorder, int) and 2 <= self.polyorder < self.window,
              "an integer in [2, window)")
        check("grid_step", self.grid_step > 0, "a grid step > 0 (rad)")
        for key in ("velocity_threshold", "resolution", "inertia"):
            v = getattr(self, key)
            check(key, v is None or v >= 0, "null or a value >= 0")
        for key in ("kappa", "rate", "spectrum_k_max"):
            v = getattr(self, key)
            check(key, v is None or v > 0, "null or a value > 0")
        check("M", len(self.M) > 0 and all(int(m) >= 1 for m in self.M), "a list of integers >= 1")
        for key in ("bins", "event_bins", "friction_bins", "friction_min_count", "powerlaw_min_tail",
                    "welch_nperseg", "chunk_size", "friction_max_points"):
            check(key, isinstance(getattr(self, key), int) and getattr(self, key) >= 2, "an integer >= 2")
        check("release_fraction", 0 <= self.release_fraction <= 1, "a fraction in [0, 1]")
        check("acf_max_lag", self.acf_max_lag > 0, "a lag > 0 (rad)")
        check("acf_min_lag", self.acf_min_lag >= 0, "a lag >= 0 (rad)")
        check("acf_min_acf", 0 < self.acf_min_acf < 1, "a value in (0, 1)")
        check("friction_v_max", self.friction_v_max > 0, "a velocity > 0 (rad/s)")
        check("friction_method", self.friction_method in ("likelihood", "binned"), "likelihood | binned")
        check("friction_grid_step", self.friction_grid_step > 0, "a grid step > 0 (rad)")
        check("friction_bias_correction", self.friction_bias_correction in ("bootstrap", "none"), "bootstrap | none")
        check("bootstrap_factor", self.bootstrap_factor >= 1, "a record-length ratio >= 1")
        check("bootstrap_iterations", isinstance(self.bootstrap_iterations, int) and self.bootstrap_iterations >= 1,
              "an integer >= 1")
        check("bootstrap_seed", self.bootstrap_seed is None or (isinstance(self.bootstrap_seed, int)
                                                                and self.bootstrap_seed >= 0),
              "null or an integer >= 0")
        check("weibull_lower", self.weibull_lower >= 0, "a value >= 0")
        check("confidence", 0 < self.confidence < 1, "a level in (0, 1)")


def parse_option_items(items: list[str] | tuple[str, ...], *, flag: str = "--set") -> dict[str, Any]:
    """``OPTION=VALUE`` strings -> a mapping (values parsed as YAML scalars or lists).

    Raises
    ------
    ParameterError
        An item without ``=`` (named by ``flag``, the command-line option it came from).
    """
    import yaml

    data: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(flag, item, "OPTION=VALUE")
        data[key.strip()] = yaml.safe_load(value)
    return data


def options_from_mapping(data: dict[str, Any] | None, **overrides: Any) -> AnalysisOptions:
    """Build options from a YAML mapping (unknown keys rejected) plus keyword overrides."""
    data = dict(data or {})
    data.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in fields(AnalysisOptions)}
    for key in data:
        if key not in known:
            raise ParameterError(f"analysis.{key}", data[key], f"one of the keys {sorted(known)}")
    if "M" in data:
        data["M"] = tuple(int(m) for m in data["M"])
    for key in ("grid_step", "release_fraction", "acf_max_lag", "acf_min_lag", "acf_min_acf", "friction_v_max",
                "friction_grid_step", "weibull_lower", "bootstrap_factor",
                "confidence"):
        if key in data and isinstance(data[key], (int, float, str)):
            data[key] = float(data[key])
    for key in ("velocity_threshold", "resolution", "kappa", "inertia", "rate", "spectrum_k_max"):
        if data.get(key) is not None:
            data[key] = float(data[key])
    return AnalysisOptions(**data)
