"""The intervals over seeds: the percentile bootstrap stays inside the quantity's bounds, covers a
known mean about as often as it says, and handles one value and equal values."""

import math

import numpy as np
import pytest

from samarl.experiments.stats import bootstrap_ci, mean_ci


def test_bootstrap_interval_never_leaves_the_bounds_where_the_t_interval_does():
    values = [0.99, 1.0, 0.93]
    t = mean_ci(values)
    b = bootstrap_ci(values, 0.0, 1.0)
    assert t.high > 1.0  # the Student-t interval of an accuracy near 1 passes 1
    assert 0.93 <= b.low <= b.mean <= b.high <= 1.0
    assert b.mean == pytest.approx(np.mean(values))


def test_bootstrap_refuses_values_outside_the_bounds():
    with pytest.raises(ValueError, match=r"outside \[0.0, 1.0\]"):
        bootstrap_ci([0.5, 1.2], 0.0, 1.0)


def test_one_value_has_an_unbounded_interval_and_equal_values_a_point():
    one = bootstrap_ci([0.4], 0.0, 1.0)
    assert one.mean == 0.4 and math.isinf(one.low) and math.isinf(one.high) and one.n == 1
    same = bootstrap_ci([0.7] * 5, 0.0, 1.0)
    assert same.low == same.mean == same.high == pytest.approx(0.7)
    assert bootstrap_ci([], 0.0, 1.0).n == 0


def test_coverage_on_simulated_data_of_known_mean():
    """Beta(8, 2) accuracies (mean 0.8), 10 per sample, 400 samples: the 95 % percentile interval
    covers 0.8 in about 95 % of them (the percentile bootstrap runs a little short at small n;
    at n = 10 it is measured here at about 0.92)."""
    rng = np.random.default_rng(1)
    hits = 0
    trials = 400
    for k in range(trials):
        s = bootstrap_ci(rng.beta(8, 2, size=10), 0.0, 1.0, resamples=2000, seed=k)
        hits += s.low <= 0.8 <= s.high
    assert 0.88 <= hits / trials <= 0.99
