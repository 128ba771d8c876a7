# Default options of `shear-cell analyze` (shear_cell.analysis.options.AnalysisOptions).
# SI units: rad, rad/s, N m, s. null = take it from the bag's scene / the data.
window: 51               # Savitzky-Golay window of the torque estimator (samples, odd)
polyorder: 3             # Savitzky-Golay polynomial order
grid_step: 1.0e-3        # uniform plate-angle grid (rad), 1 mrad as in the experiment
velocity_threshold: null # slip starts at v > threshold (rad/s); null = above what quantization alone can cause
release_fraction: 0.5    # slip ends at v <= release_fraction * threshold (hysteresis)
resolution: null         # encoder resolution (rad) for the automatic threshold; null = scene
kappa: null              # spring stiffness (N m/rad); null = scene carried by the bag
inertia: null            # moment of inertia (kg m^2); null = scene
rate: null               # encoder rate (Hz); null = scene, else from the stamps
M: [1, 16, 256, 512]     # block lengths of the sum variable Z_M (grid points)
overlapping_blocks: true # sliding-window means for Z_M
bins: 60                 # torque histogram bins
event_bins: 30           # log bins of the duration / size PDFs
acf_max_lag: 5.0         # largest autocorrelation lag (rad)
acf_min_lag: 0.0         # smallest lag of the exponential fit (rad)
acf_min_acf: 0.2         # the fit stops where C drops below this
welch_nperseg: 32768     # Welch segment (grid points): 32.8 rad at 1 mrad
spectrum_k_max: null     # largest wavenumber fitted (1/rad); null = min(Nyquist/5, estimator bandwidth)
friction_bins: 60        # log-spaced velocity bins from the threshold to friction_v_max
friction_v_max: 10.0     # rad/s
friction_min_count: 50   # samples per velocity bin, at least
friction_method: likelihood  # likelihood (Kalman filter in angle, unbiased with the landscape on) | binned
friction_grid_step: 2.0e-4   # angle grid of the likelihood fit (rad); must resolve the slips
friction_max_points: 300000  # grid points used by the likelihood fit, at most
friction_bias_correction: bootstrap  # bootstrap (parametric bootstrap of the bag's scene at the fit) | none
bootstrap_factor: 1.0        # bootstrap record length / data record length (>= 1)
bootstrap_iterations: 1      # 1: bias at the fit; n: re-evaluated at the corrected values (n simulations)
bootstrap_seed: null         # null: derived from the bag's seed (recorded in results.json)
powerlaw_min_tail: 30    # smallest tail of the Clauset fit
weibull_lower: 0.0       # Weibull peak fit uses values >= this (s for durations, rad for sizes)
confidence: 0.95         # Gamma shape confidence level
chunk_size: 100000       # messages decoded at a time (memory)
