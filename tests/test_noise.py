"""The sensor-noise model (controller.noise): a pure function of (seed, channel, time).

References: the standard normal distribution (mean 0, variance 1; sample statistics of n values
within 5 standard errors: 5/sqrt(n) for the mean, 5 sqrt(2/n) for the variance) and the
definition of linear interpolation between the knots.
"""
from __future__ import annotations

import math
import statistics

from controller.noise import sensor_noise, unit_normal

N = 20000


def test_unit_normal_is_a_pure_function_of_its_arguments():
    assert unit_normal(7, 0, 123) == unit_normal(7, 0, 123)
    assert len({unit_normal(7, c, k) for c in (0, 1) for k in range(50)} | {unit_normal(8, 0, 0)}) == 101


def test_unit_normal_is_standard_normal():
    values = [unit_normal(3, 1, k) for k in range(N)]
    assert abs(statistics.fmean(values)) < 5 / math.sqrt(N)
    assert abs(statistics.pvariance(values) - 1.0) < 5 * math.sqrt(2 / N)
    # the two channels are independent: their sample correlation is within 5/sqrt(n) of 0
    other = [unit_normal(3, 0, k) for k in range(N)]
    assert abs(statistics.correlation(values, other)) < 5 / math.sqrt(N)


def test_sensor_noise_interpolates_linearly_between_the_knots():
    std, seed, period = 0.01, 5, 1e-3
    for k in (0, 1, 17, -3):
        knot = sensor_noise(std, seed, period, k * period, 0)
        assert knot == std * unit_normal(seed, 0, k)
    a, b = std * unit_normal(seed, 1, 4), std * unit_normal(seed, 1, 5)
    t = 4.25 * period
    assert math.isclose(sensor_noise(std, seed, period, t, 1), 0.75 * a + 0.25 * b, rel_tol=1e-12, abs_tol=1e-18)
    # the same time, the same value (a rolled-back step replays it); zero std, zero noise
    assert sensor_noise(std, seed, period, t, 1) == sensor_noise(std, seed, period, t, 1)
    assert sensor_noise(0.0, seed, period, t, 1) == 0.0
