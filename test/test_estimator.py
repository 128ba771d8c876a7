"""Torque estimator: analytic trajectory with quantization, streaming == offline, resampling."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.estimator import (
    StreamingAngleResampler,
    StreamingTorqueEstimator,
    TorqueEstimate,
    estimate_torque,
    resample_on_angle,
)
from shear_cell.estimator.savgol import sg_coefficients

KAPPA, INERTIA, RATE, Q = 0.36, 0.01, 1000.0, 3e-5


def _sinusoid(n: int = 6000, amp: float = 0.01, freq: float = 1.0, omega_d: float = 0.005):
    t = np.arange(n) / RATE
    w = 2 * np.pi * freq
    phi = omega_d * t + amp * np.sin(w * t)
    theta_d = 2 * omega_d * t + 0.3
    acc = -amp * w * w * np.sin(w * t)
    tau = KAPPA * (theta_d - phi) - INERTIA * acc
    return t, theta_d, phi, tau, amp, w


def _quantize(x: np.ndarray, q: float) -> np.ndarray:
    return np.round(x / q) * q


@pytest.mark.parametrize("window", [31, 51, 101])
def test_error_bound_on_quantized_sinusoid(window: int) -> None:
    t, theta_d, phi, tau, amp, w = _sinusoid()
    est = estimate_torque(t, _quantize(theta_d, Q), _quantize(phi, Q), kappa=KAPPA, inertia=INERTIA,
                          window=window, polyorder=3, rate=RATE)
    dt = 1 / RATE
    c0, _, c2 = sg_coefficients(window, 3)
    j = np.arange(window) - window // 2
    # Deterministic bound = smoothing bias on the sinusoid (exact frequency response
    # of the centred SG filter) + worst-case quantization error (|e| <= q/2 per angle).
    h2 = np.sum(c2 * np.cos(w * j * dt)) / dt**2         # response to sin is real (c2 symmetric)
    h0 = np.sum(c0 * np.cos(w * j * dt))
    bias_acc = amp * abs(h2 + w * w)
    bias_stretch = amp * abs(h0 - 1)
    noise_acc = (Q / 2) * np.sum(np.abs(c2)) / dt**2
    noise_stretch = Q * np.sum(np.abs(c0))               # two quantized angles
    bound = KAPPA * (bias_stretch + noise_stretch) + INERTIA * (bias_acc + noise_acc)
    inner = slice(window // 2, t.size - window // 2)
    err = np.abs(est.tau - tau)[inner]
    assert err.max() <= bound
    # The bound is useful: small against the torque variations of the experiment (~0.03 N m).
    assert bound < 0.01
    # Quantization noise is close to white uniform noise: RMS acceleration error as predicted.
    # The residual after removing the filter's exact (smoothing) response to the sinusoid.
    acc_err = est.acc[inner] + amp * w * w * np.sin(w * t[inner])
    pred = Q / np.sqrt(12) * np.sqrt(np.sum(c2**2)) / dt**2
    resid = acc_err - (h2 + w * w) * amp * np.sin(w * t[inner])
    assert np.std(resid) == pytest.approx(pred, rel=0.25)


def test_polynomial_is_exact_including_ends() -> None:
    t = np.arange(400) / RATE
    phi = 0.2 + 0.01 * t + 0.5 * t**2 - 0.3 * t**3
    theta_d = 0.1 * t + 1.0
    est = estimate_torque(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, window=41)
    acc = 1.0 - 1.8 * t
    np.testing.assert_allclose(est.v, 0.01 + t - 0.9 * t**2, atol=1e-9)
    np.testing.assert_allclose(est.acc, acc, atol=1e-6)
    np.testing.assert_allclose(est.tau, KAPPA * (theta_d - phi) - INERTIA * acc, atol=1e-8)


def test_sign_convention_minus_inertia() -> None:
    t = np.arange(200) / RATE
    phi = 0.5 * 2.0 * t**2          # phi'' = 2
    est = estimate_torque(t, phi, phi, kappa=KAPPA, inertia=0.1, window=21)
    np.testing.assert_allclose(est.tau, -0.2, atol=1e-8)


@pytest.mark.parametrize("chunk", [1, 7, 50, 1000])
def test_streaming_equals_offline(chunk: int) -> None:
    rng = np.random.default_rng(3)
    t, theta_d, phi, _, _, _ = _sinusoid(n=1500)
    phi = _quantize(phi + 1e-4 * rng.standard_normal(t.size), Q)
    off = estimate_torque(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, window=51, rate=RATE)
    s = StreamingTorqueEstimator(KAPPA, INERTIA, 51, 3, RATE)
    parts = []
    for i in range(0, t.size, chunk):
        out = s.push(t[i:i + chunk], theta_d[i:i + chunk], phi[i:i + chunk])
        if len(out):   # fixed delay: the newest output is window//2 samples behind the input
            assert out.t[-1] == t[min(i + chunk, t.size) - 1 - 25]
        parts.append(out)
        assert s._t.size <= 51                     # bounded state: one window
    parts.append(s.flush())
    on = TorqueEstimate.concat(parts)
    np.testing.assert_array_equal(on.t, off.t)
    for f in ("tau", "phi", "v", "acc", "stretch"):
        np.testing.assert_allclose(getattr(on, f), getattr(off, f), rtol=0, atol=1e-12)


def test_bad_options_raise_parameter_error() -> None:
    t = np.arange(100) / RATE
    with pytest.raises(ParameterError, match=r"estimator\.window"):
        estimate_torque(t, t, t, kappa=1, inertia=0, window=20)
    with pytest.raises(ParameterError, match=r"estimator\.kappa"):
        estimate_torque(t, t, t, kappa=-1, inertia=0, window=21)
    with pytest.raises(ParameterError, match=r"estimator\.window"):
        estimate_torque(t[:10], t[:10], t[:10], kappa=1, inertia=0, window=21)
    with pytest.raises(ParameterError, match=r"estimator\.polyorder"):
        StreamingTorqueEstimator(1, 0, 21, 1, 1000.0)


def test_resample_on_angle_linear_and_streaming() -> None:
    t = np.linspace(0, 10, 2001)
    phi = 0.05 * t**2 + 0.0123           # increasing
    val = 3 * phi + 1                    # linear in phi -> interpolation exact
    g = resample_on_angle(phi, t, val, step=1e-3)
    assert g.phi[0] > phi[0] and g.phi[-1] <= phi[-1]
    np.testing.assert_allclose(np.diff(g.phi), 1e-3, atol=1e-12)
    np.testing.assert_allclose(g.values[0], 3 * g.phi + 1, atol=1e-10)
    np.testing.assert_allclose(g.t, np.sqrt((g.phi - 0.0123) / 0.05), atol=2e-4)
    s = StreamingAngleResampler(1e-3, 1)
    parts = [s.push(phi[i:i + 13], t[i:i + 13], val[i:i + 13]) for i in range(0, t.size, 13)]
    np.testing.assert_array_equal(np.concatenate([p.phi for p in parts]), g.phi)
    np.testing.assert_allclose(np.concatenate([p.values[0] for p in parts]), g.values[0], atol=1e-13)


def test_resample_plateaus_use_first_crossing() -> None:
    t = np.arange(8.0)
    phi = np.array([0.0, 0.0, 0.0, 2.5e-3, 2.5e-3, 2.4e-3, 4e-3, 4e-3])   # stick, jitter back
    g = resample_on_angle(phi, t, t, step=1e-3)
    np.testing.assert_allclose(g.phi, [1e-3, 2e-3, 3e-3, 4e-3])
    np.testing.assert_allclose(g.t, [2.4, 2.8, 5 + 1/3, 6.0])
