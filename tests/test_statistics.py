"""Particle statistics accumulated per interval (coupling.driver.statistics), against direct
numpy computations on random samples; exact (integer counts) or to 1e-12 (sums)."""

from __future__ import annotations

import numpy as np

from coupling.driver.statistics import ANGLE_BINS, ParticleStatistics, _angle_histogram


def test_angle_histogram_equals_numpy_histogram():
    rng = np.random.default_rng(3)
    angles = np.concatenate([rng.uniform(0.0, 90.0, 5000), ANGLE_BINS[1:]])  # every edge, 90 included
    np.testing.assert_array_equal(_angle_histogram(angles), np.histogram(angles, ANGLE_BINS)[0])


def test_profiles_bin_the_grains_by_height():
    rng = np.random.default_rng(4)
    stats = ParticleStatistics(depth=0.04, y_low=-0.0025, bin_width=0.00125, area=0.006,
                               grain_volume=6.5e-8, near_bed=0.004)
    y = rng.uniform(-0.004, 0.045, 3000)  # some below and above the bins
    u, v = rng.normal(0.5, 0.2, 3000), rng.normal(0.0, 0.1, 3000)
    stats.record(np.arange(1, 3001), y, u, v, q_s=1e-4)
    expected, _ = np.histogram(y, stats.edges)
    inside = (y >= stats.edges[0]) & (y < stats.edges[-1])
    np.testing.assert_array_equal(stats.count, expected)
    np.testing.assert_allclose(stats.sum_u.sum(), u[inside].sum(), rtol=1e-12)
    np.testing.assert_allclose(stats.sum_u, np.histogram(y, stats.edges, weights=u)[0], rtol=1e-12, atol=1e-12)
