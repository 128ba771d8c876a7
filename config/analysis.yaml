# Default options of `shear-cell analyze` (shear_cell.analysis.options.AnalysisOptions).
# GENERATED from the option fields: python -m shear_cell.analysis.options > config/analysis.yaml
# SI units: rad, rad/s, N m, s. null = take it from the bag's scene / the data.
window: 51                          # Savitzky-Golay window of the torque estimator (samples, odd, >= 5)
polyorder: 3                        # Savitzky-Golay polynomial order, in [2, window)
grid_step: 0.001                    # uniform plate-angle grid of the angle statistics (1 mrad as in the experiment) (rad)
velocity_threshold: null            # a slip starts at v > threshold; null = the encoder's noise floor (statistics.threshold.velocity_noise_floor: what quantization alone cannot reach) (rad/s)
release_fraction: 0.5               # a slip ends at v <= release_fraction * threshold (hysteresis), in [0, 1]
resolution: null                    # encoder resolution for the automatic threshold; null = the bag's scene (rad)
kappa: null                         # spring stiffness; null = the bag's scene (N m/rad)
inertia: null                       # moment of inertia; null = the bag's scene (kg m^2)
rate: null                          # encoder sample rate; null = the scene, else from the stamps (Hz)
chunk_size: 100000                  # messages decoded at a time (memory)
block_correlation_angles: 5.0       # bootstrap block length in correlation angles phi_c (the blocks get longer when the record holds more than max_blocks)
min_block_correlation_angles: 2.0   # blocks shrink to this many phi_c to reach min_blocks; a shorter record is not resolved (short_record)
min_blocks: 10                      # fewest plate-angle blocks for an uncertainty
max_blocks: 100                     # most plate-angle blocks (longer blocks beyond)
uncertainty_replicates: 200         # bootstrap replicates
uncertainty_seed: null              # seed of the bootstrap's block draws; null: the bag's seed, else 0 (recorded as uncertainty.seed)
confidence: 0.95                    # level of every X_ci interval
bins: 60                            # histogram bins of the torque PDFs
max_nonpositive_fraction: 0.001     # the Gamma shape (location 0) is not resolved when more than this fraction of the torque samples is <= 0 (they are excluded and counted below it)
min_points: 30                      # fewest detachment or stationary points for their statistics
acf_max_lag: 5.0                    # largest autocorrelation lag (rad)
acf_min_lag: 0.0                    # smallest lag of the exponential fit (skips a faster initial decay) (rad)
acf_min_acf: 0.2                    # the exponential fit stops where the autocorrelation first drops below this, in (0, 1)
M: [1, 16, 256, 512]                # block lengths of the sum variable Z_M (grid points; must contain 1)
overlapping_blocks: true            # sliding-window means for Z_M (false: disjoint blocks)
friction_bins: 60                   # log-spaced velocity bins from the threshold to friction_v_max
friction_v_max: 10.0                # upper edge of the velocity bins (rad/s)
friction_min_count: 50              # samples per velocity bin, at least
friction_method: likelihood         # likelihood (Kalman filter in angle that models the OU landscape; the binned fit is reported too) | binned (the paper's fit only)
friction_grid_step: 2.0e-04         # angle grid of the likelihood fit (must resolve the slips); coarsened by an integer factor when the estimator smooths over more than 8 steps at the 90th-percentile velocity (rad)
friction_max_points: 300000         # grid points used by the likelihood fit, at most (the first ones)
min_events_likelihood: 10           # the likelihood runs on stick-slip records with at least this many slip events
binned_max_landscape_ratio: 0.5     # friction.binned.* is not resolved when the torque's scatter about the binned fit exceeds this times the weakening depth (2 ln 2 - 1) gamma omega0 (the landscape biases binned means)
friction_bias_correction: bootstrap # bootstrap (parametric bootstrap of the bag's scene at the fit; needs the scene, log friction, an OU landscape) | none
bootstrap_factor: 1.0               # bootstrap record length / data record length (>= 1)
bootstrap_iterations: 1             # 1: bias evaluated at the fit; n: re-evaluated at the corrected values (n simulations)
bootstrap_seed: null                # seed of the bias-correction run; null: derived from the bag's seed (recorded in results.json)
welch_nperseg: 32768                # spectrum segment (grid points; 32.8 rad at 1 mrad): the lowest wavenumber is 2 pi / (welch_nperseg grid_step)
spectrum_k_max: null                # largest wavenumber fitted; null = min(Nyquist/5, the estimator's bandwidth) (1/rad)
event_bins: 30                      # log bins of the duration / size PDFs
min_events: 20                      # fewest slip events for their statistics
powerlaw_min_tail: 50               # smallest tail of the power-law fit (events >= xmin)
vuong_p: 0.1                        # an exponent is reported only when the power law beats the exponential, lognormal and Weibull tails with Vuong p below this
weibull_lower: 0.0                  # the Weibull peak fit uses durations (s) and sizes (rad) >= this
