"""Encoder model: tick quantization, sample times, jitter statistics, streaming."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.encoder import EncoderModel, EncoderSamples, quantize
from shear_cell.errors import ParameterError
from shear_cell.scenes.spec import EncoderSpec


def _truth(n: int, rate: float = 1000.0) -> tuple[np.ndarray, ...]:
    """Smooth ground truth with analytic derivatives: theta_D = w t, phi = w t - A sin(W t)."""
    t = np.arange(n) * (1.0 / rate)
    w, amp, big_w = 0.005, 0.01, 6.0
    theta = w * t
    phi = w * t - amp * np.sin(big_w * t)
    return t, theta, phi, np.full(n, w), w - amp * big_w * np.cos(big_w * t)


@pytest.mark.parametrize("resolution", [3e-5, 1e-3, 2 ** -10])
def test_quantize_counts_whole_ticks(resolution: float) -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-50, 500, 100_000), np.arange(-100, 100) * resolution])
    q = quantize(x, resolution)
    ticks = q / resolution
    assert np.all(np.abs(ticks - np.round(ticks)) < 1e-6)  # integer multiples
    err = x - q
    assert np.all(err >= 0) and np.all(err < resolution)  # floor: never above the truth
    # exact multiples map to themselves
    on_grid = np.arange(-100, 100) * resolution
    assert np.array_equal(quantize(on_grid, resolution), on_grid)
    # uniform error: mean res/2, std res/sqrt(12)
    assert abs(err[:100_000].mean() / resolution - 0.5) < 0.01
    assert abs(err[:100_000].std() / resolution - 12 ** -0.5) < 0.01


def test_quantize_ideal_is_identity_and_rejects_bad_resolution() -> None:
    x = np.linspace(0, 1, 7)
    assert quantize(x, 0.0) is x
    with pytest.raises(ParameterError, match=r"encoder\.resolution"):
        quantize(x, -1e-5)


def test_samples_at_configured_rate_and_resolution() -> None:
    t, th, ph, od, v = _truth(2001)
    spec = EncoderSpec(resolution=3e-5, rate=250.0, jitter=0.0)
    out = EncoderModel(spec, seed=0).push(t, th, ph, od, v)
    k = np.arange(len(out))
    assert np.array_equal(out.t, k * (1.0 / 250.0))
    assert len(out) == 501  # 0 .. 2 s at 250 Hz
    for got, truth in ((out.theta_d, 0.005 * out.t), (out.phi, 0.005 * out.t - 0.01 * np.sin(6 * out.t))):
        ticks = got / 3e-5
        assert np.all(np.abs(ticks - np.round(ticks)) < 1e-6)
        assert np.all(truth - got > -1e-12) and np.all(truth - got < 3e-5)


def test_hermite_interpolation_between_ground_truth_samples() -> None:
    t, th, ph, od, v = _truth(1001, rate=100.0)  # coarse ground truth, 10 ms
    spec = EncoderSpec(resolution=0.0, rate=1000.0, jitter=0.0)
    out = EncoderModel(spec, seed=0).push(t, th, ph, od, v)
    exact = 0.005 * out.t - 0.01 * np.sin(6 * out.t)
    # cubic Hermite error bound h^4/384 max|f''''| = 1e-8/384 * 0.01 * 6^4
    assert np.max(np.abs(out.phi - exact)) < 1e-8 / 384 * 0.01 * 6 ** 4 * 1.01
    assert np.max(np.abs(out.theta_d - 0.005 * out.t)) < 1e-15


def test_ideal_encoder_copies_ground_truth() -> None:
    t, th, ph, od, v = _truth(1000)
    out = EncoderModel(EncoderSpec(resolution=0.0, rate=1000.0, jitter=0.0), seed=5).push(t, th, ph, od, v)
    assert np.array_equal(out.t, t) and np.array_equal(out.theta_d, th) and np.array_equal(out.phi, ph)


def test_jitter_statistics_and_increasing_times() -> None:
    n = 200_001
    t, th, ph, od, v = _truth(n)
    sigma = 2e-5
    out = EncoderModel(EncoderSpec(resolution=0.0, rate=1000.0, jitter=sigma), seed=11).push(t, th, ph, od, v)
    assert np.all(np.diff(out.t) > 0)
    k = np.rint(out.t * 1000.0)
    jit = out.t - k / 1000.0
    assert abs(jit.std() / sigma - 1) < 0.01  # ~200k samples: 3-sigma 0.5%
    assert abs(jit.mean()) < 5 * sigma / np.sqrt(len(jit))
    # positions are the ground truth at the actual (jittered) time
    assert np.max(np.abs(out.phi - (0.005 * out.t - 0.01 * np.sin(6 * out.t)))) < 1e-12
    # lag-1 correlation of the jitter is ~0 (independent draws)
    assert abs(np.corrcoef(jit[:-1], jit[1:])[0, 1]) < 0.01


def test_jitter_depends_on_seed_only() -> None:
    spec = EncoderSpec(jitter=1e-5)
    a, b, c = EncoderModel(spec, 1), EncoderModel(spec, 1), EncoderModel(spec, 2)
    assert np.array_equal(a.jitter(0, 10_000), b.jitter(0, 10_000))
    assert not np.array_equal(a.jitter(0, 10_000), c.jitter(0, 10_000))
    # a pure function of k: any window gives the same values
    assert np.array_equal(a.jitter(5000, 9000), b.jitter(0, 10_000)[5000:9000])


@pytest.mark.parametrize("jitter", [0.0, 3e-5])
def test_streaming_equals_batch(jitter: float) -> None:
    t, th, ph, od, v = _truth(5003)
    spec = EncoderSpec(resolution=3e-5, rate=700.0, jitter=jitter)
    batch = EncoderModel(spec, seed=4).push(t, th, ph, od, v)
    one = EncoderModel(spec, seed=4)
    single = EncoderSamples.concat([one.push(t[i], th[i], ph[i], od[i], v[i]) for i in range(len(t))])
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, len(t)), 40, replace=False))
    uneven = EncoderModel(spec, seed=4)
    parts = [uneven.push(*(a[i:j] for a in (t, th, ph, od, v)))
             for i, j in zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True)]
    chunked = EncoderSamples.concat(parts)
    for other in (single, chunked):
        assert np.array_equal(batch.t, other.t)
        assert np.array_equal(batch.theta_d, other.theta_d)
        assert np.array_equal(batch.phi, other.phi)
    assert len(batch) > 3000


def test_push_rejects_bad_input() -> None:
    enc = EncoderModel(EncoderSpec(), 0)
    with pytest.raises(ParameterError, match="equal length"):
        enc.push([0.0, 1.0], [0.0], [0.0], [0.0], [0.0])
    enc.push([0.0, 0.001], [0, 0], [0, 0], [0, 0], [0, 0])
    with pytest.raises(ParameterError, match="increasing"):
        enc.push([0.0005], [0], [0], [0], [0])
    with pytest.raises(ParameterError, match=r"encoder\.rate"):
        EncoderModel(EncoderSpec(rate=0.0), 0)
    with pytest.raises(ParameterError, match=r"encoder.rate=1000000000.0 .* \(0, 1e\+06\]"):  # no MemoryError
        EncoderModel(EncoderSpec(rate=1e9), 0)


def test_non_finite_sample_is_named_with_its_index_and_time() -> None:
    enc = EncoderModel(EncoderSpec(), 0)
    t = np.arange(5) * 1e-3
    phi = np.array([0.0, 1e-4, np.nan, 3e-4, np.inf])
    with pytest.raises(ParameterError) as info:
        enc.push(t, t, phi, np.ones(5), np.ones(5))
    assert info.value.key == "encoder input phi[2]"
    assert "t = 0.002 s" in str(info.value) and "2 non-finite sample(s)" in str(info.value)
    assert enc.samples_emitted == 0  # nothing consumed: the stream can go on with good data
    assert len(enc.push(t, t, t, np.ones(5), np.ones(5))) == 5


def test_stream_starting_late_starts_on_the_grid() -> None:
    t, th, ph, od, v = _truth(3000)
    out = EncoderModel(EncoderSpec(resolution=0.0, rate=400.0), 0).push(t[1001:], th[1001:], ph[1001:],
                                                                        od[1001:], v[1001:])
    assert out.t[0] >= t[1001] and out.t[0] - t[1001] < 1 / 400.0
    assert np.allclose(out.t / (1 / 400.0), np.round(out.t / (1 / 400.0)), atol=1e-9)
