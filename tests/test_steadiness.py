"""The steadiness judgement of the summary (``steady_state``, ``coupling.driver.run.steadiness``)
on synthetic series with a known drift and known noise.

The rule under test (its docstring): the measured records are split into halves; the drift
is the difference of the half means; its standard error comes from 4 batch means per half,
SE = sqrt(var(batches of half 1)/4 + var(batches of half 2)/4); a quantity is steady when
|drift| <= max(3 SE, 0.02 |mean|), and the run is steady when q_s and U_mean both are.
The batch means are computed here, written out, independently of the function.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupling.driver.run import steadiness

N = 400  # records (8 s of measured phase at one record per 0.02 s)


def batch_standard_error(series: np.ndarray) -> float:
    """SE of the difference of the half means from 4 batch means of 50 records per half."""
    half = series.size // 2
    first, second = series[:half], series[half:2 * half]
    size = half // 4
    means_1 = [first[i * size:(i + 1) * size].mean() for i in range(4)]
    means_2 = [second[i * size:(i + 1) * size].mean() for i in range(4)]
    return math.sqrt(np.var(means_1, ddof=1) / 4 + np.var(means_2, ddof=1) / 4)


def half_difference(series: np.ndarray) -> float:
    half = series.size // 2
    return float(series[half:2 * half].mean() - series[:half].mean())


def noisy(seed: int, mean: float, sigma: float, phi: float = 0.0) -> np.ndarray:
    """A stationary AR(1) series x_i = mean + e_i, e_i = phi e_(i-1) + sqrt(1 - phi^2) sigma z_i."""
    z = np.random.default_rng(seed).standard_normal(N)
    e = np.empty(N)
    e[0] = sigma * z[0]
    for i in range(1, N):
        e[i] = phi * e[i - 1] + math.sqrt(1.0 - phi * phi) * sigma * z[i]
    return mean + e


# Noise large against 2 % of the mean, so that the 3 SE test is the one that decides:
# q_s 5e-4 m2/s with 20 % record-to-record noise gives SE ~ 5e-4 * 0.2 * sqrt(2/200) = 1e-5,
# 5 SE = 5e-5 = 10 % of the mean.
Q_MEAN, Q_SIGMA = 5.0e-4, 1.0e-4
U_MEAN, U_SIGMA = 1.0, 0.2


def test_the_numbers_are_the_half_difference_and_its_batch_means_error():
    q = noisy(1, Q_MEAN, Q_SIGMA, phi=0.5)
    U = noisy(2, U_MEAN, U_SIGMA, phi=0.5)
    out = steadiness(q, U)
    for name, series in (("q_s", q), ("U_mean", U)):
        assert out[name]["drift"] == pytest.approx(half_difference(series), rel=1e-12, abs=1e-18)
        assert out[name]["sigma"] == pytest.approx(batch_standard_error(series), rel=1e-12)
        assert out[name]["relative_drift"] == pytest.approx(half_difference(series) / series.mean(), rel=1e-12)


def test_a_stationary_series_is_steady():
    q = noisy(3, Q_MEAN, Q_SIGMA, phi=0.5)
    U = noisy(4, U_MEAN, U_SIGMA, phi=0.5)
    for series in (q, U):  # the fixture itself: a drift well inside 3 SE
        assert abs(half_difference(series)) < 2 * batch_standard_error(series)
    assert steadiness(q, U)["steady"] is True


@pytest.mark.parametrize("shape", [
    "step",
    pytest.param("ramp", marks=pytest.mark.xfail(strict=True, reason=(
        "known weakness of the judgement, left as it is (behaviour-preserving task): the batches "
        "inside each half absorb a linear trend into the SE, so a ramp of 5 noise SE reads as "
        "2.7 SE and passes as steady; a ramp is flagged only beyond about 7 noise SE"))),
])
def test_a_drift_of_five_standard_errors_is_not_steady(shape):
    """A drift added to the stationary q_s series of the test above, of 5 standard errors of
    that noise (batch means of the stationary series): a step in the middle, or a linear ramp
    over the whole phase. A step leaves the batches inside each half unchanged, so the
    function sees 5 SE; a ramp also spreads the batch means inside each half, which raises
    the SE the function estimates: it sees 2.7 SE on this series (expected failure, see the mark)."""
    q0 = noisy(3, Q_MEAN, Q_SIGMA, phi=0.5)
    U = noisy(4, U_MEAN, U_SIGMA, phi=0.5)
    se_noise = batch_standard_error(q0)
    i = np.arange(N)
    pattern = (i >= N // 2).astype(float) if shape == "step" else i / (N - 1)
    drift = 5 * se_noise
    q = q0 + drift / half_difference(pattern) * pattern
    assert half_difference(q) - half_difference(q0) == pytest.approx(drift, rel=1e-9)
    assert drift > 0.02 * q.mean()  # the 3 SE test decides, not the 2 % floor
    out = steadiness(q, U)
    assert out["q_s"]["sigma"] == pytest.approx(batch_standard_error(q), rel=1e-12)
    assert out["q_s"]["drift"] / out["q_s"]["sigma"] > 3.0
    assert out["steady"] is False
    # a drift of 1 SE is accepted
    q_small = q0 + se_noise / half_difference(pattern) * pattern
    assert steadiness(q_small, U)["steady"] is True


def test_a_drift_below_two_per_cent_of_the_mean_is_steady_even_when_significant():
    """Nearly noiseless records (0.01 % noise): a 1.5 % step is hundreds of SE, but below 2 %
    of the mean; a 3 % step is not."""
    U = noisy(5, U_MEAN, 1e-4)
    i = np.arange(N)
    q = noisy(6, Q_MEAN, 1e-4 * Q_MEAN)
    step = (i >= N // 2).astype(float)
    assert steadiness(q + 0.015 * Q_MEAN * step, U)["steady"] is True
    assert steadiness(q + 0.03 * Q_MEAN * step, U)["steady"] is False
    # either quantity alone can make the run unsteady
    assert steadiness(q, U - 0.03 * U_MEAN * step)["steady"] is False


def test_too_short_a_series_is_not_judged():
    out = steadiness(np.ones(7), np.ones(7))
    assert out["q_s"] == {"drift": None, "sigma": None} and out["U_mean"] == {"drift": None, "sigma": None}
    assert out["steady"] is False


def test_false_alarm_rate_on_stationary_correlated_series():
    """400 stationary AR(1) series (correlation 0.5 between records, correlation time 3 records,
    far below the 50-record batches). With SE from 8 batch means the statistic drift/SE is
    close to Student's t with 6 degrees of freedom, P(|t| > 3) = 0.024; the observed rate of
    unsteady verdicts must stay below 6 % (0.024 + 4 binomial standard errors of 400 draws,
    4 * sqrt(0.024 * 0.976 / 400) = 0.031)."""
    unsteady = 0
    for seed in range(400):
        q = noisy(1000 + seed, Q_MEAN, Q_SIGMA, phi=0.5)
        U = np.full(N, U_MEAN)  # steady by construction: only q_s is judged against noise
        unsteady += not steadiness(q, U)["steady"]
    assert unsteady / 400 < 0.06, unsteady
