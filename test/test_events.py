"""Slip events on trajectories with known events; streaming == offline."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.statistics import SlipEvents, StreamingSlipDetector, detect_slip_events

DT = 1e-3


def _half_sine_trajectory(seed: int = 0):
    """Stick periods and half-sine slips v = A sin(pi (t - t0)/T) with known T, size 2 A T / pi."""
    rng = np.random.default_rng(seed)
    n_ev = 40
    stick = rng.integers(50, 400, n_ev + 1)
    dur = rng.integers(20, 900, n_ev)          # samples
    amp = rng.uniform(0.01, 0.5, n_ev)
    v_parts, phi_parts, truth = [], [], []
    t_idx, phi0 = 0, 0.0
    for k in range(n_ev):
        v_parts.append(np.zeros(stick[k]))
        phi_parts.append(np.full(stick[k], phi0))
        t_idx += stick[k]
        t_start = (t_idx - 1) * DT                 # last stuck sample
        T = dur[k] * DT
        s = np.arange(1, dur[k]) * DT              # interior samples, v > 0
        v_parts.append(amp[k] * np.sin(np.pi * s / T))
        phi_parts.append(phi0 + amp[k] * T / np.pi * (1 - np.cos(np.pi * s / T)))
        t_idx += dur[k] - 1
        size = 2 * amp[k] * T / np.pi
        truth.append((t_start, T, size, phi0))
        phi0 += size
    v_parts.append(np.zeros(stick[-1]))
    phi_parts.append(np.full(stick[-1], phi0))
    v = np.concatenate(v_parts)
    phi = np.concatenate(phi_parts)
    t = np.arange(v.size) * DT
    tau = 0.1 + 0.01 * np.sin(t)
    return t, phi, v, tau, np.array(truth), amp


def test_known_events_exact_durations_and_sizes() -> None:
    t, phi, v, tau, truth, amp = _half_sine_trajectory()
    ev = detect_slip_events(t, phi, v, tau, velocity_threshold=0.0)
    assert len(ev) == truth.shape[0]
    np.testing.assert_allclose(ev.t_start, truth[:, 0], atol=1e-12)
    np.testing.assert_allclose(ev.duration, truth[:, 1], atol=1e-12)
    np.testing.assert_allclose(ev.size, truth[:, 2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ev.phi_start, truth[:, 3], atol=1e-12)
    tau_end = 0.1 + 0.01 * np.sin(truth[:, 0] + truth[:, 1])
    np.testing.assert_allclose(ev.torque_drop, 0.1 + 0.01 * np.sin(truth[:, 0]) - tau_end, atol=1e-12)
    assert np.all(ev.peak_velocity <= amp + 1e-15) and np.all(ev.peak_velocity > 0.9 * amp)


def test_threshold_crossings_interpolated_on_triangles() -> None:
    # v rises linearly 0 -> 1 over 1 s, falls back over 1 s: crossing of thr at thr and 2 - thr.
    t = np.arange(0, 5, DT)
    v = np.clip(1 - np.abs(t - 2.0), 0, None)
    phi = np.cumsum(v) * DT
    ev = detect_slip_events(t, phi, v, np.zeros_like(t), velocity_threshold=0.3)
    assert len(ev) == 1
    assert ev.t_start[0] == pytest.approx(1.3, abs=1e-9)
    assert ev.duration[0] == pytest.approx(1.4, abs=1e-9)
    assert ev.velocity_threshold == 0.3


def test_runs_cut_by_the_record_ends_are_not_events() -> None:
    v = np.array([1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 3.0, 3.0])
    t = np.arange(v.size, dtype=float)
    ev = detect_slip_events(t, np.cumsum(v), v, np.zeros(v.size), velocity_threshold=0.0)
    np.testing.assert_allclose(ev.t_start, [3.0])
    np.testing.assert_allclose(ev.duration, [2.0])


@pytest.mark.parametrize("chunk", [1, 3, 97, 5000])
def test_streaming_equals_offline(chunk: int) -> None:
    t, phi, v, tau, _, _ = _half_sine_trajectory(seed=5)
    rng = np.random.default_rng(1)
    v = v + 0.005 * rng.standard_normal(v.size)       # noisy estimated velocity
    off = detect_slip_events(t, phi, v, tau, velocity_threshold=0.02)
    det = StreamingSlipDetector(0.02)
    on = SlipEvents.concat([det.push(t[i:i + chunk], phi[i:i + chunk], v[i:i + chunk], tau[i:i + chunk])
                            for i in range(0, t.size, chunk)], velocity_threshold=0.02)
    assert det._last.size == 4                     # bounded state: one sample + one open event
    assert len(on) == len(off) > 30
    for f in ("t_start", "duration", "size", "torque_drop", "peak_velocity", "tau_start"):
        np.testing.assert_array_equal(getattr(on, f), getattr(off, f))


def test_bad_threshold() -> None:
    with pytest.raises(ParameterError, match=r"events\.velocity_threshold"):
        StreamingSlipDetector(-1.0)


@pytest.mark.parametrize("chunk", [1, 50, 100_000])
def test_hysteresis_merges_chatter_and_streams_identically(chunk: int) -> None:
    # one slip whose velocity dips below the start level but not below the release level
    v = np.array([0, 0, 1.0, 2.0, 0.8, 2.0, 1.0, 0.4, 0, 0, 1.2, 0.3, 0, 0])
    t = np.arange(v.size, dtype=float)
    phi = np.cumsum(v)
    plain = detect_slip_events(t, phi, v, np.zeros(v.size), velocity_threshold=0.9)
    hyst = detect_slip_events(t, phi, v, np.zeros(v.size), velocity_threshold=0.9, release_threshold=0.5)
    assert len(plain) == 3 and len(hyst) == 2
    # start at the 0.9 crossing between t=1 and 2, end at the 0.5 crossing between t=6 and 7
    assert hyst.t_start[0] == pytest.approx(1.9) and hyst.duration[0] == pytest.approx(6 + 5 / 6 - 1.9)
    det = StreamingSlipDetector(0.9, 0.5)
    on = SlipEvents.concat([det.push(t[i:i + chunk], phi[i:i + chunk], v[i:i + chunk], np.zeros(v[i:i + chunk].size))
                            for i in range(0, v.size, chunk)])
    np.testing.assert_allclose(on.duration, hyst.duration, rtol=1e-14)
    with pytest.raises(ParameterError, match="release_threshold"):
        StreamingSlipDetector(0.5, 0.9)
