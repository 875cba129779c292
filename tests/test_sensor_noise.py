"""The seeded sensor noise model: off is exact, each part does what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.mujoco_config import NoiseConfig
from sim.sensor_noise import SensorNoise, quantize


def test_disabled_noise_returns_the_truth_exactly():
    noise = SensorNoise(NoiseConfig(enabled=False, latency_periods=3))
    for h, g in [(0.1234567, -2.9), (-1.0, 3.14159)]:
        assert noise.read(h, g) == (h, g)


def test_quantization_is_a_10_bit_pot_over_the_range():
    span = math.radians(120.0)
    width = 2 * span / 1024
    values = np.linspace(-span, span, 977)
    out = np.array([quantize(v, span, 10) for v in values])
    assert np.abs(out - values).max() <= width / 2 + 1e-12
    # every reading is a bin centre -span + (code + 1/2) width, of the value's own bin
    codes = (out + span) / width - 0.5
    np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-6)
    expected = np.minimum(np.floor((values + span) / width), 1023)
    assert np.array_equal(np.round(codes), expected)
    # so values within one bin read the same, and the 977 inputs hit 977 distinct bins
    assert quantize(-span + 3.1 * width, span, 10) == quantize(-span + 3.9 * width, span, 10)
    assert len(np.unique(out)) == 977
    assert quantize(10.0, span, 10) == pytest.approx(span - width / 2)  # a pot saturates


def test_gaussian_noise_has_the_configured_std_and_is_seeded():
    config = NoiseConfig(hitch_std_deg=2.0, goal_std_deg=0.5, bits=0, seed=7)
    a, b = SensorNoise(config), SensorNoise(config)
    reads = np.array([a.read(0.3, -0.2) for _ in range(4000)])
    assert reads.tolist() == [list(b.read(0.3, -0.2)) for _ in range(4000)]
    assert np.degrees(reads[:, 0].std()) == pytest.approx(2.0, rel=0.06)
    assert np.degrees(reads[:, 1].std()) == pytest.approx(0.5, rel=0.06)
    assert reads[:, 0].mean() == pytest.approx(0.3, abs=0.003)
    other = SensorNoise(NoiseConfig(hitch_std_deg=2.0, goal_std_deg=0.5, bits=0, seed=8))
    assert other.read(0.3, -0.2) != SensorNoise(config).read(0.3, -0.2)


def test_latency_delays_readings_by_whole_periods():
    noise = SensorNoise(NoiseConfig(hitch_std_deg=0.0, goal_std_deg=0.0, bits=0, latency_periods=2))
    out = [noise.read(k * 0.1, -k * 0.1)[0] for k in range(6)]
    assert out == pytest.approx([0.0, 0.0, 0.0, 0.1, 0.2, 0.3])
    noise.reset()
    assert noise.read(0.5, 0.0)[0] == pytest.approx(0.5)


def test_goal_reading_wraps():
    noise = SensorNoise(NoiseConfig(hitch_std_deg=0.0, goal_std_deg=5.0, bits=0, seed=1))
    reads = [noise.read(0.0, math.pi)[1] for _ in range(200)]
    assert all(-math.pi < g <= math.pi for g in reads)
